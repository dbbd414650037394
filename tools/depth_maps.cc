#include "tools/depth_maps.h"

#include <algorithm>
#include <condition_variable>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <map>
#include <mutex>
#include <thread>

#include "common/dataset.h"
#include "common/error.h"
#include "common/files.h"
#include "common/image_io.h"
#include "common/logging.h"

namespace d3vo {
namespace fs = std::filesystem;

RgbImage ColourMap(const GreyImage& values, float top, bool zero_is_empty) {
  static const float kStops[6][3] = {{0.05f, 0.03f, 0.2f}, {0.3f, 0.07f, 0.5f},  {0.7f, 0.15f, 0.45f},
                                     {0.95f, 0.4f, 0.25f}, {0.99f, 0.75f, 0.2f}, {0.99f, 0.99f, 0.6f}};
  RgbImage out(values.width(), values.height());
  const float scale = top > 0 ? 1.0f / top : 0.0f;
  for (int y = 0; y < values.height(); ++y) {
    for (int x = 0; x < values.width(); ++x) {
      const float value = values.at(x, y);
      if (!(value > 0) && zero_is_empty) continue;
      const float v = std::clamp(std::isfinite(value) ? value * scale : 1.0f, 0.0f, 1.0f) * 5.0f;
      const int k = std::min(static_cast<int>(v), 4);
      const float t = v - static_cast<float>(k);
      for (int c = 0; c < 3; ++c) out.at(x, y, c) = kStops[k][c] * (1 - t) + kStops[k + 1][c] * t;
    }
  }
  return out;
}

RgbImage ColourizeDepth(const GreyImage& depth) {
  GreyImage inverse(depth.width(), depth.height());
  std::vector<float> values;
  for (int i = 0; i < depth.width() * depth.height(); ++i) {
    if (depth.data()[i] > 0) values.push_back(inverse.data()[i] = 1.0f / depth.data()[i]);
  }
  float top = 1.0f;
  if (!values.empty()) {
    std::nth_element(values.begin(), values.begin() + static_cast<long>(values.size() * 95 / 100), values.end());
    top = values[values.size() * 95 / 100];
  }
  return ColourMap(inverse, top);
}

RgbImage SideBySide(const std::vector<RgbImage>& images) {
  constexpr int kGap = 4;
  int width = 0, height = images.empty() ? 0 : images.front().height();
  for (const RgbImage& image : images) {
    D3VO_CHECK_AS(DataError, image.height() == height, "SideBySide: images of different heights");
    width += image.width();
  }
  if (!images.empty()) width += kGap * static_cast<int>(images.size() - 1);
  RgbImage out(width, height);
  int x0 = 0;
  for (const RgbImage& image : images) {
    for (int y = 0; y < height; ++y) std::copy(image.row(y), image.row(y) + image.width() * 3, out.row(y) + x0 * 3);
    x0 += image.width() + kGap;
  }
  return out;
}

namespace {

bool IsImageFile(const fs::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  for (const char* e : {".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".bmp", ".tif", ".tiff"}) {
    if (ext == e) return true;
  }
  return false;
}

std::string FrameName(size_t frame) {
  char name[32];
  std::snprintf(name, sizeof(name), "%06zu", frame);
  return name;
}

}  // namespace

std::vector<DepthInput> ListDepthInputs(const std::string& input, std::string* description) {
  std::error_code ec;
  D3VO_CHECK_AS(IoError, fs::exists(input, ec), "input " << input << " does not exist");
  std::vector<DepthInput> inputs;
  if (fs::is_regular_file(input, ec)) {
    D3VO_CHECK_AS(IoError, IsImageFile(input), "input " << input << " is not an image file (png, jpg, ppm, ...)");
    inputs.push_back({fs::path(input).stem().string(), input, [input] { return ReadRgb(input); }, 0.0});
    *description = "1 image";
    return inputs;
  }
  std::vector<fs::path> files;
  for (const fs::directory_entry& e : fs::directory_iterator(input, ec)) {
    if (e.is_regular_file() && IsImageFile(e.path())) files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  if (!files.empty()) {
    for (const fs::path& f : files) {
      const std::string path = f.string();
      inputs.push_back({f.stem().string(), path, [path] { return ReadRgb(path); }, 0.0});
    }
    *description = std::to_string(files.size()) + " images in " + input;
    return inputs;
  }
  // A dataset folder: OpenDataset names what it looked for when it is not one.
  std::shared_ptr<const StereoDataset> data = OpenDataset(input);
  const double fx = data->Rig().left().fx();
  for (size_t f = 0; f < data->NumFrames(); ++f) {
    if (!data->HasImage(f, Side::kLeft)) continue;
    inputs.push_back({FrameName(f), data->ImagePath(f, Side::kLeft), [data, f] { return data->ReadRgb(f, Side::kLeft); },
                      fx});
  }
  D3VO_CHECK_AS(IoError, !inputs.empty(), input << " (" << data->layout() << ") has no left image");
  *description = std::to_string(inputs.size()) + " left images of " + data->layout() + " " + input;
  return inputs;
}

void PredictAll(const DepthModel& model, const std::vector<DepthInput>& inputs, int batch, int loader_threads,
                bool use_focal, const std::function<void(size_t, const RgbImage&, DepthMaps&)>& sink,
                const std::string& progress_name) {
  const size_t n = inputs.size();
  const size_t ahead = static_cast<size_t>(batch) * 3;  // Images loaded ahead of the consumer at most.
  std::mutex mutex;
  std::condition_variable changed;
  std::map<size_t, RgbImage> loaded;
  std::exception_ptr failure;
  size_t next_to_load = 0, consumed = 0;
  bool stop = false;
  const auto work = [&] {
    for (;;) {
      size_t i;
      {
        std::unique_lock<std::mutex> lock(mutex);
        changed.wait(lock, [&] { return stop || next_to_load >= n || next_to_load < consumed + ahead; });
        if (stop || next_to_load >= n) return;
        i = next_to_load++;
      }
      try {
        RgbImage image = inputs[i].load();
        std::lock_guard<std::mutex> lock(mutex);
        loaded.emplace(i, std::move(image));
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex);
        if (!failure) failure = std::current_exception();
        stop = true;
      }
      changed.notify_all();
    }
  };
  std::vector<std::thread> threads;
  for (int t = 0; t < std::max(1, loader_threads); ++t) threads.emplace_back(work);
  const auto finish = [&] {
    {
      std::lock_guard<std::mutex> lock(mutex);
      stop = true;
    }
    changed.notify_all();
    for (std::thread& t : threads) t.join();
  };
  try {
    ProgressBar progress(progress_name, static_cast<long>(n));
    for (size_t start = 0; start < n; start += static_cast<size_t>(batch)) {
      const size_t end = std::min(n, start + static_cast<size_t>(batch));
      std::vector<RgbImage> images;
      {
        std::unique_lock<std::mutex> lock(mutex);
        for (size_t i = start; i < end; ++i) {
          changed.wait(lock, [&] { return failure || loaded.count(i) > 0; });
          if (failure) std::rethrow_exception(failure);
          images.push_back(std::move(loaded[i]));
          loaded.erase(i);
        }
      }
      std::vector<const RgbImage*> pointers;
      std::vector<double> fx;
      for (size_t i = start; i < end; ++i) {
        pointers.push_back(&images[i - start]);
        fx.push_back(use_focal ? inputs[i].fx : 0.0);
      }
      std::vector<DepthMaps> maps = model.Predict(pointers, fx);
      for (size_t i = start; i < end; ++i) sink(i, images[i - start], maps[i - start]);
      {
        std::lock_guard<std::mutex> lock(mutex);
        consumed = end;
      }
      changed.notify_all();
      progress.Advance(static_cast<long>(end - start));
    }
    progress.Finish();
  } catch (...) {
    finish();
    throw;
  }
  finish();
}

}  // namespace d3vo

#include "infer/image_batches.h"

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

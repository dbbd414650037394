#include "train/train_data.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <random>
#include <set>
#include <sstream>

#include "common/error.h"
#include "common/files.h"
#include "common/kitti.h"
#include "common/logging.h"
#include "common/stereo_matching.h"

namespace d3vo {
namespace fs = std::filesystem;

void TrainDataOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "width", width, 64, 4096);
  CheckRange(prefix, "height", height, 64, 4096);
  CheckOption(width % 32 == 0, prefix, "width", std::to_string(width), "a multiple of 32");
  CheckOption(height % 32 == 0, prefix, "height", std::to_string(height), "a multiple of 32");
  CheckRange(prefix, "val_every", val_every, 0, 1 << 20);
  CheckRange(prefix, "colour_jitter", colour_jitter, 0.0, 0.9);
  CheckRange(prefix, "hue_jitter", hue_jitter, 0.0, 0.5);
  CheckRange(prefix, "static_threshold", static_threshold, 0.0, 1.0);
  CheckRange(prefix, "disparity_offset", disparity_offset, -20.0, 20.0);
  CheckRange(prefix, "loader_threads", loader_threads, 1, 64);
  CheckRange(prefix, "prefetch", prefetch, 1, 64);
}

namespace {

uint64_t Mix(uint64_t a, uint64_t b) {
  uint64_t x = a * 0x9E3779B97F4A7C15ull + b + 0x632BE59BD9B4E019ull;
  x ^= x >> 31;
  x *= 0xBF58476D1CE4E5B9ull;
  x ^= x >> 29;
  return x;
}

RgbImage FlipHorizontally(const RgbImage& image) {
  RgbImage out(image.width(), image.height());
  const int w = image.width();
  for (int y = 0; y < image.height(); ++y) {
    for (int x = 0; x < w; ++x) {
      for (int c = 0; c < 3; ++c) out.at(x, y, c) = image.at(w - 1 - x, y, c);
    }
  }
  return out;
}

struct Jitter {
  double brightness = 1, contrast = 1, saturation = 1, hue = 0;
};

void ApplyJitter(const Jitter& j, RgbImage* image) {
  const size_t n = static_cast<size_t>(image->width()) * image->height();
  float* p = image->data();
  double mean_grey = 0;
  for (size_t i = 0; i < n; ++i) mean_grey += 0.299 * p[3 * i] + 0.587 * p[3 * i + 1] + 0.114 * p[3 * i + 2];
  mean_grey = mean_grey * j.brightness / std::max<size_t>(n, 1);
  const double angle = 2 * M_PI * j.hue, ch = std::cos(angle), sh = std::sin(angle);
  for (size_t i = 0; i < n; ++i) {
    double r = p[3 * i] * j.brightness, g = p[3 * i + 1] * j.brightness, b = p[3 * i + 2] * j.brightness;
    r = (r - mean_grey) * j.contrast + mean_grey;
    g = (g - mean_grey) * j.contrast + mean_grey;
    b = (b - mean_grey) * j.contrast + mean_grey;
    const double grey = 0.299 * r + 0.587 * g + 0.114 * b;
    r = grey + (r - grey) * j.saturation;
    g = grey + (g - grey) * j.saturation;
    b = grey + (b - grey) * j.saturation;
    if (j.hue != 0) {  // Rotation of the chroma plane in YIQ.
      const double y = 0.299 * r + 0.587 * g + 0.114 * b;
      const double i0 = 0.596 * r - 0.274 * g - 0.322 * b, q0 = 0.211 * r - 0.523 * g + 0.312 * b;
      const double i1 = ch * i0 - sh * q0, q1 = sh * i0 + ch * q0;
      r = y + 0.956 * i1 + 0.621 * q1;
      g = y - 0.272 * i1 - 0.647 * q1;
      b = y - 1.106 * i1 + 1.703 * q1;
    }
    p[3 * i] = static_cast<float>(std::clamp(r, 0.0, 1.0));
    p[3 * i + 1] = static_cast<float>(std::clamp(g, 0.0, 1.0));
    p[3 * i + 2] = static_cast<float>(std::clamp(b, 0.0, 1.0));
  }
}

Side Other(Side s) { return s == Side::kLeft ? Side::kRight : Side::kLeft; }

// The disparity offset `data`'s right images are read with (logged when estimated).
double DisparityOffset(const StereoDataset& data, const TrainDataOptions& options) {
  StereoMatchingOptions matching;
  matching.disparity_offset = options.disparity_offset;
  matching.estimate_offset = options.estimate_disparity_offset;
  return ChooseDisparityOffset(data, 0, matching, "train: " + data.root());
}

// The image moved `shift` pixels to the left (out(x) = image(x + shift), bilinear, the border
// repeated): every disparity against it grows by `shift`.
RgbImage ShiftedLeft(const RgbImage& image, double shift) {
  cv::Mat src(image.height(), image.width(), CV_32FC3, const_cast<float*>(image.data()));
  RgbImage out(image.width(), image.height());
  cv::Mat dst(image.height(), image.width(), CV_32FC3, out.data());
  const cv::Matx23d move(1, 0, -shift, 0, 1, 0);
  cv::warpAffine(src, dst, move, dst.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  return out;
}

}  // namespace

// ---------------------------------------------------------------- TrainingSet

TrainingSet::TrainingSet(const std::string& data, const TrainDataOptions& options) : options_(options) {
  RequireDirectory(data, "training data folder");
  std::map<std::string, int> opened;
  const auto dataset_index = [&](const std::string& folder) {
    const auto it = opened.find(folder);
    if (it != opened.end()) return it->second;
    datasets_.push_back(OpenDataset(folder));
    ground_truth_.push_back(OpenSyntheticGroundTruth(*datasets_.back()));
    offsets_.push_back(DisparityOffset(*datasets_.back(), options));
    const int index = static_cast<int>(datasets_.size()) - 1;
    opened[folder] = index;
    return index;
  };
  const auto usable = [&](const TrainingItem& item) {
    const StereoDataset& d = *datasets_[static_cast<size_t>(item.dataset)];
    return item.frame >= 1 && item.frame + 1 < d.NumFrames() && d.HasImage(item.frame, item.side) &&
           d.HasImage(item.frame - 1, item.side) && d.HasImage(item.frame + 1, item.side) &&
           d.HasImage(item.frame - 1, Other(item.side)) && d.HasImage(item.frame + 1, Other(item.side)) &&
           d.HasImage(item.frame, Other(item.side));
  };
  const auto read_split = [&](const std::string& split, std::vector<TrainingItem>* items) {
    long dropped = 0;
    for (const SplitEntry& e : ReadSplitFile(split)) {
      const std::string folder = (fs::path(data) / e.folder).string();
      TrainingItem item{dataset_index(folder), static_cast<size_t>(e.frame), e.side};
      if (usable(item)) {
        items->push_back(item);
      } else {
        ++dropped;
      }
    }
    if (dropped > 0) D3VO_LOG(Info) << split << ": " << dropped << " entries lack a neighbour or the other camera";
    D3VO_CHECK_AS(DataError, !items->empty(), split << " lists no usable frame under " << data);
  };
  if (!options.split.empty()) {
    read_split(options.split, &train_);
    if (!options.val_data.empty()) val_.clear();
    if (!options.val_split.empty()) read_split(options.val_split, &val_);
  } else {
    const int d = dataset_index(data);
    const size_t n = datasets_[0]->NumFrames();
    for (size_t f = 1; f + 1 < n; ++f) {
      const TrainingItem item{d, f, Side::kLeft};
      if (!usable(item)) continue;
      if (options.val_split.empty() && options.val_data.empty() && options.val_every > 0 &&
          f % static_cast<size_t>(options.val_every) == 0) {
        val_.push_back(item);
      } else {
        train_.push_back(item);
      }
    }
    if (!options.val_split.empty()) read_split(options.val_split, &val_);
    if (!options.val_data.empty()) val_.clear();
    D3VO_CHECK_AS(DataError, !train_.empty(),
                  data << " has no frame with both neighbours and a right image (" << n << " frames): "
                       << "training needs a stereo video");
  }
  if (!options.val_data.empty()) {  // Every usable frame of another dataset.
    const int d = dataset_index(options.val_data);
    for (size_t f = 1; f + 1 < datasets_[static_cast<size_t>(d)]->NumFrames(); ++f) {
      const TrainingItem item{d, f, Side::kLeft};
      if (usable(item)) val_.push_back(item);
    }
    D3VO_CHECK_AS(DataError, !val_.empty(), options.val_data << " has no usable validation frame");
  }
}

TrainingSample TrainingSet::Load(const TrainingItem& item, std::optional<uint64_t> augmentation_seed) const {
  const StereoDataset& data = *datasets_[static_cast<size_t>(item.dataset)];
  std::mt19937_64 rng(augmentation_seed.value_or(0));
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const bool flip = augmentation_seed && options_.flip && unit(rng) < 0.5;
  // A flipped pair is a stereo pair with the cameras' roles swapped: the mirrored right image looks
  // like a left camera whose partner (the mirrored left image) sits to its right.
  const Side target_side = flip ? Other(item.side) : item.side;
  const Side stereo_side = Other(target_side);
  const int w = options_.width, h = options_.height;
  const double offset = offsets_[static_cast<size_t>(item.dataset)];
  const auto load = [&](size_t frame, Side side) {
    RgbImage image = data.ReadRgb(frame, side);
    if (side == Side::kRight && offset != 0) image = ShiftedLeft(image, offset);
    image = ResizeRgb(image, w, h);
    return flip ? FlipHorizontally(image) : image;
  };
  TrainingSample s;
  s.target = load(item.frame, target_side);
  s.prev = load(item.frame - 1, target_side);
  s.next = load(item.frame + 1, target_side);
  s.stereo = load(item.frame, stereo_side);
  const StereoRig rig = data.Rig();
  const PinholeCamera& cam = target_side == Side::kLeft ? rig.left() : rig.right();
  const double sx = static_cast<double>(w) / cam.width(), sy = static_cast<double>(h) / cam.height();
  // The shifted right images have their principal point `offset` further left.
  double cx = (cam.cx() - (target_side == Side::kRight ? offset : 0.0) + 0.5) * sx - 0.5;
  if (flip) cx = (w - 1) - cx;
  s.intrinsics = {cam.fx() * sx, cam.fy() * sy, cx, (cam.cy() + 0.5) * sy - 0.5};
  // Target left: the right camera at +b. Target right: the left one at -b. A flip mirrors x.
  s.baseline = rig.baseline() * (target_side == Side::kLeft ? 1.0 : -1.0) * (flip ? -1.0 : 1.0);
  s.flipped = flip;
  if (augmentation_seed && options_.colour_jitter > 0 && unit(rng) < 0.5) {
    Jitter j;
    const double c = options_.colour_jitter;
    j.brightness = 1 - c + 2 * c * unit(rng);
    j.contrast = 1 - c + 2 * c * unit(rng);
    j.saturation = 1 - c + 2 * c * unit(rng);
    j.hue = options_.hue_jitter * (2 * unit(rng) - 1);
    for (RgbImage* image : {&s.target, &s.prev, &s.next, &s.stereo}) ApplyJitter(j, image);
  }
  return s;
}

std::optional<GreyImage> TrainingSet::GroundTruthDepth(const TrainingItem& item) const {
  const auto& gt = ground_truth_[static_cast<size_t>(item.dataset)];
  if (!gt) return std::nullopt;
  return gt->ReadDepth(item.frame, item.side);
}

double TrainingSet::MotionScore(const TrainingSample& sample) {
  const size_t n = static_cast<size_t>(sample.target.width()) * sample.target.height() * 3;
  double sum = 0;
  for (size_t i = 0; i < n; ++i) sum += std::abs(sample.target.data()[i] - sample.next.data()[i]);
  return sum / std::max<size_t>(n, 1);
}

std::string TrainingSet::Describe() const {
  std::ostringstream out;
  out << datasets_.front()->layout() << ", " << datasets_.size()
      << (datasets_.size() == 1 ? " sequence, " : " sequences, ") << train_.size() << " train / " << val_.size()
      << " val frames at " << options_.width << "x" << options_.height;
  return out.str();
}

// ---------------------------------------------------------------- BatchLoader

BatchLoader::BatchLoader(const TrainingSet& set, int batch_size, uint64_t seed, long first_step, int rank,
                         int world_size)
    : set_(set),
      batch_size_(batch_size),
      rank_(rank),
      world_size_(world_size),
      seed_(seed),
      next_to_make_(first_step),
      next_to_give_(first_step) {
  D3VO_CHECK_AS(ConfigError, world_size >= 1 && rank >= 0 && rank < world_size && batch_size % world_size == 0,
                "a batch of " << batch_size << " does not split over " << world_size << " ranks");
  const long n = static_cast<long>(set.train_items().size());
  D3VO_CHECK_AS(DataError, n >= batch_size,
                "the training set has " << n << " frames, fewer than one batch of " << batch_size);
  steps_per_epoch_ = n / batch_size;
  for (int t = 0; t < set.options().loader_threads; ++t) threads_.emplace_back([this] { Work(); });
}

BatchLoader::~BatchLoader() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  changed_.notify_all();
  for (std::thread& t : threads_) t.join();
}

std::vector<size_t> BatchLoader::PlannedItems(long step) const {
  const size_t n = set_.train_items().size();
  std::vector<size_t> perm(n);
  std::iota(perm.begin(), perm.end(), size_t{0});
  std::mt19937_64 rng(Mix(seed_, static_cast<uint64_t>(step / steps_per_epoch_)));
  std::shuffle(perm.begin(), perm.end(), rng);
  std::vector<size_t> items;
  const size_t first = static_cast<size_t>(step % steps_per_epoch_) * static_cast<size_t>(batch_size_);
  for (int j = 0; j < batch_size_; ++j) items.push_back(perm[first + static_cast<size_t>(j)]);
  // The rest of the permutation, for replacing static samples.
  for (size_t k = first + static_cast<size_t>(batch_size_); k < n; ++k) items.push_back(perm[k]);
  for (size_t k = 0; k < first; ++k) items.push_back(perm[k]);
  return items;
}

std::vector<TrainingSample> BatchLoader::MakeBatch(long step) {
  const std::vector<size_t> order = PlannedItems(step);
  std::vector<TrainingSample> batch;
  const int share = batch_size_ / world_size_;
  size_t spare = static_cast<size_t>(batch_size_ + rank_);
  long skipped = 0;
  for (int j = rank_ * share; j < (rank_ + 1) * share; ++j) {
    size_t item = order[static_cast<size_t>(j)];
    for (int attempt = 0;; ++attempt) {
      const uint64_t aug = Mix(Mix(seed_, static_cast<uint64_t>(step)), static_cast<uint64_t>(j * 64 + attempt));
      TrainingSample s = set_.Load(set_.train_items()[item], aug);
      s.item = item;
      const double threshold = set_.options().static_threshold;
      if (threshold <= 0 || attempt >= 8 || spare >= order.size() || TrainingSet::MotionScore(s) >= threshold) {
        batch.push_back(std::move(s));
        break;
      }
      ++skipped;
      item = order[spare];
      spare += static_cast<size_t>(world_size_);
    }
  }
  std::lock_guard<std::mutex> lock(mutex_);
  static_skipped_ += skipped;
  return batch;
}

void BatchLoader::Work() {
  const long ahead = set_.options().prefetch;
  while (true) {
    long step;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      changed_.wait(lock, [&] {
        return stop_ || (next_to_make_ < next_to_give_ + ahead && (error_step_ < 0 || next_to_make_ < error_step_));
      });
      if (stop_) return;
      step = next_to_make_++;
    }
    try {
      std::vector<TrainingSample> batch = MakeBatch(step);
      std::lock_guard<std::mutex> lock(mutex_);
      ready_[step] = std::move(batch);
    } catch (...) {
      std::lock_guard<std::mutex> lock(mutex_);
      if (error_step_ < 0 || step < error_step_) {
        error_ = std::current_exception();
        error_step_ = step;
      }
    }
    changed_.notify_all();
  }
}

std::vector<TrainingSample> BatchLoader::Next() {
  std::unique_lock<std::mutex> lock(mutex_);
  const long step = next_to_give_;
  changed_.wait(lock, [&] { return ready_.count(step) > 0 || (error_ && step >= error_step_); });
  if (ready_.count(step) == 0) std::rethrow_exception(error_);
  std::vector<TrainingSample> batch = std::move(ready_[step]);
  ready_.erase(step);
  ++next_to_give_;
  lock.unlock();
  changed_.notify_all();
  return batch;
}

long BatchLoader::static_skipped() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_skipped_;
}

}  // namespace d3vo

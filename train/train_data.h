// Training samples for the self-supervised loss: (I_{t-1}, I_t, I_{t+1}, I_t^s) at the training size,
// with intrinsics and the signed stereo baseline, from any dataset the readers open (KITTI raw with
// a split file, KITTI odometry, EuRoC, everything `d3vo synth` writes). Augmentation (horizontal
// flip that swaps the stereo roles, colour jitter) is the same for all images of a sample and is
// decided by (seed, step, slot) alone, so a resumed run sees exactly the batches an uninterrupted
// one would. Torch-free: the trainer turns samples into tensors.
#pragma once

#include <array>
#include <condition_variable>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "common/config.h"
#include "common/dataset.h"
#include "common/image.h"

namespace d3vo {

struct TrainDataOptions {
  std::string split;      // "" : every frame with both neighbours; else a split file (folder frame l|r).
  std::string val_split;  // Validation split file ("" : every val_every-th frame of the data).
  std::string val_data;   // Validate on this dataset folder instead (e.g. a drive of another seed).
  int val_every = 20;     // Without val_split: every Nth frame is held out for validation (0: none).
  int width = 416;        // Training size (multiples of 32); images are resized to it.
  int height = 128;
  bool flip = true;                 // Horizontal flip with probability 0.5 (stereo roles swapped).
  double colour_jitter = 0.2;       // Brightness / contrast / saturation factors in [1 - j, 1 + j], p = 0.5.
  double hue_jitter = 0.05;         // Hue rotation in [-h, h] turns.
  double static_threshold = 0.003;  // Mean |I_t - I_{t+1}| below this: a static frame, skipped (0: keep all).
  // Added to the stereo pair's disparities (pixels at the dataset's size): the right images are
  // shifted left by it as they are read, so that the stereo warp trains the depth the corrected
  // rig sees. With estimate_disparity_offset each dataset's own estimate (common/stereo_matching.h,
  // as `d3vo vo --depth stereo` makes it) replaces it where it is determined.
  double disparity_offset = 0.0;
  bool estimate_disparity_offset = true;
  int loader_threads = 2;  // Threads decoding and augmenting batches ahead of the training step.
  int prefetch = 4;        // Batches prepared ahead.

  template <class V>
  void VisitFields(V& v) {
    v("split", split);
    v("val_split", val_split);
    v("val_data", val_data);
    v("val_every", val_every);
    v("width", width);
    v("height", height);
    v("flip", flip);
    v("colour_jitter", colour_jitter);
    v("hue_jitter", hue_jitter);
    v("static_threshold", static_threshold);
    v("disparity_offset", disparity_offset);
    v("estimate_disparity_offset", estimate_disparity_offset);
    v("loader_threads", loader_threads);
    v("prefetch", prefetch);
  }
  void Check(const std::string& prefix) const;
};

// One sample, images RGB interleaved [0, 1] at the training size.
struct TrainingSample {
  RgbImage target, prev, next, stereo;
  std::array<double, 4> intrinsics{};  // fx, fy, cx, cy at the training size.
  // The stereo image's camera sits at +baseline along x of the target camera (negative: to its left).
  double baseline = 0;
  size_t item = 0;  // Index into the list the sample came from.
  bool flipped = false;
};

// A frame of a dataset usable as a target: its neighbours and the other camera exist.
struct TrainingItem {
  int dataset = 0;
  size_t frame = 0;
  Side side = Side::kLeft;  // The camera of the target image.
};

class TrainingSet {
 public:
  // Opens `data` (a dataset folder, or with a split file the root its folders are relative to) and
  // lists the training and validation items. Throws IoError / DataError naming what is missing.
  TrainingSet(const std::string& data, const TrainDataOptions& options);

  const std::vector<TrainingItem>& train_items() const { return train_; }
  const std::vector<TrainingItem>& val_items() const { return val_; }
  const StereoDataset& dataset(int index) const { return *datasets_[static_cast<size_t>(index)]; }
  int num_datasets() const { return static_cast<int>(datasets_.size()); }
  // A sample without augmentation (validation) or with the augmentation decided by `seed`.
  TrainingSample Load(const TrainingItem& item, std::optional<uint64_t> augmentation_seed) const;
  // The synthetic ground-truth depth of the item's target image at the dataset's own size, if any.
  std::optional<GreyImage> GroundTruthDepth(const TrainingItem& item) const;
  // Mean |I_t - I_{t+1}| of a sample (for the static-frame test).
  static double MotionScore(const TrainingSample& sample);
  const TrainDataOptions& options() const { return options_; }
  // The disparity offset each dataset's right images are read with (pixels at its size).
  double disparity_offset(int index) const { return offsets_[static_cast<size_t>(index)]; }
  // "kitti-raw 2 drives, 1180 train / 60 val items at 416x128".
  std::string Describe() const;

 private:
  TrainDataOptions options_;
  std::vector<std::unique_ptr<StereoDataset>> datasets_;
  std::vector<std::optional<SyntheticGroundTruth>> ground_truth_;
  std::vector<double> offsets_;
  std::vector<TrainingItem> train_, val_;
};

// Batches for steps 0, 1, 2, ... prepared by loader threads: batch k holds the items at positions
// k*B .. k*B+B-1 of epoch (k / steps_per_epoch)'s permutation (seeded by seed and epoch); a static
// sample is replaced by the next non-static one of the permutation. Deterministic in (seed, step).
// As rank R of W (data-parallel training), it makes slots R*B/W .. (R+1)*B/W-1 of each batch (the
// same samples and augmentation as those slots of one process's batch: the ranks' shards are
// disjoint and together the batch), and takes its replacements for static samples from every W-th
// spare item of the permutation, starting at its own rank's.
class BatchLoader {
 public:
  BatchLoader(const TrainingSet& set, int batch_size, uint64_t seed, long first_step, int rank = 0,
              int world_size = 1);
  ~BatchLoader();
  BatchLoader(const BatchLoader&) = delete;
  BatchLoader& operator=(const BatchLoader&) = delete;

  long steps_per_epoch() const { return steps_per_epoch_; }
  // The batch of `step` (steps must be asked for in increasing order). Rethrows a loader error.
  std::vector<TrainingSample> Next();
  // Which items batch `step` uses (before static replacement: the whole batch, then the spares), for tests.
  std::vector<size_t> PlannedItems(long step) const;
  // Samples skipped as static so far.
  long static_skipped() const;

 private:
  std::vector<TrainingSample> MakeBatch(long step);
  void Work();

  const TrainingSet& set_;
  int batch_size_;
  int rank_, world_size_;
  uint64_t seed_;
  long steps_per_epoch_;
  long next_to_make_, next_to_give_;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::map<long, std::vector<TrainingSample>> ready_;
  // The error of the earliest step whose batch could not be made (a damaged image, say), and that
  // step: the batches before it are still handed out, so that training stops right at it.
  std::exception_ptr error_;
  long error_step_ = -1;
  bool stop_ = false;
  long static_skipped_ = 0;
  std::vector<std::thread> threads_;
};

}  // namespace d3vo

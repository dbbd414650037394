// The standard depth metrics (common/depth_metrics.h) of a model, or of maps another tool wrote,
// against ground truth: the KITTI Eigen split from raw velodyne scans (built once, then cached), a
// rendered dataset's exact depth, or a folder of depth maps. Beside the mean: the metrics per
// ground-truth depth range, per surface kind of a render, the worst frames' error maps, and, with a
// model on a render, what the VO's deep terms are fed (the right-depth head, the uncertainty's
// ranking of the errors, PoseNet on consecutive frames). `d3vo eval-depth` is its command line.
// Torch-free header (the model runs in the implementation).
#pragma once

#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "common/config.h"
#include "common/kitti_depth.h"
#include "infer/precision.h"

namespace d3vo {

// The `eval_depth` options.
struct DepthEvaluationOptions {
  double min_depth = 1e-3;  // Ground truth outside (min_depth, max_depth) is not compared; predictions
  double max_depth = 80.0;  // are clamped to the same range (the literature's 1e-3 .. 80 m).
  bool garg_crop = true;    // KITTI split: compare inside Garg et al.'s crop only.
  // Frames of a dataset folder, "first:end" as Python slices (negative counts from the end;
  // "" = all), e.g. "1:-1" for the frames with both neighbours (what training validates on).
  std::string frames;
  int worst_frames = 5;  // Error maps of the worst frames by abs_rel (0: none).
  int batch = 4;
  int loader_threads = 2;
  bool focal_scaling = true;  // As `d3vo infer` (the dataset's fx against the training camera's).
  // Where the ground truth built from velodyne scans is kept between runs: "auto" =
  // $XDG_CACHE_HOME/d3vo or ~/.cache/d3vo; "" = no cache.
  std::string cache_dir = "auto";
  // Several velodyne points on one pixel of the KITTI split's ground truth: "as_published" (the maps
  // the literature's figures are computed on, Monodepth2's export with its index collision at the
  // image's left edge) or "nearest" (the nearest point everywhere). common/kitti_depth.h.
  VelodyneDuplicates velodyne_duplicates = VelodyneDuplicates::kAsPublished;
  std::vector<int> input_size;      // As `d3vo infer`'s: the networks' [width, height]; empty: the model's.
  Precision precision = Precision::kFloat;  // As `d3vo infer`'s: DepthNet's arithmetic, float | bf16.
  // With --model on a render: also what the VO's deep terms are fed: the right-depth head against
  // the right image's exact depth (virtual stereo), how the uncertainty ranks the depth errors (the
  // uncertainty weights), PoseNet's relative pose and a, b on consecutive frames against the true
  // poses and exposures (the pose prior and factors).
  bool term_inputs = true;

  template <class V>
  void VisitFields(V& v) {
    v("min_depth", min_depth);
    v("max_depth", max_depth);
    v("garg_crop", garg_crop);
    v("frames", frames);
    v("worst_frames", worst_frames);
    v("batch", batch);
    v("loader_threads", loader_threads);
    v("focal_scaling", focal_scaling);
    v("cache_dir", cache_dir);
    v("velodyne_duplicates", velodyne_duplicates);
    v("input_size", input_size);
    v("precision", precision);
    v("term_inputs", term_inputs);
  }
  void Check(const std::string& prefix) const {
    CheckModelInputSize(prefix, "input_size", input_size);
    CheckRange(prefix, "min_depth", min_depth, 0.0, 1e6);
    CheckRange(prefix, "max_depth", max_depth, min_depth, 1e7);
    CheckRange(prefix, "worst_frames", worst_frames, 0, 1000);
    CheckRange(prefix, "batch", batch, 1, 256);
    CheckRange(prefix, "loader_threads", loader_threads, 1, 64);
  }
};
// What is evaluated against what, and where the results go.
struct DepthEvaluationInputs {
  std::string data;   // KITTI raw root (with `split`) or a dataset folder; "" with `gt` and `pred`.
  std::string split;  // Split file (KITTI raw): velodyne ground truth.
  std::string gt;     // A folder of ground-truth maps NAME.pfm / NAME.png instead.
  std::string model;  // Predict with this model file ...
  std::string pred;   // ... or read these maps (NAME.pfm / NAME.png); neither: write_gt only.
  std::string write_gt;  // Also write the ground truth used here, NAME.pfm per frame ("": no).
  bool median_scaling = false;  // Scale each prediction by median(truth) / median(prediction).
  bool skip_missing = false;    // Leave out (and count) frames without ground truth or image.
  std::string device = "cpu";   // The model's.
  // per_image.csv, metrics.json and error_maps/ go here (needed with a model or maps).
  std::string out;
  // Called once the frames and their ground truth are known to be there, before anything is
  // written to `out` (the command prepares the folder and writes its resolved config there), so
  // that bad input leaves an earlier run in it untouched.
  std::function<void()> prepare_out;
};

struct DepthEvaluation {
  size_t ground_truth_written = 0;  // Frames whose ground truth went to write_gt.
  // metrics.json's record (the mean metrics, frames, sources, per range / surface, term inputs,
  // worst frames); null when nothing was predicted (write_gt alone).
  Json metrics;
};

// Throws ConfigError for inputs that do not go together, IoError for a missing file (naming the
// first; skip_missing leaves such frames out and counts them), DataError for unusable content (a
// prediction of another size, NaN depths, no valid ground truth), InterruptedError on SIGINT.
DepthEvaluation EvaluateDepth(const DepthEvaluationOptions& options, const DepthEvaluationInputs& inputs);

// The record of EvaluateDepth as a person reads it: the metrics table, the depth ranges, the
// surfaces, the term inputs, and the files written under `out`.
std::string DepthEvaluationReport(const Json& metrics, const std::string& out);

}  // namespace d3vo

// Inference time of DepthNet and PoseNet (eval mode, no gradients) at 512x256 (the reference
// shape) and 416x128, batch 1 by default:
//
//   build/infer/infer_bench [--threads N] [--runs N] [--batch B] [--width W --height H] [--profile FILE]
//
// Prints the median over the runs. Timings on a shared machine vary; compare runs made one after
// the other. End-to-end images/s including I/O are what `d3vo infer` prints at its end.
#include <cstdlib>
#include <iomanip>
#include <iostream>
#include <string>
#include <utility>
#include <vector>

#include <torch/csrc/autograd/profiler_legacy.h>

#include "common/malloc_tuning.h"
#include "infer/depth_model.h"
#include "train/torch_runtime.h"

int main(int argc, char** argv) {
  d3vo::KeepLargeAllocationsMapped();
  int threads = 2, runs = 10, batch = 1, width = 0, height = 0;
  std::string profile;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string flag = argv[i];
    const int value = std::atoi(argv[i + 1]);
    if (flag == "--profile")
      profile = argv[i + 1];
    else if (flag == "--threads")
      threads = value;
    else if (flag == "--runs")
      runs = value;
    else if (flag == "--batch")
      batch = value;
    else if (flag == "--width")
      width = value;
    else if (flag == "--height")
      height = value;
    else {
      std::cerr << "unknown flag " << flag << "\n";
      return 2;
    }
  }
  if (runs < 1 || batch < 1) {
    std::cerr << "--runs and --batch must be at least 1\n";
    return 2;
  }
  d3vo::ConfigureTorchThreads(threads);
  if (!profile.empty()) {
    // One run of each network at 512x256 (or the given size) under the autograd profiler: a Chrome
    // trace that scripts/profile_summary.py sums per operator.
    d3vo::BenchmarkInference(width > 0 ? width : 512, height > 0 ? height : 256, batch, 1,
                             d3vo::InferenceVariant::kOneDnn, [&] { return std::make_shared<torch::autograd::profiler::RecordProfile>(profile); });
    std::cout << "wrote " << profile << "\n";
    return 0;
  }
  std::vector<std::pair<int, int>> shapes = {{512, 256}, {416, 128}};
  if (width > 0 && height > 0) shapes = {{width, height}};
  std::cout << "inference, batch " << batch << ", " << threads << " threads, " << d3vo::TorchDescription()
            << ", median of " << runs << " runs (ms)\n"
            << "size       DepthNet   PoseNet   speed-up (DepthNet, PoseNet)\n";
  // The baseline in the same run: the networks as training runs them.
  const std::pair<d3vo::InferenceVariant, const char*> variants[] = {
      {d3vo::InferenceVariant::kAsTrained, "as in training (4 scales, batch norm)"},
      {d3vo::InferenceVariant::kFolded, "scale 0 only, batch norms folded"},
      {d3vo::InferenceVariant::kChannelsLast, "the same, channels-last layout"},
      {d3vo::InferenceVariant::kOneDnn, "the same, oneDNN weights packed once (d3vo infer)"}};
  for (const auto& [w, h] : shapes) {
    d3vo::InferenceTiming base;
    for (const auto& [variant, name] : variants) {
      const d3vo::InferenceTiming t = d3vo::BenchmarkInference(w, h, batch, runs, variant);
      if (base.depth_ms == 0) base = t;
      std::cout << std::fixed << std::setprecision(1) << std::setw(3) << w << "x" << std::left << std::setw(6) << h
                << std::right << std::setw(10) << t.depth_ms << std::setw(10) << t.pose_ms << std::setprecision(2)
                << std::setw(8) << base.depth_ms / t.depth_ms << "x " << std::setw(5) << base.pose_ms / t.pose_ms
                << "x  " << name << "\n";
    }
  }
  return 0;
}

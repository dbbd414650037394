// Inference time of DepthNet and PoseNet (eval mode, no gradients) at 512x256 (the reference
// shape) and 416x128, batch 1 by default:
//
//   build/infer/infer_bench [--threads N] [--runs N] [--batch B] [--width W --height H] [--profile FILE]
//
// Prints the median over the runs. Timings on a shared machine vary; compare runs made one after
// the other. Beside them, measured in the same run: the networks' convolution arithmetic, the rate
// each variant reaches, and this machine's dense matrix-product rate (the ceiling for convolutions
// here), from which the least time the networks can take on it follows. End-to-end images/s
// including I/O are what `d3vo infer` prints at its end.
#include <torch/csrc/autograd/profiler_legacy.h>

#include <cstdlib>
#include <iomanip>
#include <iostream>
#include <string>
#include <utility>
#include <vector>

#include "common/malloc_tuning.h"
#include "infer/depth_model.h"
#include "infer/torch_runtime.h"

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
                             d3vo::InferenceVariant::kOneDnn,
                             [&] { return std::make_shared<torch::autograd::profiler::RecordProfile>(profile); });
    std::cout << "wrote " << profile << "\n";
    return 0;
  }
  std::vector<std::pair<int, int>> shapes = {{512, 256}, {416, 128}};
  if (width > 0 && height > 0) shapes = {{width, height}};
  std::cout << "inference, batch " << batch << ", " << threads << " threads, " << d3vo::TorchDescription()
            << ", median of " << runs << " runs (ms)\n";
  const double machine_gflops = d3vo::MeasureMatmulGflops();
  std::cout << std::fixed << std::setprecision(0) << "this machine now: a 2048x2048 matrix product at "
            << machine_gflops << " GFLOP/s (best of 5)\n"
            << "size       DepthNet   PoseNet   speed-up (DepthNet, PoseNet)  GFLOP/s (DepthNet, PoseNet)\n";
  // The baseline in the same run: the networks as training runs them.
  const std::pair<d3vo::InferenceVariant, const char*> variants[] = {
      {d3vo::InferenceVariant::kAsTrained, "as in training (4 scales, batch norm)"},
      {d3vo::InferenceVariant::kFolded, "scale 0 only, batch norms folded"},
      {d3vo::InferenceVariant::kChannelsLast, "the same, channels-last layout"},
      {d3vo::InferenceVariant::kOneDnnDirect, "the same, one oneDNN graph (weights packed once, blocked layout)"},
      {d3vo::InferenceVariant::kOneDnn, "the same, Winograd where oneDNN has it (d3vo infer)"},
      {d3vo::InferenceVariant::kOneDnnBf16, "the same graph in bfloat16, direct (precision bf16)"}};
  std::string no_bf16;
  const bool bf16 = d3vo::Bfloat16InferenceOffered(&no_bf16);
  if (!bf16) std::cout << "(no bfloat16 row: " << no_bf16 << ")\n";
  for (const auto& [w, h] : shapes) {
    d3vo::InferenceTiming base, folded;
    for (const auto& [variant, name] : variants) {
      if (variant == d3vo::InferenceVariant::kOneDnnBf16 && !bf16) continue;
      d3vo::InferenceTiming t = d3vo::BenchmarkInference(w, h, batch, runs, variant);
      if (base.depth_ms == 0) base = t;
      if (variant == d3vo::InferenceVariant::kFolded) folded = t;
      if (t.depth_gflop == 0) t.depth_gflop = folded.depth_gflop, t.pose_gflop = folded.pose_gflop;  // oneDNN
      std::cout << std::fixed << std::setprecision(1) << std::setw(3) << w << "x" << std::left << std::setw(6) << h
                << std::right << std::setw(10) << t.depth_ms << std::setw(10) << t.pose_ms << std::setprecision(2)
                << std::setw(8) << base.depth_ms / t.depth_ms << "x " << std::setw(5) << base.pose_ms / t.pose_ms << "x"
                << std::setprecision(0) << std::setw(14) << t.depth_gflop / t.depth_ms * 1e3 << std::setw(9)
                << t.pose_gflop / t.pose_ms * 1e3 << "  " << name << "\n";
    }
    std::cout << std::setprecision(2) << "  convolutions per forward (scale 0 only): DepthNet " << folded.depth_gflop
              << " GFLOP, PoseNet " << folded.pose_gflop
              << " GFLOP; at this machine's matrix-product rate direct convolutions take at least "
              << std::setprecision(1) << folded.depth_gflop / machine_gflops * 1e3 << " ms and "
              << folded.pose_gflop / machine_gflops * 1e3
              << " ms (Winograd does fewer multiplications, bfloat16 cheaper ones: their GFLOP/s count the direct"
                 " arithmetic)\n";
    if (w == 512 && h == 256 && batch == 1) {
      // The targets of 55 ms and 7 ms (set where a plain implementation took 80 and 13 ms).
      std::cout << std::setprecision(0) << "  the targets 55 ms / 7 ms need " << folded.depth_gflop / 0.055 << " / "
                << folded.pose_gflop / 0.007 << " GFLOP/s: " << std::setprecision(2)
                << folded.depth_gflop / 0.055 / machine_gflops << "x / " << folded.pose_gflop / 0.007 / machine_gflops
                << "x this machine's matrix-product rate\n";
    }
  }
  return 0;
}

// Speed of one full D3VO training step (DepthNet, PoseNet for the 3 pairs, every loss term,
// backward, Adam), per part, at 512x256 batch 4 (the reference shape) and 416x128:
//
//   build/train/train_bench [--threads N] [--steps N] [--width W --height H --batch B] [--loss PRESET]
//
// Prints the median over the steps and the process's peak memory. Timings on a shared machine vary;
// compare runs made one after the other. Beside them, measured in the same run: the step's
// convolution arithmetic and this machine's dense matrix-product rate, from which the least time a
// step of these networks can take on it follows.
#include <cstdlib>
#include <iomanip>
#include <iostream>
#include <string>

#include <torch/csrc/autograd/profiler_legacy.h>

#include "common/malloc_tuning.h"
#include "infer/torch_runtime.h"
#include "train/trainer.h"

int main(int argc, char** argv) {
  d3vo::KeepLargeAllocationsMapped();
  int threads = 0, steps = 5, width = 0, height = 0, batch = 4;
  std::string loss = "full", profile;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string flag = argv[i], value = argv[i + 1];
    if (flag == "--threads")
      threads = std::atoi(value.c_str());
    else if (flag == "--steps")
      steps = std::atoi(value.c_str());
    else if (flag == "--width")
      width = std::atoi(value.c_str());
    else if (flag == "--height")
      height = std::atoi(value.c_str());
    else if (flag == "--batch")
      batch = std::atoi(value.c_str());
    else if (flag == "--loss")
      loss = value;
    else if (flag == "--profile")
      profile = value;
    else {
      std::cerr << "unknown flag " << flag << "\n";
      return 2;
    }
  }
  d3vo::ConfigureTorchThreads(threads);
  if (!profile.empty()) {
    // One step of the default loss under the autograd profiler: a Chrome trace (chrome://tracing)
    // with every operator, forward and backward; scripts/profile_summary.py sums it per operator.
    const int w = width > 0 ? width : 512, h = height > 0 ? height : 256;
    d3vo::BenchmarkTrainingStep(w, h, batch, 1, d3vo::LossOptions::Preset(loss), [&] {
      return std::make_unique<torch::autograd::profiler::RecordProfile>(profile);
    });
    std::cout << "wrote " << profile << "\n";
    return 0;
  }
  std::vector<std::pair<int, int>> shapes = {{512, 256}, {416, 128}};
  if (width > 0 && height > 0) shapes = {{width, height}};
  std::cout << "one training step, loss '" << loss << "', batch " << batch << ", " << d3vo::TorchDescription()
            << ", median of " << steps << " steps (ms)\n";
  const double machine_gflops = d3vo::MeasureMatmulGflops();
  std::cout << std::fixed << std::setprecision(0) << "this machine now: a 2048x2048 matrix product at "
            << machine_gflops << " GFLOP/s (best of 5)\n"
            << "size       networks      loss  backward  optimizer     total   peak RSS  speed-up\n";
  // The baselines in the same run: the plain tensor-operation loss (SSIM statistics per source and
  // scale, grid_sample warps), then with the shared target statistics and fused photometric error,
  // then also with the fused warp (the default); and the default with each scale's loss at the
  // scale's own resolution (train.loss.full_resolution_scales=false).
  struct Variant {
    bool shared, fused_warp, full_resolution;
    const char* name;
  };
  const Variant variants[] = {{false, false, true, "plain tensor operations"},
                              {true, false, true, "+ shared target statistics, fused SSIM"},
                              {true, true, true, "+ fused warp (default)"},
                              {true, true, false, "the default, each scale at its own resolution"}};
  for (const auto& [w, h] : shapes) {
    double plain = 0, forward_gflop = 0;
    for (const Variant& v : variants) {
      d3vo::LossOptions options = d3vo::LossOptions::Preset(loss);
      options.shared_target_statistics = v.shared;
      options.fused_warp = v.fused_warp;
      options.full_resolution_scales = v.full_resolution;
      // The arithmetic is the same for every variant: counted with the first.
      const d3vo::StepTiming t = d3vo::BenchmarkTrainingStep(w, h, batch, steps, options, {}, plain == 0);
      if (plain == 0) plain = t.total_ms, forward_gflop = t.forward_conv_gflop;
      std::cout << std::fixed << std::setprecision(0) << std::setw(3) << w << "x" << std::left << std::setw(6) << h
                << std::right << std::setw(9) << t.networks_ms << std::setw(10) << t.loss_ms << std::setw(10)
                << t.backward_ms << std::setw(11) << t.optimizer_ms << std::setw(10) << t.total_ms << std::setw(8)
                << t.peak_rss_mb << " MB  " << std::setprecision(2) << plain / t.total_ms << "x  " << v.name << "\n";
    }
    // The networks' convolutions alone, forward and the two gradients, at this machine's
    // matrix-product rate: no implementation of these networks steps faster here.
    const double bound_ms = 3 * forward_gflop / machine_gflops * 1e3;
    std::cout << std::setprecision(1) << "  convolutions: " << forward_gflop << " GFLOP forward, about "
              << 2 * forward_gflop << " backward; at this machine's matrix-product rate at least "
              << std::setprecision(0) << bound_ms << " ms per step\n";
    if (w == 512 && h == 256 && batch == 4) {
      std::cout << "  the target of 1.2 s (set where a straightforward implementation took 3.5 s) needs "
                << 3 * forward_gflop / 1.2 << " GFLOP/s for the convolutions alone: " << std::setprecision(2)
                << 3 * forward_gflop / 1.2 / machine_gflops << "x this machine's matrix-product rate\n";
    }
  }
  return 0;
}

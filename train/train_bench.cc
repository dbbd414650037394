// Speed of one full D3VO training step (DepthNet, PoseNet for the 3 pairs, every loss term,
// backward, Adam), per part, at 512x256 batch 4 (the reference shape) and 416x128:
//
//   build/train/train_bench [--threads N] [--steps N] [--width W --height H --batch B] [--loss PRESET]
//
// Prints the median over the steps and the process's peak memory. Timings on a shared machine vary;
// compare runs made one after the other.
#include <cstdlib>
#include <iomanip>
#include <iostream>
#include <string>

#include "common/malloc_tuning.h"
#include "train/torch_runtime.h"
#include "train/trainer.h"

int main(int argc, char** argv) {
  d3vo::KeepLargeAllocationsMapped();
  int threads = 0, steps = 5, width = 0, height = 0, batch = 4;
  std::string loss = "full";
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
    else {
      std::cerr << "unknown flag " << flag << "\n";
      return 2;
    }
  }
  d3vo::ConfigureTorchThreads(threads);
  std::vector<std::pair<int, int>> shapes = {{512, 256}, {416, 128}};
  if (width > 0 && height > 0) shapes = {{width, height}};
  std::cout << "one training step, loss '" << loss << "', batch " << batch << ", " << d3vo::TorchDescription()
            << ", median of " << steps << " steps (ms)\n"
            << "size       networks      loss  backward  optimizer     total   peak RSS\n";
  // The baseline (the target's SSIM statistics per source and scale, the plain way) in the same run.
  for (const auto& [w, h] : shapes) {
    double totals[2] = {0, 0};
    for (const bool shared : {false, true}) {
      d3vo::LossOptions options = d3vo::LossOptions::Preset(loss);
      options.shared_target_statistics = shared;
      const d3vo::StepTiming t = d3vo::BenchmarkTrainingStep(w, h, batch, steps, options);
      totals[shared] = t.total_ms;
      std::cout << std::fixed << std::setprecision(0) << std::setw(3) << w << "x" << std::left << std::setw(6) << h
                << std::right << std::setw(9) << t.networks_ms << std::setw(10) << t.loss_ms << std::setw(10)
                << t.backward_ms << std::setw(11) << t.optimizer_ms << std::setw(10) << t.total_ms << std::setw(8)
                << t.peak_rss_mb << " MB  " << (shared ? "shared target statistics" : "baseline (plain SSIM)") << "\n";
    }
    std::cout << std::setprecision(2) << "  speed-up over the baseline: " << totals[0] / totals[1] << "x\n";
  }
  return 0;
}

#include "train/torch_runtime.h"

#include <ATen/Context.h>
#include <ATen/Parallel.h>
#include <torch/cuda.h>
#include <torch/version.h>

#include <thread>

#include "common/error.h"

namespace d3vo {

void ConfigureTorchThreads(int threads) {
  if (threads <= 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  at::set_num_threads(threads);
}

bool CudaAvailable() { return torch::cuda::is_available(); }

void RequireDevice(const std::string& device) {
  if (device == "cpu") return;
  D3VO_CHECK_AS(ConfigError, device == "cuda", "unknown device '" << device << "', expected cpu|cuda");
  D3VO_CHECK_AS(ConfigError, at::hasCUDA(),
                "--device cuda: this build links a CPU-only libtorch; build against a CUDA libtorch "
                "(CMAKE_PREFIX_PATH=/path/to/libtorch) or use --device cpu");
  D3VO_CHECK_AS(ConfigError, torch::cuda::device_count() > 0, "--device cuda: no GPU is visible to this process");
}

std::string TorchDescription() {
  std::string text = "libtorch " TORCH_VERSION;
  if (CudaAvailable()) {
    text += " (CUDA, " + std::to_string(torch::cuda::device_count()) + " GPU(s))";
  } else {
    text += at::hasCUDA() ? " (CUDA build, no GPU visible)" : " (CPU)";
  }
  return text + ", " + std::to_string(at::get_num_threads()) + " thread(s)";
}

}  // namespace d3vo

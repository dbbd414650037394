#include "train/torch_runtime.h"

#include <ATen/Context.h>
#include <ATen/Parallel.h>
#include <ATen/ops/mm.h>
#include <ATen/ops/rand.h>
#include <ATen/record_function.h>
#include <torch/cuda.h>
#include <torch/version.h>

#include <algorithm>
#include <chrono>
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

double MeasureMatmulGflops(int size, int repeats) {
  const at::Tensor a = at::rand({size, size}), b = at::rand({size, size});
  at::Tensor c = at::mm(a, b);  // Warm-up.
  double best = 0;
  for (int i = 0; i < repeats; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    c = at::mm(a, b);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    best = std::max(best, 2.0 * size * size * static_cast<double>(size) / s * 1e-9);
  }
  return best;
}

namespace {
// Multiply-adds of aten::conv2d calls seen by ConvolutionGflop's observer (on the calling thread).
thread_local double conv_multiply_adds = 0;

std::unique_ptr<at::ObserverContext> CountConvolution(const at::RecordFunction& fn) {
  if (std::string(fn.name()) != "aten::conv2d") return nullptr;
  // conv2d(input, weight, bias, stride, padding, dilation, groups); a one-element list applies to
  // both dimensions.
  const auto inputs = fn.inputs();
  if (inputs.size() < 7 || !inputs[0].isTensor() || !inputs[1].isTensor()) return nullptr;
  const at::Tensor& x = inputs[0].toTensor();
  const at::Tensor& w = inputs[1].toTensor();
  if (x.dim() != 4 || w.dim() != 4) return nullptr;
  const auto entry = [&](int k, int d) {
    const std::vector<int64_t> v = inputs[static_cast<size_t>(k)].toIntVector();
    return v.size() == 1 ? v[0] : v[static_cast<size_t>(d)];
  };
  double outputs = static_cast<double>(x.size(0) * w.size(0));
  for (int d = 0; d < 2; ++d) {
    const int64_t span = entry(5, d) * (w.size(2 + d) - 1) + 1;
    outputs *= static_cast<double>((x.size(2 + d) + 2 * entry(4, d) - span) / entry(3, d) + 1);
  }
  conv_multiply_adds += outputs * static_cast<double>(w.size(1) * w.size(2) * w.size(3));
  return nullptr;
}
}  // namespace

double ConvolutionGflop(const std::function<void()>& work) {
  conv_multiply_adds = 0;
  const at::CallbackHandle handle =
      at::addThreadLocalCallback(at::RecordFunctionCallback(&CountConvolution).needsInputs(true));
  try {
    work();
  } catch (...) {
    at::removeCallback(handle);
    throw;
  }
  at::removeCallback(handle);
  return 2.0 * conv_multiply_adds * 1e-9;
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

#include "infer/torch_runtime.h"

#include <ATen/Context.h>
#include <ATen/Parallel.h>
#include <ATen/ops/mm.h>
#include <ATen/ops/rand.h>
#include <ATen/record_function.h>
#include <torch/cuda.h>
#include <torch/version.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <new>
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

bool IsOutOfMemory(const std::exception& error, double* bytes) {
  if (bytes != nullptr) *bytes = 0;
  if (dynamic_cast<const std::bad_alloc*>(&error) != nullptr) return true;
  const std::string text = error.what();
  // libtorch: "DefaultCPUAllocator: can't allocate memory: you tried to allocate 123 bytes", and
  // CUDA's "CUDA out of memory. Tried to allocate 2.00 GiB".
  const bool cpu = text.find("can't allocate memory") != std::string::npos;
  const bool cuda = text.find("out of memory") != std::string::npos;
  // oneDNN (the inference path) when it cannot allocate a tensor's buffer.
  const bool onednn = text.find("could not create a memory object") != std::string::npos;
  if (!cpu && !cuda && !onednn) return false;
  if (bytes != nullptr && cpu) {
    const std::string marker = "you tried to allocate ";
    const size_t at = text.find(marker);
    if (at != std::string::npos) *bytes = std::strtod(text.c_str() + at + marker.size(), nullptr);
  }
  return true;
}

std::string FormatBytes(double bytes) {
  char text[32];
  if (bytes >= 1e9) {
    std::snprintf(text, sizeof(text), "%.1f GB", bytes / 1e9);
  } else {
    std::snprintf(text, sizeof(text), "%.0f MB", std::max(1.0, bytes / 1e6));
  }
  return text;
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

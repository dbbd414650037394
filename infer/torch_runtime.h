// Process-wide libtorch settings: thread count and device selection.
#pragma once

#include <exception>
#include <functional>
#include <string>

namespace d3vo {

// Sets libtorch's intra-op thread count (libtorch defaults to 1 thread on these machines).
// threads <= 0 means "all hardware threads".
void ConfigureTorchThreads(int threads);

// True when this libtorch build has CUDA and at least one GPU is visible.
bool CudaAvailable();

// Throws ConfigError unless `device` is "cpu", or "cuda" with CUDA available (the message says
// whether the build lacks CUDA or no GPU is visible).
void RequireDevice(const std::string& device);

// This machine's dense single-precision rate now: GFLOP/s of a size x size matrix product on the
// configured threads, the best of `repeats`. The ceiling that convolution layers (lowered to such
// products) can approach here; benchmarks print it beside their times, measured in the same run.
double MeasureMatmulGflops(int size = 2048, int repeats = 5);

// The convolution arithmetic that `work` runs on this thread: 2 x the multiply-adds of every
// aten::conv2d call (from its input and weight shapes, stride, padding, dilation; groups are not
// supported), in GFLOP. Other operators, and convolutions called below conv2d (oneDNN directly),
// are not counted.
double ConvolutionGflop(const std::function<void()>& work);

// True when `error` is libtorch's (or the C++ library's) out-of-memory failure; `bytes`, when given,
// receives the size of the allocation that failed (0 when the message does not say).
bool IsOutOfMemory(const std::exception& error, double* bytes = nullptr);

// "1.2 GB" / "340 MB" for a message.
std::string FormatBytes(double bytes);

// "libtorch 1.13.1 (CPU)" or "... (CUDA, 2 GPUs)".
std::string TorchDescription();

}  // namespace d3vo

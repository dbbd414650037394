// Process-wide libtorch settings: thread count and device selection.
#pragma once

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

// "libtorch 1.13.1 (CPU)" or "... (CUDA, 2 GPUs)".
std::string TorchDescription();

}  // namespace d3vo

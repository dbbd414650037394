// A chain of convolutions, each followed by ReLU, run directly through oneDNN (the library
// libtorch's own CPU convolutions use): weights reordered once, ReLU fused into each convolution,
// the activations kept in the layouts oneDNN chooses between layers, and the primitives made once
// per input shape. PoseNet at inference runs its 7 convolutions this way (build/infer/infer_bench
// measures it against the same convolutions through ATen).
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <memory>
#include <vector>

namespace d3vo {

class OneDnnConvChain {
 public:
  struct Layer {
    at::Tensor weight, bias;  // Dense float [out, in, k, k] and [out].
    int64_t stride = 1, padding = 0;
  };
  // `bf16`: activations and weights in bfloat16, products accumulated in float (a ConfigError where
  // this CPU has no such kernels).
  explicit OneDnnConvChain(std::vector<Layer> layers, bool bf16 = false);
  ~OneDnnConvChain();
  OneDnnConvChain(const OneDnnConvChain&) = delete;
  OneDnnConvChain& operator=(const OneDnnConvChain&) = delete;

  // The chain on the channel concatenation of `parts` (each a CPU float [B, C_i, H, W]), every
  // value mapped to (v - mean) / std on the way: one pass that writes the first convolution's input
  // (PoseNet's two images, normalized and stacked). Returns the last layer's output, dense NCHW.
  at::Tensor Forward(const std::vector<at::Tensor>& parts, double mean, double std);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace d3vo

// DepthNet's inference (scale 0 only, batch norms folded) run as one oneDNN graph: every
// convolution with its activation fused (ReLU, ELU, sigmoid; the residual add as a sum post-op),
// the max pooling in oneDNN, the decoder's reflection padding, 2x nearest upsampling and skip
// concatenation as one copy pass into the next convolution's padded input, and every activation
// kept in oneDNN's blocked layout (16 channels per block with AVX-512, 8 otherwise) from the first
// convolution to the head. The 3x3 stride-1 convolutions with at least 64 channels in and out use
// Winograd transforms where oneDNN offers them (AVX-512): 2.25-4x fewer multiplications, outputs
// within 1e-5 of the network as trained (tests/infer/networks_test.cc: every inference mode; the road
// model's eval-depth metrics moved by less than 3e-7). Options::bf16 runs the same graph in
// bfloat16 (NHWC). build/infer/infer_bench measures it against the other modes.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace d3vo {

// The folded weights of DepthNet, dense float tensors [out, in, k, k] and [out].
struct OneDnnDepthWeights {
  struct Conv {
    at::Tensor weight, bias;
  };
  struct Block {
    Conv conv1, conv2, downsample;  // downsample.weight undefined where the shortcut is the identity.
    int64_t stride = 1;
  };
  Conv stem;                  // 7x7, stride 2, zero padding 3, then ReLU.
  std::vector<Block> blocks;  // layer1.0, layer1.1, ..., layer4.1.
  std::vector<Conv> upconv0;  // Index = decoder level 0..4; 3x3, reflection padding, ELU.
  std::vector<Conv> upconv1;  // The same, after upsampling and the skip concatenation.
  Conv head;                  // dispconv_0: 3x3, reflection padding, sigmoid.
};

class OneDnnDepthNet {
 public:
  struct Options {
    bool winograd = true;  // Where oneDNN has it (AVX-512); direct convolutions everywhere if false.
    // Activations and weights in bfloat16 (8 significant bits; products accumulated in float), NHWC,
    // direct convolutions: for CPUs with AMX or AVX-512 BF16 (a ConfigError where oneDNN has no
    // such kernels). Winograd does not apply.
    bool bf16 = false;
  };
  OneDnnDepthNet(OneDnnDepthWeights weights, Options options);
  ~OneDnnDepthNet();
  OneDnnDepthNet(const OneDnnDepthNet&) = delete;
  OneDnnDepthNet& operator=(const OneDnnDepthNet&) = delete;

  // [B, 3, H, W] CPU float RGB, each value mapped to (v - mean) / std on the way (H, W multiples of
  // 32) -> [B, 3, H, W] the head's sigmoid outputs (left disparity, right disparity, uncertainty).
  // Callable from several threads (one at a time runs; the buffers are shared).
  at::Tensor Forward(const at::Tensor& rgb, double mean, double std);

  // Whether this CPU has oneDNN bfloat16 convolution kernels (not the reference ones); if not, `why`.
  static bool Bfloat16Offered(std::string* why = nullptr);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace d3vo

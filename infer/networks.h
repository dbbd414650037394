// The networks of D3VO (paper Section 3.1 and its supplementary): DepthNet (a ResNet-18 encoder
// with torchvision's layer names, and a decoder with 3-channel heads at 4 scales: left disparity,
// right disparity, photometric uncertainty) and PoseNet (relative pose and affine brightness a, b).
// Images are RGB in [0, 1]; grey images are duplicated into 3 channels by the caller.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>

#include <memory>
#include <string>
#include <vector>

#include "common/image.h"

namespace d3vo {

class OneDnnConvChain;
class OneDnnDepthNet;
struct OneDnnDepthWeights;

// How a network prepared for inference runs its convolutions (all with batch norms folded):
// kFolded as training's tensors (oneDNN reorders inputs and weights at every call), kChannelsLast
// in NHWC layout, kOneDnn as one oneDNN graph with weights reordered once, activations in oneDNN's
// blocked layout throughout and Winograd convolutions where oneDNN offers them (infer/onednn_depth.h;
// PoseNet: infer/onednn_chain.h); kOneDnnDirect the same without Winograd; kOneDnnBf16 DepthNet's
// graph and PoseNet's chain in bfloat16 (CPUs with AVX-512, fast with AMX). build/infer/infer_bench
// measures them.
enum class InferenceMode { kFolded, kChannelsLast, kOneDnn, kOneDnnDirect, kOneDnnBf16 };

// torchvision's BasicBlock: conv3x3-bn-relu-conv3x3-bn + identity (or 1x1 conv-bn "downsample").
class BasicBlockImpl : public torch::nn::Module {
 public:
  BasicBlockImpl(int64_t in_channels, int64_t out_channels, int64_t stride);
  // [B, in, H, W] -> [B, out, H/stride, W/stride].
  torch::Tensor forward(const torch::Tensor& x);
  // Folds the batch norms (their running statistics) into the convolutions: inference only (the
  // module must be in eval mode; training it afterwards is refused).
  void FoldBatchNorm();
  void AddFoldedWeights(OneDnnDepthWeights* out) const;  // After FoldBatchNorm.

 private:
  torch::nn::Conv2d conv1_{nullptr}, conv2_{nullptr};
  torch::nn::BatchNorm2d bn1_{nullptr}, bn2_{nullptr};
  torch::nn::Sequential downsample_{nullptr};
  // After FoldBatchNorm: weight and bias of conv1+bn1, conv2+bn2, downsample (undefined before).
  torch::Tensor w1_, b1_, w2_, b2_, wd_, bd_;
  int64_t stride_ = 1;
};
TORCH_MODULE(BasicBlock);

// ResNet-18 without its classifier, parameter names as torchvision's `resnet18()` (conv1, bn1,
// layer1.0.conv1, ..., layer2.0.downsample.0, ...), so its state dict imports unchanged.
class ResNet18EncoderImpl : public torch::nn::Module {
 public:
  ResNet18EncoderImpl();
  // [B, 3, H, W] (already normalized) -> 5 features: 64 @ H/2, 64 @ H/4, 128 @ H/8, 256 @ H/16, 512 @ H/32.
  std::vector<torch::Tensor> forward(const torch::Tensor& x);
  static std::vector<int64_t> Channels() { return {64, 64, 128, 256, 512}; }
  void FoldBatchNorm();                                  // As BasicBlock's.
  void AddFoldedWeights(OneDnnDepthWeights* out) const;  // After FoldBatchNorm: the stem and the blocks.

 private:
  torch::Tensor w1_, b1_;  // conv1 + bn1 after FoldBatchNorm.
  torch::nn::Conv2d conv1_{nullptr};
  torch::nn::BatchNorm2d bn1_{nullptr};
  torch::nn::Sequential layer1_{nullptr}, layer2_{nullptr}, layer3_{nullptr}, layer4_{nullptr};
};
TORCH_MODULE(ResNet18Encoder);

// 3x3 convolution with reflection padding, then ELU (the decoder's upconv/iconv unit).
class ConvBlockImpl : public torch::nn::Module {
 public:
  ConvBlockImpl(int64_t in_channels, int64_t out_channels, bool elu = true);
  torch::Tensor forward(const torch::Tensor& x);
  const torch::nn::Conv2d& conv() const { return conv_; }

 private:
  torch::nn::Conv2d conv_{nullptr};
  bool elu_;
};
TORCH_MODULE(ConvBlock);

// The decoder: from the deepest feature, per level i = 4..0 upconv_i_0 (3x3 + ELU), 2x nearest
// upsampling, concatenation with encoder feature i-1, upconv_i_1 (3x3 + ELU); at levels 3..0 a 3x3
// head with sigmoid gives the 3 maps of scale i (resolution H / 2^i).
class DepthDecoderImpl : public torch::nn::Module {
 public:
  DepthDecoderImpl();
  static constexpr double kDisparityBiasInit = -3.0;  // Initial bias of the two disparity channels.
  // Features of ResNet18Encoder -> 4 tensors [B, 3, H / 2^s, W / 2^s], s = 0..3, values in (0, 1):
  // channel 0 left disparity, 1 right disparity, 2 uncertainty (before the floor DepthNet adds).
  // `scales` (1..4): the heads of scales 0..scales-1 only (inference needs scale 0).
  std::vector<torch::Tensor> forward(const std::vector<torch::Tensor>& features, int scales = 4);
  void AddWeights(OneDnnDepthWeights* out) const;  // The 5 levels and the scale-0 head.

 private:
  std::vector<ConvBlock> upconv0_, upconv1_;  // Index = level 0..4.
  std::vector<ConvBlock> heads_;              // Index = scale 0..3.
};
TORCH_MODULE(DepthDecoder);

// The 4 scales of DepthNet, each [B, 1, H / 2^s, W / 2^s].
struct DepthOutput {
  std::vector<torch::Tensor> disparity;        // Left image, sigmoid (0, 1).
  std::vector<torch::Tensor> right_disparity;  // Right image, predicted from the left one alone.
  std::vector<torch::Tensor> uncertainty;      // Sigma_t > 0 (sigmoid + a small floor).
};

class DepthNetImpl : public torch::nn::Module {
 public:
  DepthNetImpl();
  // [B, 3, H, W] RGB in [0, 1] (H, W multiples of 32); `scales` as the decoder's.
  DepthOutput forward(const torch::Tensor& rgb, int scales = 4);
  ResNet18Encoder& encoder() { return encoder_; }
  // For inference: eval mode, batch norms folded into the encoder's convolutions (outputs equal to
  // float rounding), the convolutions run as `mode` says. Training it afterwards is refused.
  void PrepareForInference(InferenceMode mode = InferenceMode::kOneDnn);
  static constexpr double kUncertaintyFloor = 1e-3;

 private:
  ResNet18Encoder encoder_{nullptr};
  DepthDecoder decoder_{nullptr};
  bool channels_last_ = false;
  std::shared_ptr<OneDnnDepthNet> onednn_;  // The oneDNN modes: the whole scale-0 network.
};
TORCH_MODULE(DepthNet);

// PoseNet's outputs for an ordered image pair (a, b).
struct PoseOutput {
  torch::Tensor axis_angle;   // [B, 3]: rotation of b_from_a (axis * angle, radians).
  torch::Tensor translation;  // [B, 3]: translation of b_from_a (metres once depth is metric).
  torch::Tensor a, b;         // [B, 1] each: I_b ~ a * I_a + b (a > 0 by softplus, |b| < 1 by tanh).
};

// Seven stride-2 convolutions (16..1024 channels, ReLU), global average pooling, 1x1 heads.
class PoseNetImpl : public torch::nn::Module {
 public:
  // The head's outputs times `rotation_scale` (axis-angle) and `translation_scale` (translation).
  explicit PoseNetImpl(double rotation_scale = 0.01, double translation_scale = 0.01);
  // Two RGB images [B, 3, H, W] each in [0, 1], in temporal order.
  PoseOutput forward(const torch::Tensor& first, const torch::Tensor& second);
  void PrepareForInference(InferenceMode mode = InferenceMode::kOneDnn);  // As DepthNet's (no batch norms).
  double rotation_scale() const { return rotation_scale_; }
  double translation_scale() const { return translation_scale_; }

 private:
  torch::nn::Sequential convs_{nullptr};
  torch::nn::Conv2d pose_head_{nullptr}, ab_head_{nullptr};
  double rotation_scale_ = 0.01, translation_scale_ = 0.01;
  bool channels_last_ = false;
  // kOneDnn mode: the 7 convolutions with their ReLUs as one oneDNN chain.
  std::shared_ptr<OneDnnConvChain> chain_;
};
TORCH_MODULE(PoseNet);

// Input normalization of DepthNet and PoseNet: (x - 0.45) / 0.225, as recorded in the model file.
torch::Tensor NormalizeImage(const torch::Tensor& rgb);
constexpr double kImageMean = 0.45, kImageStd = 0.225;

// Disparity (0, 1) -> depth in [min_depth, max_depth]: 1 / (1/max + (1/min - 1/max) * disparity).
torch::Tensor DisparityToDepth(const torch::Tensor& disparity, double min_depth, double max_depth);

// RGB images (interleaved, [0, 1], all of one size) as a [B, 3, H, W] tensor on `device`.
torch::Tensor ImagesToTensor(const std::vector<const RgbImage*>& images, const torch::Device& device);
// Maps [B, C, h, w] resized to height x width by bilinear interpolation (align_corners = false:
// pixel centres map to pixel centres), as validation and inference resize depth to the image's size.
torch::Tensor ResizeMaps(const torch::Tensor& maps, int64_t height, int64_t width);
// Channel 0 of item `index` of [B, C, H, W] maps as a grey image (copied to the CPU).
GreyImage MapToImage(const torch::Tensor& maps, int64_t index, int64_t channel = 0);

// b_from_a as [B, 4, 4] from PoseNet's axis-angle and translation (Rodrigues' formula).
torch::Tensor PoseMatrix(const torch::Tensor& axis_angle, const torch::Tensor& translation);

// Imports a torchvision ResNet-18 state dict into `encoder`: a file written by torch.save of a plain
// dict {name: tensor} (see scripts/export_torchvision_resnet18.py) or of a TorchScript module.
// Every encoder parameter and buffer must be present with its shape; the classifier (fc.*) is
// ignored. Throws IoError (unreadable, not a state dict) or DataError (missing key, wrong shape,
// naming the key). Returns the number of tensors copied.
int ImportTorchvisionResNet18(const std::string& path, ResNet18Encoder& encoder);

}  // namespace d3vo

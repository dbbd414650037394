#include "infer/networks.h"

#include <ATen/ATen.h>
#include <torch/nn/functional/activation.h>
#include <torch/nn/functional/pooling.h>
#include <torch/nn/functional/upsampling.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/pooling.h>
#include <torch/script.h>
#include <torch/serialize.h>

#include <fstream>
#include <iterator>
#include <map>

#include "common/error.h"
#include "infer/onednn_chain.h"
#include "infer/onednn_depth.h"

namespace d3vo {
namespace nn = torch::nn;
namespace F = torch::nn::functional;

namespace {

nn::Conv2d Conv(int64_t in, int64_t out, int64_t kernel, int64_t stride, int64_t padding, bool bias) {
  return nn::Conv2d(nn::Conv2dOptions(in, out, kernel).stride(stride).padding(padding).bias(bias));
}

torch::Tensor FoldedConv(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias, int64_t stride,
                         int64_t padding) {
  const int64_t strides[2] = {stride, stride}, paddings[2] = {padding, padding};
  return at::conv2d(x, weight, bias, at::IntArrayRef(strides), at::IntArrayRef(paddings));
}

nn::Sequential ResLayer(int64_t in, int64_t out, int64_t stride) {
  return nn::Sequential(BasicBlock(in, out, stride), BasicBlock(out, out, 1));
}

}  // namespace

// ---------------------------------------------------------------- encoder

BasicBlockImpl::BasicBlockImpl(int64_t in_channels, int64_t out_channels, int64_t stride) {
  conv1_ = register_module("conv1", Conv(in_channels, out_channels, 3, stride, 1, false));
  bn1_ = register_module("bn1", nn::BatchNorm2d(out_channels));
  conv2_ = register_module("conv2", Conv(out_channels, out_channels, 3, 1, 1, false));
  bn2_ = register_module("bn2", nn::BatchNorm2d(out_channels));
  if (stride != 1 || in_channels != out_channels) {
    downsample_ = register_module("downsample", nn::Sequential(Conv(in_channels, out_channels, 1, stride, 0, false),
                                                               nn::BatchNorm2d(out_channels)));
  }
}

torch::Tensor BasicBlockImpl::forward(const torch::Tensor& x) {
  if (w1_.defined()) {
    D3VO_CHECK(!is_training(), "a block with folded batch norms cannot be trained");
    const torch::Tensor y = at::relu(FoldedConv(x, w1_, b1_, stride_, 1));
    const torch::Tensor shortcut = wd_.defined() ? FoldedConv(x, wd_, bd_, stride_, 0) : x;
    return at::relu(FoldedConv(y, w2_, b2_, 1, 1) + shortcut);
  }
  torch::Tensor y = at::relu(bn1_(conv1_(x)));
  y = bn2_(conv2_(y));
  return at::relu(y + (downsample_ ? downsample_->forward(x) : x));
}

namespace {
// conv (no bias) then eval-mode batch norm as one convolution: w * s, beta - mean * s with
// s = gamma / sqrt(var + eps) per output channel.
std::pair<torch::Tensor, torch::Tensor> Fold(const nn::Conv2d& conv, const nn::BatchNorm2d& bn) {
  torch::NoGradGuard no_grad;
  const torch::Tensor scale = bn->weight / at::sqrt(bn->running_var + bn->options.eps());
  const torch::Tensor weight = conv->weight * scale.view({-1, 1, 1, 1});
  const torch::Tensor bias = bn->bias - bn->running_mean * scale;
  return {weight.contiguous(conv->weight.suggest_memory_format()), bias.contiguous()};
}
}  // namespace

void BasicBlockImpl::FoldBatchNorm() {
  D3VO_CHECK(!is_training(), "fold batch norms in eval mode only");
  stride_ = (*conv1_->options.stride())[0];
  std::tie(w1_, b1_) = Fold(conv1_, bn1_);
  std::tie(w2_, b2_) = Fold(conv2_, bn2_);
  if (downsample_) {
    const auto conv = std::dynamic_pointer_cast<nn::Conv2dImpl>(downsample_->ptr(0));
    const auto bn = std::dynamic_pointer_cast<nn::BatchNorm2dImpl>(downsample_->ptr(1));
    D3VO_CHECK(conv && bn, "a downsample branch that is not conv + batch norm");
    std::tie(wd_, bd_) = Fold(nn::Conv2d(conv), nn::BatchNorm2d(bn));
  }
}

ResNet18EncoderImpl::ResNet18EncoderImpl() {
  conv1_ = register_module("conv1", Conv(3, 64, 7, 2, 3, false));
  bn1_ = register_module("bn1", nn::BatchNorm2d(64));
  layer1_ = register_module("layer1", ResLayer(64, 64, 1));
  layer2_ = register_module("layer2", ResLayer(64, 128, 2));
  layer3_ = register_module("layer3", ResLayer(128, 256, 2));
  layer4_ = register_module("layer4", ResLayer(256, 512, 2));
  // torchvision's initialization: Kaiming normal (fan_out, ReLU) for convolutions, BN weight 1, bias 0.
  for (auto& module : modules(/*include_self=*/false)) {
    if (auto* conv = module->as<nn::Conv2d>()) {
      nn::init::kaiming_normal_(conv->weight, 0.0, torch::kFanOut, torch::kReLU);
    }
  }
}

void BasicBlockImpl::AddFoldedWeights(OneDnnDepthWeights* out) const {
  D3VO_CHECK(w1_.defined(), "the oneDNN network needs the folded weights");
  OneDnnDepthWeights::Block block;
  block.conv1 = {w1_, b1_};
  block.conv2 = {w2_, b2_};
  if (wd_.defined()) block.downsample = {wd_, bd_};
  block.stride = stride_;
  out->blocks.push_back(block);
}

void ResNet18EncoderImpl::AddFoldedWeights(OneDnnDepthWeights* out) const {
  D3VO_CHECK(w1_.defined(), "the oneDNN network needs the folded weights");
  out->stem = {w1_, b1_};
  for (const auto& module : modules(/*include_self=*/false)) {  // Depth first: layer1.0, layer1.1, ...
    if (const auto* block = module->as<BasicBlock>()) block->AddFoldedWeights(out);
  }
}

void ResNet18EncoderImpl::FoldBatchNorm() {
  D3VO_CHECK(!is_training(), "fold batch norms in eval mode only");
  std::tie(w1_, b1_) = Fold(conv1_, bn1_);
  for (auto& module : modules(/*include_self=*/false)) {
    if (auto* block = module->as<BasicBlock>()) block->FoldBatchNorm();
  }
}

std::vector<torch::Tensor> ResNet18EncoderImpl::forward(const torch::Tensor& x) {
  std::vector<torch::Tensor> features;
  if (w1_.defined()) {
    D3VO_CHECK(!is_training(), "an encoder with folded batch norms cannot be trained");
    features.push_back(at::relu(FoldedConv(x, w1_, b1_, 2, 3)));
  } else {
    features.push_back(at::relu(bn1_(conv1_(x))));
  }
  features.push_back(layer1_->forward(at::max_pool2d(features.back(), {3, 3}, {2, 2}, {1, 1})));
  features.push_back(layer2_->forward(features.back()));
  features.push_back(layer3_->forward(features.back()));
  features.push_back(layer4_->forward(features.back()));
  return features;
}

// ---------------------------------------------------------------- decoder

ConvBlockImpl::ConvBlockImpl(int64_t in_channels, int64_t out_channels, bool elu) : elu_(elu) {
  conv_ = register_module(
      "conv", nn::Conv2d(nn::Conv2dOptions(in_channels, out_channels, 3).padding(1).padding_mode(torch::kReflect)));
}

torch::Tensor ConvBlockImpl::forward(const torch::Tensor& x) {
  const torch::Tensor y = conv_(x);
  return elu_ ? at::elu(y) : y;
}

namespace {
constexpr int64_t kDecoderChannels[5] = {16, 32, 64, 128, 256};
}

DepthDecoderImpl::DepthDecoderImpl() {
  const std::vector<int64_t> encoder = ResNet18EncoderImpl::Channels();
  upconv0_.resize(5, nullptr);
  upconv1_.resize(5, nullptr);
  heads_.resize(4, nullptr);
  for (int i = 4; i >= 0; --i) {
    const int64_t in0 = i == 4 ? encoder[4] : kDecoderChannels[i + 1];
    upconv0_[i] = register_module("upconv_" + std::to_string(i) + "_0", ConvBlock(in0, kDecoderChannels[i]));
    const int64_t in1 = kDecoderChannels[i] + (i > 0 ? encoder[i - 1] : 0);
    upconv1_[i] = register_module("upconv_" + std::to_string(i) + "_1", ConvBlock(in1, kDecoderChannels[i]));
  }
  for (int s = 0; s < 4; ++s) {
    heads_[s] = register_module("dispconv_" + std::to_string(s), ConvBlock(kDecoderChannels[s], 3, false));
    // Metric depth needs a metric start: with sigmoid 0.5 the default range (0.1..100 m) starts at
    // 0.2 m, where the stereo partner's pixels lie hundreds of pixels away and no gradient reaches
    // the depth. The disparity heads start at sigmoid(-3) = 0.047 instead (2 m with that range).
    torch::NoGradGuard no_grad;
    for (auto& p : heads_[s]->named_parameters()) {
      if (p.key() == "conv.bias") p.value().narrow(0, 0, 2).fill_(kDisparityBiasInit);
    }
  }
}

void DepthDecoderImpl::AddWeights(OneDnnDepthWeights* out) const {
  for (int i = 0; i < 5; ++i) {
    out->upconv0.push_back({upconv0_[i]->conv()->weight, upconv0_[i]->conv()->bias});
    out->upconv1.push_back({upconv1_[i]->conv()->weight, upconv1_[i]->conv()->bias});
  }
  out->head = {heads_[0]->conv()->weight, heads_[0]->conv()->bias};
}

std::vector<torch::Tensor> DepthDecoderImpl::forward(const std::vector<torch::Tensor>& features, int scales) {
  D3VO_CHECK(features.size() == 5, "the decoder takes 5 encoder features, got " << features.size());
  D3VO_CHECK(scales >= 1 && scales <= 4, "the decoder has scales 1..4, asked for " << scales);
  std::vector<torch::Tensor> outputs(static_cast<size_t>(scales));
  torch::Tensor x = features[4];
  for (int i = 4; i >= 0; --i) {
    x = upconv0_[i](x);
    x = at::upsample_nearest2d(x, {x.size(2) * 2, x.size(3) * 2});
    if (i > 0) x = at::cat({x, features[i - 1]}, 1);
    x = upconv1_[i](x);
    if (i < scales) outputs[i] = at::sigmoid(heads_[i](x));
  }
  return outputs;
}

DepthNetImpl::DepthNetImpl() {
  encoder_ = register_module("encoder", ResNet18Encoder());
  decoder_ = register_module("decoder", DepthDecoder());
}

DepthOutput DepthNetImpl::forward(const torch::Tensor& rgb, int scales) {
  D3VO_CHECK_AS(DataError, rgb.dim() == 4 && rgb.size(1) == 3 && rgb.size(2) % 32 == 0 && rgb.size(3) % 32 == 0,
                "DepthNet takes [B, 3, H, W] with H and W multiples of 32, got " << rgb.sizes());
  std::vector<torch::Tensor> maps;
  if (onednn_) {
    D3VO_CHECK(!is_training(), "a DepthNet prepared for inference cannot be trained");
    D3VO_CHECK(scales == 1, "DepthNet prepared for oneDNN inference gives scale 0 only, asked for " << scales);
    maps.push_back(onednn_->Forward(rgb.to(at::kFloat), kImageMean, kImageStd));  // Normalized on the way.
  } else {
    torch::Tensor input = NormalizeImage(rgb);
    if (channels_last_) input = input.contiguous(at::MemoryFormat::ChannelsLast);
    maps = decoder_(encoder_(input), scales);
  }
  DepthOutput out;
  for (const torch::Tensor& m : maps) {
    out.disparity.push_back(m.narrow(1, 0, 1));
    out.right_disparity.push_back(m.narrow(1, 1, 1));
    out.uncertainty.push_back(m.narrow(1, 2, 1) + kUncertaintyFloor);
  }
  return out;
}

namespace {
bool RunsOnOneDnn(InferenceMode mode) {
  return mode == InferenceMode::kOneDnn || mode == InferenceMode::kOneDnnDirect || mode == InferenceMode::kOneDnnBf16;
}

void ToChannelsLast(nn::Module& module) {
  torch::NoGradGuard no_grad;
  for (auto& p : module.parameters()) {
    if (p.dim() == 4) p.set_data(p.contiguous(at::MemoryFormat::ChannelsLast));
  }
}
}  // namespace

void DepthNetImpl::PrepareForInference(InferenceMode mode) {
  eval();
  channels_last_ = mode == InferenceMode::kChannelsLast;
  if (channels_last_) ToChannelsLast(*this);  // First: the folded weights keep the layout.
  encoder_->FoldBatchNorm();
  onednn_.reset();
  if (RunsOnOneDnn(mode)) {
    OneDnnDepthWeights weights;
    encoder_->AddFoldedWeights(&weights);
    decoder_->AddWeights(&weights);
    OneDnnDepthNet::Options options;
    options.winograd = mode == InferenceMode::kOneDnn;
    options.bf16 = mode == InferenceMode::kOneDnnBf16;
    onednn_ = std::make_shared<OneDnnDepthNet>(std::move(weights), options);
  }
}

// ---------------------------------------------------------------- PoseNet

PoseNetImpl::PoseNetImpl(double rotation_scale, double translation_scale)
    : rotation_scale_(rotation_scale), translation_scale_(translation_scale) {
  const int64_t channels[7] = {16, 32, 64, 128, 256, 512, 1024};
  const int64_t kernels[7] = {7, 5, 3, 3, 3, 3, 3};
  convs_ = nn::Sequential();
  int64_t in = 6;
  for (int i = 0; i < 7; ++i) {
    convs_->push_back(Conv(in, channels[i], kernels[i], 2, kernels[i] / 2, true));
    convs_->push_back(nn::ReLU());
    in = channels[i];
  }
  convs_ = register_module("convs", convs_);
  pose_head_ = register_module("pose", nn::Conv2d(nn::Conv2dOptions(1024, 6, 1)));
  ab_head_ = register_module("ab", nn::Conv2d(nn::Conv2dOptions(1024, 2, 1)));
}

PoseOutput PoseNetImpl::forward(const torch::Tensor& first, const torch::Tensor& second) {
  torch::Tensor features;
  if (chain_) {
    D3VO_CHECK(!is_training(), "a PoseNet prepared for inference cannot be trained");
    // NormalizeImage of both images and their concatenation, in the pass that fills the first
    // convolution's input.
    features = chain_->Forward({first, second}, kImageMean, kImageStd).mean({2, 3}, /*keepdim=*/true);
  } else {
    torch::Tensor x = at::cat({NormalizeImage(first), NormalizeImage(second)}, 1);
    if (channels_last_) x = x.contiguous(at::MemoryFormat::ChannelsLast);
    features = convs_->forward(x).mean({2, 3}, /*keepdim=*/true);  // [B, 1024, 1, 1]
  }
  const torch::Tensor pose = pose_head_(features).flatten(1);  // [B, 6]
  const torch::Tensor ab = ab_head_(features).flatten(1);      // [B, 2]
  PoseOutput out;
  out.axis_angle = pose.narrow(1, 0, 3) * rotation_scale_;
  out.translation = pose.narrow(1, 3, 3) * translation_scale_;
  // softplus(0) = log 2: shifted so that an untrained head starts at a = 1, b = 0.
  out.a = at::softplus(ab.narrow(1, 0, 1) + std::log(std::exp(1.0) - 1.0));
  out.b = at::tanh(ab.narrow(1, 1, 1));
  return out;
}

void PoseNetImpl::PrepareForInference(InferenceMode mode) {
  eval();
  channels_last_ = mode == InferenceMode::kChannelsLast;
  if (channels_last_) ToChannelsLast(*this);
  chain_.reset();
  if (RunsOnOneDnn(mode)) {
    std::vector<OneDnnConvChain::Layer> layers;
    for (size_t k = 0; k < convs_->size(); ++k) {
      if (auto* conv = convs_[k]->as<nn::Conv2d>()) {
        layers.push_back({conv->weight, conv->bias, 2, conv->weight.size(-1) / 2});
      }
    }
    chain_ = std::make_shared<OneDnnConvChain>(std::move(layers), mode == InferenceMode::kOneDnnBf16);
  }
}

// ---------------------------------------------------------------- helpers

torch::Tensor NormalizeImage(const torch::Tensor& rgb) { return (rgb - kImageMean) / kImageStd; }

torch::Tensor ImagesToTensor(const std::vector<const RgbImage*>& images, const torch::Device& device) {
  std::vector<at::Tensor> list;
  for (const RgbImage* image : images) {
    list.push_back(at::from_blob(const_cast<float*>(image->data()), {image->height(), image->width(), 3},
                                 at::TensorOptions().dtype(at::kFloat))
                       .permute({2, 0, 1}));
  }
  return at::stack(list, 0).contiguous().to(device);
}

torch::Tensor ResizeMaps(const torch::Tensor& maps, int64_t height, int64_t width) {
  if (maps.size(2) == height && maps.size(3) == width) return maps;
  return at::upsample_bilinear2d(maps, {height, width}, /*align_corners=*/false);
}

GreyImage MapToImage(const torch::Tensor& maps, int64_t index, int64_t channel) {
  const at::Tensor map = maps.select(0, index).select(0, channel).to(at::kCPU, at::kFloat).contiguous();
  GreyImage out(static_cast<int>(map.size(1)), static_cast<int>(map.size(0)));
  std::copy(map.data_ptr<float>(), map.data_ptr<float>() + map.numel(), out.data());
  return out;
}

torch::Tensor DisparityToDepth(const torch::Tensor& disparity, double min_depth, double max_depth) {
  const double min_disp = 1.0 / max_depth, max_disp = 1.0 / min_depth;
  return 1.0 / (min_disp + (max_disp - min_disp) * disparity);
}

torch::Tensor PoseMatrix(const torch::Tensor& axis_angle, const torch::Tensor& translation) {
  const int64_t batch = axis_angle.size(0);
  const torch::Tensor angle = (axis_angle * axis_angle).sum(1, true).add(1e-12).sqrt();  // [B, 1]
  const torch::Tensor axis = axis_angle / angle;
  const torch::Tensor x = axis.select(1, 0), y = axis.select(1, 1), z = axis.select(1, 2);
  const torch::Tensor zero = at::zeros_like(x);
  // K = hat(axis), R = I + sin(angle) K + (1 - cos(angle)) K^2.
  const torch::Tensor k = at::stack({zero, -z, y, z, zero, -x, -y, x, zero}, 1).view({batch, 3, 3});
  const torch::Tensor s = angle.sin().view({batch, 1, 1}), c = angle.cos().view({batch, 1, 1});
  const torch::Tensor r = at::eye(3, axis_angle.options()).expand({batch, 3, 3}) + s * k + (1 - c) * k.bmm(k);
  torch::Tensor m = at::zeros({batch, 4, 4}, axis_angle.options());
  m.narrow(1, 0, 3).narrow(2, 0, 3).copy_(r);
  m.narrow(1, 0, 3).select(2, 3).copy_(translation);
  m.select(1, 3).select(1, 3).fill_(1.0);
  return m;
}

// ---------------------------------------------------------------- torchvision import

namespace {

std::map<std::string, torch::Tensor> ReadStateDict(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  D3VO_CHECK_AS(IoError, in.good(), "cannot read encoder weights " << path);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::map<std::string, torch::Tensor> tensors;
  std::string pickle_error;
  try {
    const c10::IValue value = torch::pickle_load(bytes);
    D3VO_CHECK_AS(IoError, value.isGenericDict(), path << " holds a pickled " << value.tagKind() << ", not a dict");
    for (const auto& item : value.toGenericDict()) {
      if (item.key().isString() && item.value().isTensor()) {
        tensors[item.key().toStringRef()] = item.value().toTensor();
      }
    }
    return tensors;
  } catch (const c10::Error& e) {
    pickle_error = e.what_without_backtrace();
  }
  try {
    torch::jit::Module module = torch::jit::load(path);
    for (const auto& p : module.named_parameters()) tensors[p.name] = p.value;
    for (const auto& b : module.named_buffers()) tensors[b.name] = b.value;
    return tensors;
  } catch (const c10::Error& e) {
    D3VO_THROW(IoError, path << " is neither a torch.save'd dict of tensors (" << pickle_error.substr(0, 200)
                             << ") nor a TorchScript module (" << std::string(e.what_without_backtrace()).substr(0, 200)
                             << "); write it with scripts/export_torchvision_resnet18.py");
  }
}

}  // namespace

int ImportTorchvisionResNet18(const std::string& path, ResNet18Encoder& encoder) {
  const std::map<std::string, torch::Tensor> source = ReadStateDict(path);
  torch::NoGradGuard no_grad;
  int copied = 0;
  const auto copy = [&](const std::string& name, torch::Tensor& target) {
    const auto it = source.find(name);
    D3VO_CHECK_AS(DataError, it != source.end(),
                  path << " has no tensor '" << name << "' (" << source.size() << " tensors; not a ResNet-18?)");
    D3VO_CHECK_AS(
        DataError, it->second.sizes() == target.sizes(),
        path << ": '" << name << "' has shape " << it->second.sizes() << ", ResNet-18 needs " << target.sizes());
    target.copy_(it->second.to(target.dtype()));
    ++copied;
  };
  for (auto& p : encoder->named_parameters()) copy(p.key(), p.value());
  for (auto& b : encoder->named_buffers()) copy(b.key(), b.value());
  return copied;
}

}  // namespace d3vo

#include "infer/onednn_depth.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cstring>
#include <functional>
#include <memory>
#include <mutex>
#include <oneapi/dnnl/dnnl.hpp>
#include <unordered_map>
#include <utility>

#include "common/error.h"
#include "infer/onednn_util.h"

namespace d3vo {

namespace {

using dnnl::memory;
using Tag = dnnl::memory::format_tag;
using Type = dnnl::memory::data_type;

using onednn::Engine;
using onednn::Reorder;
using onednn::UserScratchpad;

// oneDNN's own blocking on this machine: 16 floats (one AVX-512 register) or 8 (AVX2).
int64_t ChannelBlock() {
  const int isa = static_cast<int>(dnnl::get_effective_cpu_isa());
  return (isa & dnnl_cpu_isa_avx512_core) == dnnl_cpu_isa_avx512_core ? 16 : 8;
}

int64_t Reflect(int64_t i, int64_t n) { return i < 0 ? -i : i >= n ? 2 * (n - 1) - i : i; }

// An activation [B, C, H, W]: float in the blocked layout nChw{K}c, element (n, c, y, x) at
// (((n * C / K + c / K) * H + y) * W + x) * K + c % K; bfloat16 in NHWC (oneDNN's AMX kernels'
// layout), element (n, c, y, x) at ((n * H + y) * W + x) * C + c.
struct Activation {
  int64_t channels = 0, height = 0, width = 0;
  memory mem;
  float* data() const { return static_cast<float*>(mem.get_data_handle()); }
  char* bytes() const { return static_cast<char*>(mem.get_data_handle()); }
};

// One copy of `src` (C channels, h x w), upsampled by `factor` (1 or 2, nearest) and
// reflection-padded by 1, into channels [c0, c0 + C) of `dst` (h * factor + 2 rows, w * factor + 2
// columns): the padding, the decoder's upsampling and its skip concatenation in one pass. Checked,
// and its source column offsets computed, once per input shape.
struct PadCopy {
  Activation src, dst;
  int factor = 1;
  int64_t c0 = 0, batch = 1;
  std::vector<int64_t> columns;  // Per destination column: the source pixel's offset in its row.
  int64_t full_h() const { return src.height * factor; }
};

// Float in blocks of K channels.
template <int K>
void PadInto(const PadCopy& p) {
  const Activation &src = p.src, &dst = p.dst;
  const int64_t src_blocks = src.channels / K, dst_blocks = dst.channels / K;
  const float* in = src.data();
  float* out = dst.data();
  at::parallel_for(0, p.batch * src_blocks * dst.height, 16, [&](int64_t begin, int64_t end) {
    for (int64_t r = begin; r < end; ++r) {
      const int64_t y = r % dst.height, block = r / dst.height % src_blocks, n = r / dst.height / src_blocks;
      const float* src_row =
          in + ((n * src_blocks + block) * src.height + Reflect(y - 1, p.full_h()) / p.factor) * src.width * K;
      float* dst_row = out + ((n * dst_blocks + p.c0 / K + block) * dst.height + y) * dst.width * K;
      if (p.factor == 1) {
        std::memcpy(dst_row + K, src_row, sizeof(float) * K * src.width);
        std::memcpy(dst_row, src_row + K, sizeof(float) * K);
        std::memcpy(dst_row + (dst.width - 1) * K, src_row + (src.width - 2) * K, sizeof(float) * K);
      } else {
        for (int64_t x = 0; x < dst.width; ++x) {
          const float* s = src_row + p.columns[x];
          float* d = dst_row + x * K;
          for (int k = 0; k < K; ++k) d[k] = s[k];
        }
      }
    }
  });
}

// Bfloat16 in NHWC: a pixel's channels are one run of 2-byte values.
void PadIntoNhwc(const PadCopy& p) {
  const Activation &src = p.src, &dst = p.dst;
  constexpr size_t kElement = 2;
  const size_t src_pixel = src.channels * kElement, dst_pixel = dst.channels * kElement;
  const char* in = src.bytes();
  char* out = dst.bytes();
  at::parallel_for(0, p.batch * dst.height, 16, [&](int64_t begin, int64_t end) {
    for (int64_t r = begin; r < end; ++r) {
      const int64_t y = r % dst.height, n = r / dst.height;
      const char* src_row = in + ((n * src.height + Reflect(y - 1, p.full_h()) / p.factor) * src.width) * src_pixel;
      char* dst_row = out + ((n * dst.height + y) * dst.width) * dst_pixel + p.c0 * kElement;
      for (int64_t x = 0; x < dst.width; ++x) {
        std::memcpy(dst_row + x * dst_pixel, src_row + p.columns[x] * src_pixel, src_pixel);
      }
    }
  });
}

}  // namespace

struct OneDnnDepthNet::Impl {
  OneDnnDepthWeights weights;
  Options options;
  int64_t block = 8;
  // Per input shape: the steps of the graph in order, the buffers they share, and the output.
  int64_t batch = -1, height = -1, width = -1;
  std::vector<std::function<void(dnnl::stream&)>> steps;
  memory input, input_bf16, head_output, output_plain;  // input_bf16: the stem's input with bf16.
  std::function<void(dnnl::stream&)> to_plain;          // head_output -> output_plain.
  // One scratchpad for all the primitives (they run one after the other): the largest they ask for.
  memory scratchpad;
  size_t scratchpad_bytes = 0;
  std::mutex mutex;

  // Runs `primitive` with `args` and the network's scratchpad.
  std::function<void(dnnl::stream&)> Step(const dnnl::primitive& primitive, const dnnl::primitive_desc_base& pd,
                                          std::unordered_map<int, memory> args) {
    scratchpad_bytes = std::max(scratchpad_bytes, pd.scratchpad_desc().get_size());
    return [this, primitive, args](dnnl::stream& s) mutable {
      args[DNNL_ARG_SCRATCHPAD] = scratchpad;
      primitive.execute(s, args);
    };
  }

  memory::desc Blocked(int64_t c, int64_t h, int64_t w) const {
    if (options.bf16) return memory::desc({batch, c, h, w}, Type::bf16, Tag::nhwc);
    return memory::desc({batch, c, h, w}, Type::f32, block == 16 ? Tag::nChw16c : Tag::nChw8c);
  }
  Activation NewActivation(int64_t c, int64_t h, int64_t w) const {
    return Activation{c, h, w, memory(Blocked(c, h, w), Engine())};
  }

  enum class Activate { kNone, kRelu, kElu, kSigmoid, kSumRelu };

  // A convolution reading `src` (its descriptor) and writing `dst`; weights reordered once into the
  // layout oneDNN asks for. Winograd where allowed and offered, else direct.
  void AddConvolution(const OneDnnDepthWeights::Conv& conv, const memory& src, const memory& dst, int64_t stride,
                      int64_t padding, Activate activate, dnnl::stream& stream) {
    const at::Tensor& w = conv.weight;
    const int64_t out = w.size(0), in = w.size(1), k = w.size(2);
    const dnnl::algorithm eltwise = activate == Activate::kElu       ? dnnl::algorithm::eltwise_elu
                                    : activate == Activate::kSigmoid ? dnnl::algorithm::eltwise_logistic
                                                                     : dnnl::algorithm::eltwise_relu;
    const float alpha = activate == Activate::kElu ? 1.f : 0.f;
    const auto attributes = [&](bool with_eltwise) {
      dnnl::post_ops ops;
      if (activate == Activate::kSumRelu) ops.append_sum(1.f);
      if (activate != Activate::kNone && with_eltwise) ops.append_eltwise(1.f, eltwise, alpha, 0.f);
      dnnl::primitive_attr attr = UserScratchpad();
      attr.set_post_ops(ops);
      return attr;
    };
    const memory::desc weight_any({out, in, k, k}, options.bf16 ? Type::bf16 : Type::f32, Tag::any);
    const memory::desc bias_desc({out}, Type::f32, Tag::x);
    const auto make = [&](dnnl::algorithm algorithm, bool with_eltwise) {
      const dnnl::convolution_forward::desc desc(dnnl::prop_kind::forward_inference, algorithm, src.get_desc(),
                                                 weight_any, bias_desc, dst.get_desc(), {stride, stride},
                                                 {padding, padding}, {padding, padding});
      return dnnl::convolution_forward::primitive_desc(desc, attributes(with_eltwise), Engine());
    };
    // Winograd with the activation fused, or (ELU: oneDNN's Winograd fuses ReLU only) followed by
    // it in place; direct convolutions where neither is offered.
    dnnl::convolution_forward::primitive_desc pd;
    bool winograd = options.winograd && !options.bf16 && k == 3 && stride == 1 && in >= 64 && out >= 64;
    bool fused = true;
    if (winograd) {
      try {
        pd = make(dnnl::algorithm::convolution_winograd, true);
      } catch (const dnnl::error&) {
        try {
          pd = make(dnnl::algorithm::convolution_winograd, false);
          fused = activate == Activate::kNone;
        } catch (const dnnl::error&) {
          winograd = false;  // Not offered on this machine (it needs AVX-512).
        }
      }
    }
    if (!winograd) pd = make(dnnl::algorithm::convolution_direct, true);
    memory dense({{out, in, k, k}, Type::f32, Tag::oihw}, Engine(), w.data_ptr<float>());
    memory packed(pd.weights_desc(), Engine());
    Reorder(stream, dense, packed);
    memory bias(bias_desc, Engine(), conv.bias.data_ptr<float>());
    D3VO_CHECK(pd.src_desc() == src.get_desc() && pd.dst_desc() == dst.get_desc(),
               "oneDNN chose other layouts for a " << in << "->" << out << " convolution");
    steps.push_back(
        Step(dnnl::convolution_forward(pd), pd,
             {{DNNL_ARG_SRC, src}, {DNNL_ARG_WEIGHTS, packed}, {DNNL_ARG_BIAS, bias}, {DNNL_ARG_DST, dst}}));
    if (!fused) {
      D3VO_CHECK(activate != Activate::kSumRelu, "the residual add needs its ReLU fused");
      const dnnl::eltwise_forward::desc desc(dnnl::prop_kind::forward_inference, eltwise, dst.get_desc(), alpha, 0.f);
      const dnnl::eltwise_forward::primitive_desc epd(desc, UserScratchpad(), Engine());
      steps.push_back(Step(dnnl::eltwise_forward(epd), epd, {{DNNL_ARG_SRC, dst}, {DNNL_ARG_DST, dst}}));
    }
  }

  void AddPadInto(const Activation& src, int factor, const Activation& dst, int64_t c0) {
    const int64_t full_w = src.width * factor;
    D3VO_CHECK(dst.height == src.height * factor + 2 && dst.width == full_w + 2 && (options.bf16 || c0 % block == 0) &&
                   c0 + src.channels <= dst.channels,
               "padded copy of " << src.channels << "x" << src.height << "x" << src.width << " into " << dst.channels
                                 << "x" << dst.height << "x" << dst.width << " at channel " << c0);
    auto copy = std::make_shared<PadCopy>(PadCopy{src, dst, factor, c0, batch, {}});
    // Source offsets in elements of a block (float) or in pixels (NHWC, scaled by the pixel's size).
    const int64_t unit = options.bf16 ? 1 : block;
    for (int64_t x = 0; x < dst.width; ++x) copy->columns.push_back(Reflect(x - 1, full_w) / factor * unit);
    void (*const run)(const PadCopy&) = options.bf16 ? PadIntoNhwc : block == 16 ? PadInto<16> : PadInto<8>;
    steps.push_back([copy, run](dnnl::stream& s) { s.wait(), run(*copy); });
  }

  void Prepare(int64_t b, int64_t h, int64_t w) {
    if (b == batch && h == height && w == width) return;
    steps.clear();
    scratchpad_bytes = 0;
    batch = b;
    height = -1;  // Until the graph below is complete.
    dnnl::stream stream(Engine());

    // Encoder. The stem reads the normalized image in plain NCHW (3 channels).
    input = memory({{b, 3, h, w}, Type::f32, Tag::nchw}, Engine());
    Activation x = NewActivation(64, h / 2, w / 2);
    if (options.bf16) {
      input_bf16 = memory(Blocked(3, h, w), Engine());
      const dnnl::reorder::primitive_desc rpd(input, input_bf16, UserScratchpad());
      steps.push_back(Step(dnnl::reorder(rpd), rpd, {{DNNL_ARG_FROM, input}, {DNNL_ARG_TO, input_bf16}}));
    }
    AddConvolution(weights.stem, options.bf16 ? input_bf16 : input, x.mem, 2, 3, Activate::kRelu, stream);
    std::vector<Activation> features = {x};
    Activation pooled = NewActivation(64, h / 4, w / 4);
    {
      const dnnl::pooling_forward::desc desc(dnnl::prop_kind::forward_inference, dnnl::algorithm::pooling_max,
                                             x.mem.get_desc(), pooled.mem.get_desc(), {2, 2}, {3, 3}, {1, 1}, {1, 1});
      const dnnl::pooling_forward::primitive_desc ppd(desc, UserScratchpad(), Engine());
      steps.push_back(Step(dnnl::pooling_forward(ppd), ppd, {{DNNL_ARG_SRC, x.mem}, {DNNL_ARG_DST, pooled.mem}}));
    }
    x = pooled;
    for (size_t i = 0; i < weights.blocks.size(); ++i) {
      const OneDnnDepthWeights::Block& blk = weights.blocks[i];
      const int64_t out = blk.conv1.weight.size(0);
      Activation y = NewActivation(out, x.height / blk.stride, x.width / blk.stride);
      AddConvolution(blk.conv1, x.mem, y.mem, blk.stride, 1, Activate::kRelu, stream);
      // conv2's sum post-op adds what its output buffer holds: the downsampled shortcut written
      // there first, or the block's input itself (updated in place; never a feature the decoder
      // keeps: those are each layer's output, and every layer starts with a block of its own).
      Activation result = x;
      if (blk.downsample.weight.defined()) {
        result = NewActivation(out, y.height, y.width);
        AddConvolution(blk.downsample, x.mem, result.mem, blk.stride, 0, Activate::kNone, stream);
      } else {
        D3VO_CHECK(i % 2 == 1 || i == 0, "an identity shortcut at the start of a layer after the first");
      }
      AddConvolution(blk.conv2, y.mem, result.mem, 1, 1, Activate::kSumRelu, stream);
      x = result;
      if (i % 2 == 1) {
        // A layer's output is a feature: the next block must not update it in place.
        features.push_back(x);
      }
    }
    D3VO_CHECK(features.size() == 5, "the encoder gave " << features.size() << " features");

    // Decoder: per level, pad (or upsample, concatenate and pad) into the next convolution's input.
    x = features[4];
    for (int level = 4; level >= 0; --level) {
      const OneDnnDepthWeights::Conv& c0 = weights.upconv0[level];
      const OneDnnDepthWeights::Conv& c1 = weights.upconv1[level];
      const int64_t mid = c0.weight.size(0);
      Activation padded = NewActivation(x.channels, x.height + 2, x.width + 2);
      AddPadInto(x, 1, padded, 0);
      Activation y = NewActivation(mid, x.height, x.width);
      AddConvolution(c0, padded.mem, y.mem, 1, 0, Activate::kElu, stream);
      const int64_t skip = level > 0 ? features[level - 1].channels : 0;
      D3VO_CHECK(c1.weight.size(1) == mid + skip, "decoder level " << level << " takes " << c1.weight.size(1)
                                                                   << " channels, not " << mid << " + " << skip);
      Activation joined = NewActivation(mid + skip, 2 * y.height + 2, 2 * y.width + 2);
      AddPadInto(y, 2, joined, 0);
      if (level > 0) AddPadInto(features[level - 1], 1, joined, mid);
      x = NewActivation(c1.weight.size(0), 2 * y.height, 2 * y.width);
      AddConvolution(c1, joined.mem, x.mem, 1, 0, Activate::kElu, stream);
    }
    Activation padded = NewActivation(x.channels, x.height + 2, x.width + 2);
    AddPadInto(x, 1, padded, 0);
    // The head's 3 output channels: in a blocked layout padded to a block (float) or in NHWC (float
    // from bfloat16 inputs), reordered to plain below.
    head_output = options.bf16 ? memory({{b, weights.head.weight.size(0), h, w}, Type::f32, Tag::nhwc}, Engine())
                               : memory(Blocked(weights.head.weight.size(0), h, w), Engine());
    AddConvolution(weights.head, padded.mem, head_output, 1, 0, Activate::kSigmoid, stream);
    output_plain = memory({{b, weights.head.weight.size(0), h, w}, Type::f32, Tag::nchw}, Engine(), nullptr);
    const dnnl::reorder::primitive_desc to_plain_pd(head_output, output_plain, UserScratchpad());
    // output_plain is a handle: Forward points it at each call's result tensor.
    to_plain =
        Step(dnnl::reorder(to_plain_pd), to_plain_pd, {{DNNL_ARG_FROM, head_output}, {DNNL_ARG_TO, output_plain}});
    scratchpad = memory({{static_cast<int64_t>(scratchpad_bytes)}, Type::u8, Tag::x}, Engine());
    stream.wait();
    height = h, width = w;
  }
};

OneDnnDepthNet::OneDnnDepthNet(OneDnnDepthWeights weights, Options options) : impl_(std::make_unique<Impl>()) {
  const auto dense = [](OneDnnDepthWeights::Conv& c) {
    D3VO_CHECK(c.weight.defined() && c.weight.dim() == 4 && c.weight.size(2) == c.weight.size(3),
               "a convolution without square dense weights");
    c.weight = c.weight.detach().to(at::kFloat).contiguous();
    c.bias = c.bias.defined() ? c.bias.detach().to(at::kFloat).contiguous() : at::zeros({c.weight.size(0)});
  };
  dense(weights.stem);
  for (auto& b : weights.blocks) {
    dense(b.conv1), dense(b.conv2);
    if (b.downsample.weight.defined()) dense(b.downsample);
  }
  D3VO_CHECK(weights.blocks.size() == 8 && weights.upconv0.size() == 5 && weights.upconv1.size() == 5,
             "DepthNet has 8 encoder blocks and 5 decoder levels");
  for (auto& c : weights.upconv0) dense(c);
  for (auto& c : weights.upconv1) dense(c);
  dense(weights.head);
  impl_->block = ChannelBlock();
  const auto blocked = [&](const OneDnnDepthWeights::Conv& c) {
    D3VO_CHECK(c.weight.size(0) % impl_->block == 0, "a convolution with " << c.weight.size(0) << " outputs");
  };
  for (const auto& c : weights.upconv0) blocked(c);
  for (const auto& c : weights.upconv1) blocked(c);
  if (options.bf16) onednn::CheckBfloat16Offered();
  impl_->weights = std::move(weights);
  impl_->options = options;
}

OneDnnDepthNet::~OneDnnDepthNet() = default;

bool OneDnnDepthNet::Bfloat16Offered(std::string* why) { return onednn::Bfloat16Offered(why); }

at::Tensor OneDnnDepthNet::Forward(const at::Tensor& rgb, double mean, double std) {
  D3VO_CHECK(rgb.dim() == 4 && rgb.size(1) == 3 && rgb.device().is_cpu() && rgb.scalar_type() == at::kFloat &&
                 rgb.size(2) % 32 == 0 && rgb.size(3) % 32 == 0,
             "a CPU float [B, 3, H, W] image with H and W multiples of 32, got " << rgb.sizes());
  const at::Tensor image = rgb.contiguous();
  const int64_t b = image.size(0), h = image.size(2), w = image.size(3);
  std::lock_guard<std::mutex> lock(impl_->mutex);
  Impl& m = *impl_;
  m.Prepare(b, h, w);
  const float fmean = static_cast<float>(mean), fstd = static_cast<float>(std);
  const float* src = image.data_ptr<float>();
  float* dst = static_cast<float*>(m.input.get_data_handle());
  at::parallel_for(0, image.numel(), 1 << 14, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) dst[i] = (src[i] - fmean) / fstd;
  });
  dnnl::stream stream(Engine());
  for (const auto& step : m.steps) step(stream);
  at::Tensor out = at::empty({b, m.weights.head.weight.size(0), h, w}, at::kFloat);
  m.output_plain.set_data_handle(out.data_ptr<float>());
  m.to_plain(stream);
  stream.wait();
  return out;
}

}  // namespace d3vo

#include "infer/onednn_chain.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <mutex>
#include <oneapi/dnnl/dnnl.hpp>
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

}  // namespace

struct OneDnnConvChain::Impl {
  std::vector<Layer> layers;
  bool bf16 = false;
  // Per input shape: the primitives, the packed weights and the activations between layers.
  int64_t batch = -1, height = -1, width = -1;
  std::vector<dnnl::convolution_forward> convolutions;
  std::vector<memory> weights, biases, outputs;
  // Each convolution's input in its own layout: the first one's is filled by Forward; a later one
  // is the previous output, or a copy of it reordered where oneDNN chose another layout for it.
  std::vector<memory> inputs;
  std::vector<bool> reordered;
  memory::desc output_plain;
  memory scratchpad;  // Shared by the layers (they run one after the other): the largest they ask for.
  std::mutex mutex;   // Forward may be called from several threads; the buffers are shared.

  void Prepare(int64_t b, int64_t h, int64_t w) {
    if (b == batch && h == height && w == width) return;
    convolutions.clear(), weights.clear(), biases.clear(), outputs.clear(), inputs.clear(), reordered.clear();
    size_t scratchpad_bytes = 0;
    dnnl::stream stream(Engine());
    int64_t ih = h, iw = w;
    for (size_t i = 0; i < layers.size(); ++i) {
      const Layer& l = layers[i];
      const int64_t out = l.weight.size(0), in = l.weight.size(1), k = l.weight.size(2);
      const int64_t oh = (ih + 2 * l.padding - k) / l.stride + 1, ow = (iw + 2 * l.padding - k) / l.stride + 1;
      const Type type = bf16 ? Type::bf16 : Type::f32;
      const memory::desc src({b, in, ih, iw}, type, Tag::any);
      const memory::desc wei({out, in, k, k}, type, Tag::any);
      const memory::desc bia({out}, Type::f32, Tag::x);
      const memory::desc dst({b, out, oh, ow}, type, Tag::any);
      dnnl::post_ops relu;
      relu.append_eltwise(1.f, dnnl::algorithm::eltwise_relu, 0.f, 0.f);
      dnnl::primitive_attr attr = UserScratchpad();
      attr.set_post_ops(relu);
      const dnnl::convolution_forward::desc desc(dnnl::prop_kind::forward_inference,
                                                 dnnl::algorithm::convolution_direct, src, wei, bia, dst,
                                                 {l.stride, l.stride}, {l.padding, l.padding}, {l.padding, l.padding});
      const dnnl::convolution_forward::primitive_desc pd(desc, attr, Engine());
      memory dense_weight({{out, in, k, k}, Type::f32, Tag::oihw}, Engine(), l.weight.data_ptr<float>());
      memory packed(pd.weights_desc(), Engine());
      Reorder(stream, dense_weight, packed);
      scratchpad_bytes = std::max(scratchpad_bytes, pd.scratchpad_desc().get_size());
      weights.push_back(packed);
      biases.emplace_back(bia, Engine(), l.bias.data_ptr<float>());
      const bool own_input = i == 0 || pd.src_desc() != outputs.back().get_desc();
      inputs.push_back(own_input ? memory(pd.src_desc(), Engine()) : outputs.back());
      reordered.push_back(i > 0 && own_input);
      outputs.emplace_back(pd.dst_desc(), Engine());
      convolutions.emplace_back(pd);
      ih = oh, iw = ow;
    }
    scratchpad = memory({{static_cast<int64_t>(scratchpad_bytes)}, Type::u8, Tag::x}, Engine());
    stream.wait();
    output_plain = memory::desc({b, layers.back().weight.size(0), ih, iw}, Type::f32, Tag::nchw);
    batch = b, height = h, width = w;
  }
};

OneDnnConvChain::OneDnnConvChain(std::vector<Layer> layers, bool bf16) : impl_(std::make_unique<Impl>()) {
  D3VO_CHECK(!layers.empty(), "an empty convolution chain");
  for (Layer& l : layers) {
    l.weight = l.weight.detach().to(at::kFloat).contiguous();
    l.bias = l.bias.defined() ? l.bias.detach().to(at::kFloat).contiguous() : at::zeros({l.weight.size(0)});
    D3VO_CHECK(l.weight.dim() == 4 && l.weight.size(2) == l.weight.size(3), "square convolution kernels only");
  }
  for (size_t i = 1; i < layers.size(); ++i) {
    D3VO_CHECK(layers[i].weight.size(1) == layers[i - 1].weight.size(0), "convolution " << i << " does not chain");
  }
  if (bf16) onednn::CheckBfloat16Offered();
  impl_->layers = std::move(layers);
  impl_->bf16 = bf16;
}

OneDnnConvChain::~OneDnnConvChain() = default;

at::Tensor OneDnnConvChain::Forward(const std::vector<at::Tensor>& parts, double mean, double std) {
  D3VO_CHECK(!parts.empty(), "no input");
  int64_t channels = 0;
  for (const at::Tensor& p : parts) {
    D3VO_CHECK(p.dim() == 4 && p.device().is_cpu() && p.scalar_type() == at::kFloat,
               "a CPU float [B, C, H, W] input, got " << p.sizes());
    D3VO_CHECK(p.size(0) == parts[0].size(0) && p.size(2) == parts[0].size(2) && p.size(3) == parts[0].size(3),
               "inputs of different sizes: " << p.sizes() << " and " << parts[0].sizes());
    channels += p.size(1);
  }
  D3VO_CHECK(channels == impl_->layers.front().weight.size(1), "input channels " << channels);
  const int64_t b = parts[0].size(0), h = parts[0].size(2), w = parts[0].size(3);
  std::lock_guard<std::mutex> lock(impl_->mutex);
  Impl& m = *impl_;
  m.Prepare(b, h, w);
  dnnl::stream stream(Engine());
  const memory::desc plain({b, channels, h, w}, Type::f32, Tag::nchw);
  if (m.inputs[0].get_desc() == plain) {
    // The first convolution reads plain NCHW (small channel counts): the inputs are normalized
    // and stacked straight into its buffer.
    float* dst = static_cast<float*>(m.inputs[0].get_data_handle());
    const int64_t plane = h * w;
    std::vector<at::Tensor> dense;
    for (const at::Tensor& p : parts) dense.push_back(p.contiguous());
    std::vector<std::pair<const float*, float*>> planes;  // (source, destination) per channel plane.
    for (int64_t i = 0; i < b; ++i) {
      int64_t c0 = 0;
      for (const at::Tensor& d : dense) {
        for (int64_t c = 0; c < d.size(1); ++c) {
          planes.emplace_back(d.data_ptr<float>() + (i * d.size(1) + c) * plane, dst + (i * channels + c0 + c) * plane);
        }
        c0 += d.size(1);
      }
    }
    const float fmean = static_cast<float>(mean), fstd = static_cast<float>(std);
    at::parallel_for(0, static_cast<int64_t>(planes.size()), 1, [&](int64_t begin, int64_t end) {
      for (int64_t k = begin; k < end; ++k) {
        const float* src = planes[k].first;
        float* out = planes[k].second;
        for (int64_t j = 0; j < plane; ++j) out[j] = (src[j] - fmean) / fstd;
      }
    });
  } else {
    std::vector<at::Tensor> mapped;
    for (const at::Tensor& p : parts) mapped.push_back((p - mean) / std);
    const at::Tensor input = (mapped.size() == 1 ? mapped[0] : at::cat(mapped, 1)).contiguous();
    memory user(plain, Engine(), const_cast<float*>(input.data_ptr<float>()));
    Reorder(stream, user, m.inputs[0]);
    stream.wait();  // `input` is released at the end of this block.
  }
  for (size_t i = 0; i < m.convolutions.size(); ++i) {
    if (m.reordered[i]) Reorder(stream, m.outputs[i - 1], m.inputs[i]);
    m.convolutions[i].execute(stream, {{DNNL_ARG_SRC, m.inputs[i]},
                                       {DNNL_ARG_WEIGHTS, m.weights[i]},
                                       {DNNL_ARG_BIAS, m.biases[i]},
                                       {DNNL_ARG_DST, m.outputs[i]},
                                       {DNNL_ARG_SCRATCHPAD, m.scratchpad}});
  }
  const memory::dims dims = m.output_plain.dims();
  at::Tensor out = at::empty({dims[0], dims[1], dims[2], dims[3]}, at::kFloat);
  memory result(m.output_plain, Engine(), out.data_ptr<float>());
  Reorder(stream, m.outputs.back(), result);
  stream.wait();
  return out;
}

}  // namespace d3vo

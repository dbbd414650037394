// What the oneDNN graphs of train/ share (infer/onednn_chain.cc, infer/onednn_depth.cc).
#pragma once

#include <oneapi/dnnl/dnnl.hpp>
#include <string>

#include "common/error.h"

namespace d3vo::onednn {

inline dnnl::engine& Engine() {
  static dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  return engine;
}

// Every primitive takes its scratchpad from its caller (scratchpad_mode::user): oneDNN's own is one
// buffer shared by all primitives of the process unless the library is built for concurrent
// execution (Debian's is not), so DepthNet on one thread and PoseNet on another (the VO's split
// threading) would overwrite each other's.
inline dnnl::primitive_attr UserScratchpad(dnnl::primitive_attr attr = {}) {
  attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
  return attr;
}

// A one-off reorder (weights packed once, results copied out) with a scratchpad of its own.
inline void Reorder(dnnl::stream& stream, const dnnl::memory& from, const dnnl::memory& to) {
  const dnnl::reorder::primitive_desc pd(from, to, UserScratchpad());
  const dnnl::memory scratchpad(pd.scratchpad_desc(), Engine());
  dnnl::reorder(pd).execute(stream, {{DNNL_ARG_FROM, from}, {DNNL_ARG_TO, to}, {DNNL_ARG_SCRATCHPAD, scratchpad}});
}

// Whether this CPU has oneDNN bfloat16 convolution kernels (not only the reference ones); if not,
// `why`. Probed with a small convolution.
inline bool Bfloat16Offered(std::string* why = nullptr) {
  using memory = dnnl::memory;
  const memory::desc act({1, 64, 8, 8}, memory::data_type::bf16, memory::format_tag::nhwc);
  try {
    const dnnl::convolution_forward::desc desc(
        dnnl::prop_kind::forward_inference, dnnl::algorithm::convolution_direct, act,
        memory::desc({64, 64, 3, 3}, memory::data_type::bf16, memory::format_tag::any),
        memory::desc({64}, memory::data_type::f32, memory::format_tag::x), act, {1, 1}, {1, 1}, {1, 1});
    const dnnl::convolution_forward::primitive_desc pd(desc, Engine());
    const std::string impl = pd.impl_info_str();
    if (impl.find("ref") == std::string::npos) return true;
    if (why) *why = "oneDNN has only its reference kernels for it here (" + impl + ")";
  } catch (const dnnl::error& e) {
    if (why) *why = std::string("oneDNN offers none here (it needs AVX-512): ") + e.what();
  }
  return false;
}

// A ConfigError naming the reason where Bfloat16Offered is false.
inline void CheckBfloat16Offered() {
  std::string why;
  D3VO_CHECK_AS(ConfigError, Bfloat16Offered(&why), "bfloat16 inference on this CPU: " << why);
}

}  // namespace d3vo::onednn

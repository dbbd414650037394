// What the oneDNN graphs of train/ share (train/onednn_chain.cc, train/onednn_depth.cc).
#pragma once

#include <oneapi/dnnl/dnnl.hpp>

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

}  // namespace d3vo::onednn

// The view synthesis of the loss: a source image seen from the target camera through the predicted
// depth and motion (back-projection, rigid motion, projection, bilinear sampling), as tensor
// operations and as a fused CPU kernel with a hand-written backward; the rigid transforms it uses.
#pragma once

#include <ATen/ATen.h>

namespace d3vo {

// The source image seen from the target camera: each target pixel back-projected with `depth`
// [B, 1, H, W] and `intrinsics` [B, 3, 3], moved by `source_from_target` [B, 4, 4], projected and
// sampled bilinearly (border padding): [B, C, H, W].
at::Tensor WarpSource(const at::Tensor& source, const at::Tensor& depth, const at::Tensor& intrinsics,
                      const at::Tensor& source_from_target);
// K sources per target ([K * B, C, H, W], grouped by k) warped with one depth map as WarpSource does,
// each mapped gain * I + bias (gain, bias [K * B] or [K * B, 1]); `source_from_target` [K * B, 4, 4].
// One pass per pixel with a hand-written backward on the CPU in float (pinhole intrinsics without a
// last-row skew); otherwise the tensor-operation version.
at::Tensor WarpSources(const at::Tensor& sources, const at::Tensor& depth, const at::Tensor& intrinsics,
                       const at::Tensor& source_from_target, const at::Tensor& gain, const at::Tensor& bias);
// Inverse of rigid transforms [B, 4, 4].
at::Tensor InvertRigid(const at::Tensor& transform);
// [B, 4, 4] transforms of the stereo camera pair: right_from_left (sign = +1) or left_from_right (-1).
at::Tensor StereoTransform(const at::Tensor& baseline, double sign);

}  // namespace d3vo

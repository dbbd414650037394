// The self-supervised loss of D3VO (paper Section 3.1): per-pixel minimum of the photometric
// reprojection error over the sources {t-1, t+1, t^s} with Monodepth2's auto-mask, affine brightness
// alignment of each warped source, the Laplacian uncertainty term, the right-depth term, edge-aware
// smoothness and the a, b regularizer. Every term can be switched off; presets name the ablations.
// The formulas and their derivation: docs/training_loss.md.
#pragma once

#include <ATen/ATen.h>
#include <array>

#include <string>
#include <vector>

#include "train/networks.h"
#include "train/train_options.h"

namespace d3vo {

// One training batch on the training device. Images RGB [B, 3, H, W] in [0, 1].
struct LossBatch {
  at::Tensor target, prev, next, stereo;  // I_t, I_{t-1}, I_{t+1}, I_t^s (the right image at t).
  at::Tensor intrinsics;                  // [B, 3, 3] of the left camera at H x W.
  at::Tensor baseline;                    // [B]: the right camera sits at +baseline along x (metres).
};

// What the loss needs from PoseNet, per source in the order prev, next, stereo.
struct SourceMotion {
  at::Tensor prev_from_target, next_from_target;  // [B, 4, 4].
  std::vector<at::Tensor> a, b;                   // 3 x [B, 1]: target ~ a * source + b (prev, next, stereo).
  std::vector<at::Tensor> raw_a, raw_b;           // PoseNet's own a, b of the 3 pairs (what L_ab regularizes).
};

// Turns PoseNet outputs for the pairs (prev, target), (target, next), (target, stereo) into the
// source motions and brightness maps the loss uses (inverting where the pair order requires).
SourceMotion MotionFromPoseNet(const PoseOutput& prev_target, const PoseOutput& target_next,
                               const PoseOutput& target_stereo);

struct LossTerms {
  at::Tensor total;         // Scalar, differentiable.
  double photometric = 0;   // Mean over scales of the (uncertainty-weighted) min reprojection term.
  double reprojection = 0;  // Mean over scales of the plain min reprojection error (comparable across presets).
  double right = 0;         // Mean over scales of the right-depth term.
  double smoothness = 0;    // Weighted smoothness, mean over scales.
  double ab = 0;            // beta * L_ab.
  double automasked = 0;    // Fraction of pixels the auto-mask ignores (scale 0).
  double pose = 0;          // Mean over scales of the per-source pose term (pose_loss "per_source").
  // Of the pixels the reprojection term keeps at scale 0, the fraction each source (prev, next,
  // stereo) gives the minimum error for: only those pixels train the source's pose.
  std::array<double, 3> source_wins = {0, 0, 0};
};

LossTerms ComputeLoss(const LossOptions& options, const LossBatch& batch, const DepthOutput& depth,
                      const SourceMotion& motion);

// ---- The parts, exposed for tests.

// 1 - SSIM over 3x3 windows (reflection padding), halved and clamped to [0, 1]: [B, C, H, W].
at::Tensor SsimDissimilarity(const at::Tensor& x, const at::Tensor& y);
// alpha/2 (1 - SSIM) + (1 - alpha) |x - y|, averaged over channels: [B, 1, H, W].
at::Tensor PhotometricError(const at::Tensor& x, const at::Tensor& y, double alpha);
// The target's part of SSIM, computed once for all sources and scales.
struct TargetStatistics {
  explicit TargetStatistics(const at::Tensor& target);  // [B, C, H, W].
  at::Tensor image, mean, variance;
  at::Tensor Padded() const;  // The image with reflection padding of 1 (made when first asked for).

 private:
  mutable at::Tensor padded;
};
// PhotometricError of K images per target ([K * B, C, H, W], grouped by k) against `target`.
at::Tensor PhotometricErrors(const at::Tensor& x, const TargetStatistics& target, double alpha);
// The same value with a hand-written forward and backward (CPU, float; otherwise PhotometricErrors).
at::Tensor FusedPhotometricErrors(const at::Tensor& x, const TargetStatistics& target, double alpha);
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
// mean(error / sigma + log sigma) over the pixels where `mask` is 1 (all when undefined).
at::Tensor UncertaintyLoss(const at::Tensor& error, const at::Tensor& sigma, const at::Tensor& mask = {});
// Edge-aware smoothness of a mean-normalized disparity [B, 1, h, w] with the image [B, 3, h, w].
at::Tensor EdgeAwareSmoothness(const at::Tensor& disparity, const at::Tensor& image);
// The second-order version: mean |d_xx| e^{-|I_x|} + mean |d_yy| e^{-|I_y|} of the mean-normalized
// disparity (central second differences; the image gradient is the mean of the two one-sided ones).
at::Tensor EdgeAwareSmoothness2(const at::Tensor& disparity, const at::Tensor& image);
// Inverse of rigid transforms [B, 4, 4].
at::Tensor InvertRigid(const at::Tensor& transform);
// [B, 4, 4] transforms of the stereo camera pair: right_from_left (sign = +1) or left_from_right (-1).
at::Tensor StereoTransform(const at::Tensor& baseline, double sign);

}  // namespace d3vo

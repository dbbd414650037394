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

#include "infer/networks.h"
#include "train/photometric_error.h"
#include "train/train_options.h"
#include "train/warp.h"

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

// ---- The other parts, exposed for tests (the photometric error: train/photometric_error.h; the
// warp: train/warp.h).

// mean(error / sigma + log sigma) over the pixels where `mask` is 1 (all when undefined).
at::Tensor UncertaintyLoss(const at::Tensor& error, const at::Tensor& sigma, const at::Tensor& mask = {});
// Edge-aware smoothness of a mean-normalized disparity [B, 1, h, w] with the image [B, 3, h, w].
at::Tensor EdgeAwareSmoothness(const at::Tensor& disparity, const at::Tensor& image);
// The second-order version: mean |d_xx| e^{-|I_x|} + mean |d_yy| e^{-|I_y|} of the mean-normalized
// disparity (central second differences; the image gradient is the mean of the two one-sided ones).
at::Tensor EdgeAwareSmoothness2(const at::Tensor& disparity, const at::Tensor& image);
}  // namespace d3vo

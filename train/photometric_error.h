// The photometric error of the loss: alpha/2 (1 - SSIM) + (1 - alpha) |x - y| (Monodepth2's, D3VO's
// eq. 2), as tensor operations and as a fused CPU kernel with a hand-written backward (the same
// values: tests/train/loss_test.cc).
#pragma once

#include <ATen/ATen.h>

namespace d3vo {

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

}  // namespace d3vo

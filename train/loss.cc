#include "train/loss.h"

#include <algorithm>
#include <cmath>
#include <optional>

#include "common/error.h"

namespace d3vo {

LossOptions LossOptions::Preset(const std::string& name) {
  LossOptions o;
  o.affine = o.uncertainty = o.right_depth = false;
  if (name == "baseline") return o;
  if (name == "ab") {
    o.affine = true;
    return o;
  }
  if (name == "uncer") {
    o.uncertainty = true;
    return o;
  }
  if (name == "full") {
    o.affine = o.uncertainty = o.right_depth = true;
    return o;
  }
  D3VO_THROW(ConfigError, "unknown loss preset '" << name << "', expected baseline|ab|uncer|full");
}

Json LossOptions::Terms() const {
  return Json{{"min_reprojection", true},
              {"automask", automask},
              {"affine", affine},
              {"uncertainty", uncertainty},
              {"right_depth", right_depth},
              {"smoothness", smoothness > 0},
              {"second_order_smoothness", smoothness2 > 0},
              {"ab_regularizer", affine && ab_weight > 0},
              {"ab_placement", EnumName(ab_placement)},
              {"pose_loss", EnumName(pose_loss)},
              {"full_resolution_scales", full_resolution_scales}};
}

// ---------------------------------------------------------------- parts

at::Tensor UncertaintyLoss(const at::Tensor& error, const at::Tensor& sigma, const at::Tensor& mask) {
  const at::Tensor per_pixel = error / sigma + at::log(sigma);
  if (!mask.defined()) return per_pixel.mean();
  return (per_pixel * mask).sum() / mask.sum().clamp_min(1.0);
}

at::Tensor EdgeAwareSmoothness(const at::Tensor& disparity, const at::Tensor& image) {
  const at::Tensor d = disparity / (disparity.mean({2, 3}, true) + 1e-7);
  const int64_t h = d.size(2), w = d.size(3);
  const at::Tensor dx = (d.narrow(3, 0, w - 1) - d.narrow(3, 1, w - 1)).abs();
  const at::Tensor dy = (d.narrow(2, 0, h - 1) - d.narrow(2, 1, h - 1)).abs();
  const at::Tensor ix = (image.narrow(3, 0, w - 1) - image.narrow(3, 1, w - 1)).abs().mean(1, true);
  const at::Tensor iy = (image.narrow(2, 0, h - 1) - image.narrow(2, 1, h - 1)).abs().mean(1, true);
  return (dx * at::exp(-ix)).mean() + (dy * at::exp(-iy)).mean();
}

at::Tensor EdgeAwareSmoothness2(const at::Tensor& disparity, const at::Tensor& image) {
  const at::Tensor d = disparity / (disparity.mean({2, 3}, true) + 1e-7);
  const int64_t h = d.size(2), w = d.size(3);
  const at::Tensor dxx = (d.narrow(3, 0, w - 2) - 2 * d.narrow(3, 1, w - 2) + d.narrow(3, 2, w - 2)).abs();
  const at::Tensor dyy = (d.narrow(2, 0, h - 2) - 2 * d.narrow(2, 1, h - 2) + d.narrow(2, 2, h - 2)).abs();
  const at::Tensor ix = (image.narrow(3, 0, w - 1) - image.narrow(3, 1, w - 1)).abs().mean(1, true);
  const at::Tensor iy = (image.narrow(2, 0, h - 1) - image.narrow(2, 1, h - 1)).abs().mean(1, true);
  const at::Tensor gx = (ix.narrow(3, 0, w - 2) + ix.narrow(3, 1, w - 2)) / 2;
  const at::Tensor gy = (iy.narrow(2, 0, h - 2) + iy.narrow(2, 1, h - 2)) / 2;
  return (dxx * at::exp(-gx)).mean() + (dyy * at::exp(-gy)).mean();
}

SourceMotion MotionFromPoseNet(const PoseOutput& prev_target, const PoseOutput& target_next,
                               const PoseOutput& target_stereo) {
  SourceMotion m;
  // PoseNet(I_a, I_b) gives b_from_a and I_b ~ a I_a + b.
  m.prev_from_target = InvertRigid(PoseMatrix(prev_target.axis_angle, prev_target.translation));
  m.next_from_target = PoseMatrix(target_next.axis_angle, target_next.translation);
  // prev: I_t ~ a I_{t-1} + b directly; next and stereo: I_t ~ (I_s - b) / a.
  m.a = {prev_target.a, 1.0 / target_next.a, 1.0 / target_stereo.a};
  m.b = {prev_target.b, -target_next.b / target_next.a, -target_stereo.b / target_stereo.a};
  m.raw_a = {prev_target.a, target_next.a, target_stereo.a};
  m.raw_b = {prev_target.b, target_next.b, target_stereo.b};
  return m;
}

// ---------------------------------------------------------------- the loss

namespace {

at::Tensor Brightness(const at::Tensor& image, const at::Tensor& a, const at::Tensor& b) {
  return image * a.view({-1, 1, 1, 1}) + b.view({-1, 1, 1, 1});
}

at::Tensor Upsample(const at::Tensor& map, int64_t h, int64_t w) {
  if (map.size(2) == h && map.size(3) == w) return map;
  return at::upsample_bilinear2d(map, {h, w}, /*align_corners=*/false);
}

at::Tensor Downsample(const at::Tensor& image, int64_t h, int64_t w) {
  if (image.size(2) == h && image.size(3) == w) return image;
  return at::upsample_bilinear2d(image, {h, w}, /*align_corners=*/false);
}

}  // namespace

namespace {

// The images of one loss resolution and what depends only on them: at full resolution for every
// scale (Monodepth2's way), or each scale's own (`full_resolution_scales` false).
struct ScaleImages {
  int64_t h = 0, w = 0;
  at::Tensor target, stereo, intrinsics;
  at::Tensor all_sources;  // prev, next, stereo stacked by source.
  at::Tensor valid;        // Target pixels below the over-exposure threshold.
  at::Tensor right_valid;  // The same for the right image.
  at::Tensor identity;     // Min error of the unwarped sources (auto-mask).
  at::Tensor identity_each;  // The unwarped prev and next sources' own errors [2 * B, 1, h, w].
  std::optional<TargetStatistics> target_stats, stereo_stats;
};

// Area average by an integer factor (the factors of the decoder's scales), bilinear otherwise.
at::Tensor Shrink(const at::Tensor& image, int64_t h, int64_t w) {
  if (image.size(2) == h && image.size(3) == w) return image;
  if (image.size(2) % h == 0 && image.size(3) % w == 0 && image.size(2) / h == image.size(3) / w) {
    const int64_t f = image.size(2) / h;
    return at::avg_pool2d(image, {f, f});
  }
  return Downsample(image, h, w);
}

// The pinhole intrinsics of an image resized from w x h to sw x sh (pixel centres at integers).
at::Tensor ScaleIntrinsics(const at::Tensor& k, int64_t h, int64_t w, int64_t sh, int64_t sw) {
  if (sh == h && sw == w) return k;
  const double fx = static_cast<double>(sw) / w, fy = static_cast<double>(sh) / h;
  at::Tensor a = at::zeros({3, 3}, k.options());
  a[0][0] = fx, a[0][2] = 0.5 * fx - 0.5, a[1][1] = fy, a[1][2] = 0.5 * fy - 0.5, a[2][2] = 1.0;
  return at::matmul(a, k);
}

ScaleImages MakeScaleImages(const LossOptions& options, const LossBatch& batch, int64_t h, int64_t w) {
  ScaleImages s;
  s.h = h, s.w = w;
  const int64_t bsize = batch.target.size(0), full_h = batch.target.size(2), full_w = batch.target.size(3);
  s.target = Shrink(batch.target, h, w);
  s.stereo = Shrink(batch.stereo, h, w);
  s.intrinsics = ScaleIntrinsics(batch.intrinsics, full_h, full_w, h, w);
  const std::vector<at::Tensor> sources = {Shrink(batch.prev, h, w), Shrink(batch.next, h, w), s.stereo};
  s.all_sources = at::cat(sources, 0);
  const auto below = [&](const at::Tensor& image) {
    return options.overexposed < 1.0 ? (std::get<0>(image.max(1, true)) < options.overexposed).to(image.dtype())
                                     : at::ones({bsize, 1, h, w}, image.options());
  };
  s.valid = below(s.target);
  s.right_valid = below(s.stereo);
  const double alpha = options.ssim_weight;
  at::NoGradGuard no_grad;
  // The target's (and the right image's) SSIM statistics are the same for every source.
  if (options.shared_target_statistics) {
    s.target_stats.emplace(s.target);
    if (options.right_depth) s.stereo_stats.emplace(s.stereo);
  }
  // The unwarped sources' errors (auto-mask); a tiny offset lets a warped source win ties.
  if (options.automask) {
    const at::Tensor errors = options.shared_target_statistics
                                  ? FusedPhotometricErrors(s.all_sources, *s.target_stats, alpha)
                                  : PhotometricError(s.all_sources, s.target.repeat({3, 1, 1, 1}), alpha);
    s.identity = std::get<0>(errors.view({3, bsize, 1, h, w}).min(0)) + 1e-5;
    s.identity_each = errors.narrow(0, 0, 2 * bsize) + 1e-5;
  }
  return s;
}

}  // namespace

LossTerms ComputeLoss(const LossOptions& options, const LossBatch& batch, const DepthOutput& depth,
                      const SourceMotion& motion) {
  const int64_t bsize = batch.target.size(0), h = batch.target.size(2), w = batch.target.size(3);
  const at::Tensor right_from_left = StereoTransform(batch.baseline, +1.0);
  const std::vector<at::Tensor> source_from_target = {motion.prev_from_target, motion.next_from_target,
                                                      right_from_left};
  const double alpha = options.ssim_weight;
  // The sources' motions and brightness maps stacked by source (the fused warp's inputs).
  const at::Tensor all_transforms = at::cat(source_from_target, 0);
  const bool pose_per_source = options.pose_loss == PoseLoss::kPerSource;
  // The minimum's warps: with the per-source pose term the motion reaches PoseNet only through it.
  const at::Tensor min_transforms = pose_per_source ? all_transforms.detach() : all_transforms;
  at::Tensor all_gain, all_bias, stereo_gain, stereo_bias;
  if (options.affine) {
    all_gain = at::cat({motion.a[0].reshape({bsize}), motion.a[1].reshape({bsize}), motion.a[2].reshape({bsize})});
    all_bias = at::cat({motion.b[0].reshape({bsize}), motion.b[1].reshape({bsize}), motion.b[2].reshape({bsize})});
    // I^s ~ (I_t - b) / a for the stereo pair's map I_t ~ a I^s + b.
    stereo_gain = 1.0 / motion.a[2].reshape({bsize});
    stereo_bias = -motion.b[2].reshape({bsize}) / motion.a[2].reshape({bsize});
  } else {
    all_gain = at::ones({3 * bsize}, batch.target.options());
    all_bias = at::zeros({3 * bsize}, batch.target.options());
    stereo_gain = at::ones({bsize}, batch.target.options());
    stereo_bias = at::zeros({bsize}, batch.target.options());
  }
  const at::Tensor left_from_right = options.right_depth ? StereoTransform(batch.baseline, -1.0) : at::Tensor();
  // D^s is the depth of the camera to the target's right: samples whose stereo partner is on the
  // left (a right-camera target of a split file) do not train it.
  const at::Tensor right_side = (batch.baseline > 0).to(batch.target.dtype()).view({-1, 1, 1, 1});

  std::optional<ScaleImages> full;
  if (options.full_resolution_scales) full.emplace(MakeScaleImages(options, batch, h, w));
  LossTerms terms;
  at::Tensor total = at::zeros({}, batch.target.options());
  const int scales = options.scales;
  for (int s = 0; s < scales; ++s) {
    const int64_t sh = depth.disparity[s].size(2), sw = depth.disparity[s].size(3);
    std::optional<ScaleImages> own;
    if (!full) own.emplace(MakeScaleImages(options, batch, sh, sw));
    const ScaleImages& in = full ? *full : *own;
    const at::Tensor left_depth =
        DisparityToDepth(Upsample(depth.disparity[s], in.h, in.w), options.min_depth, options.max_depth);
    // The first `count` sources (prev, next, stereo order) warped with `depth` and their
    // `transforms` [count * B, 4, 4], brightness-mapped: in one batch, or per source (plain path).
    const auto warp = [&](int64_t count, const at::Tensor& depth, const at::Tensor& transforms) {
      const at::Tensor sources = in.all_sources.narrow(0, 0, count * bsize);
      if (options.fused_warp) {
        return WarpSources(sources, depth, in.intrinsics, transforms, all_gain.narrow(0, 0, count * bsize),
                           all_bias.narrow(0, 0, count * bsize));
      }
      std::vector<at::Tensor> warped;
      for (int64_t k = 0; k < count; ++k) {
        at::Tensor image = WarpSource(sources.narrow(0, k * bsize, bsize), depth, in.intrinsics,
                                      transforms.narrow(0, k * bsize, bsize));
        if (options.affine) image = Brightness(image, motion.a[k], motion.b[k]);
        warped.push_back(image);
      }
      return at::cat(warped, 0);
    };
    const at::Tensor all_warped = warp(3, left_depth, min_transforms);
    const at::Tensor errors = (options.shared_target_statistics
                                   ? FusedPhotometricErrors(all_warped, *in.target_stats, alpha)
                                   : PhotometricError(all_warped, in.target.repeat({3, 1, 1, 1}), alpha))
                                  .view({3, bsize, 1, in.h, in.w})
                                  .permute({1, 0, 2, 3, 4})
                                  .reshape({bsize, 3, in.h, in.w});
    const auto [min_error, best_source] = errors.min(1, true);
    at::Tensor mask = in.valid;
    if (options.automask) {
      const at::Tensor moving = (min_error < in.identity).to(min_error.dtype());
      mask = mask * moving;
      if (s == 0) terms.automasked = 1.0 - moving.mean().item<double>();
    }
    const at::Tensor mask_sum = mask.sum().clamp_min(1.0);
    if (s == 0) {
      at::NoGradGuard no_grad;
      for (int64_t k = 0; k < 3; ++k) {
        terms.source_wins[k] = ((best_source == k).to(mask.dtype()) * mask).sum().item<double>() /
                               mask_sum.item<double>();
      }
    }
    const at::Tensor reprojection = (min_error * mask).sum() / mask_sum;
    terms.reprojection += reprojection.item<double>() / scales;
    at::Tensor photometric = reprojection;
    if (options.uncertainty) {
      photometric = UncertaintyLoss(min_error, Upsample(depth.uncertainty[s], in.h, in.w), mask);
    }
    terms.photometric += photometric.item<double>() / scales;
    at::Tensor scale_loss = photometric;

    if (pose_per_source) {
      // Each temporal source's own error with the depth fixed: PoseNet fits the motion to every
      // pixel the auto-mask keeps for that source, not only to those where it beats the stereo pair.
      const int64_t n = 2 * bsize;
      const at::Tensor warped = warp(2, left_depth.detach(), all_transforms.narrow(0, 0, n));
      const at::Tensor pose_errors = options.shared_target_statistics
                                         ? FusedPhotometricErrors(warped, *in.target_stats, alpha)
                                         : PhotometricError(warped, in.target.repeat({2, 1, 1, 1}), alpha);
      at::Tensor pose_mask = in.valid.repeat({2, 1, 1, 1});
      if (options.automask) pose_mask = pose_mask * (pose_errors.detach() < in.identity_each).to(pose_errors.dtype());
      const at::Tensor pose_term = (pose_errors * pose_mask).sum() / pose_mask.sum().clamp_min(1.0);
      terms.pose += pose_term.item<double>() / scales;
      scale_loss = scale_loss + pose_term;
    }

    if (options.right_depth) {
      // I_t^s synthesized from I_t with the right depth D_t^s.
      const at::Tensor right_depth =
          DisparityToDepth(Upsample(depth.right_disparity[s], in.h, in.w), options.min_depth, options.max_depth);
      at::Tensor synthesized;
      if (options.fused_warp) {
        synthesized = WarpSources(in.target, right_depth, in.intrinsics, left_from_right, stereo_gain, stereo_bias);
      } else {
        synthesized = WarpSource(in.target, right_depth, in.intrinsics, left_from_right);
        // The stereo brightness map is I_t ~ a I^s + b, so I^s ~ (I_t - b) / a.
        if (options.affine)
          synthesized = (synthesized - motion.b[2].view({-1, 1, 1, 1})) / motion.a[2].view({-1, 1, 1, 1});
      }
      const at::Tensor right_valid = in.right_valid * right_side;
      const at::Tensor right_error = options.shared_target_statistics
                                         ? FusedPhotometricErrors(synthesized, *in.stereo_stats, alpha)
                                         : PhotometricError(synthesized, in.stereo, alpha);
      const at::Tensor right = (right_error * right_valid).sum() / right_valid.sum().clamp_min(1.0);
      terms.right += right.item<double>() / scales;
      scale_loss = scale_loss + right;
    }

    // Edge-aware smoothness, first and second order, on the scale's own resolution (the images
    // downsampled once for both).
    if (options.smoothness > 0 || options.smoothness2 > 0) {
      const at::Tensor target = own ? own->target : Downsample(batch.target, sh, sw);
      const at::Tensor stereo = !options.right_depth ? at::Tensor()
                                : own                ? own->stereo
                                                     : Downsample(batch.stereo, sh, sw);
      using Term = at::Tensor (*)(const at::Tensor&, const at::Tensor&);
      for (const auto& [lambda, term] : {std::pair<double, Term>{options.smoothness, &EdgeAwareSmoothness},
                                         std::pair<double, Term>{options.smoothness2, &EdgeAwareSmoothness2}}) {
        if (!(lambda > 0)) continue;
        at::Tensor smooth = term(depth.disparity[s], target);
        if (options.right_depth) smooth = smooth + term(depth.right_disparity[s], stereo);
        smooth = (lambda / std::pow(2.0, s)) * smooth;
        terms.smoothness += smooth.item<double>() / scales;
        scale_loss = scale_loss + smooth;
      }
    }
    total = total + scale_loss / scales;
  }

  if (options.affine && options.ab_weight > 0) {
    at::Tensor ab = at::zeros({}, batch.target.options());
    for (size_t k = 0; k < 3; ++k) ab = ab + ((motion.raw_a[k] - 1).pow(2) + motion.raw_b[k].pow(2)).mean();
    double weight = options.ab_weight;
    if (options.ab_placement == AbPlacement::kRegularizer) {  // Inside each scale's lambda^s, averaged over the scales.
      double mean_lambda = 0;
      for (int s = 0; s < scales; ++s) mean_lambda += options.smoothness / std::pow(2.0, s) / scales;
      weight *= mean_lambda;
    }
    ab = weight * ab;
    terms.ab = ab.item<double>();
    total = total + ab;
  }
  terms.total = total;
  return terms;
}

}  // namespace d3vo

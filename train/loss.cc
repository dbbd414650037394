#include "train/loss.h"

#include <ATen/Parallel.h>
#include <torch/csrc/autograd/custom_function.h>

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
              {"ab_regularizer", affine && ab_weight > 0}};
}

// ---------------------------------------------------------------- parts

at::Tensor SsimDissimilarity(const at::Tensor& x, const at::Tensor& y) {
  constexpr double c1 = 0.01 * 0.01, c2 = 0.03 * 0.03;
  const at::Tensor xp = at::reflection_pad2d(x, {1, 1, 1, 1}), yp = at::reflection_pad2d(y, {1, 1, 1, 1});
  // One pooling call for the five local moments.
  const int64_t c = x.size(1);
  const at::Tensor moments = at::avg_pool2d(at::cat({xp, yp, xp * xp, yp * yp, xp * yp}, 1), {3, 3}, {1, 1});
  const at::Tensor mu_x = moments.narrow(1, 0, c), mu_y = moments.narrow(1, c, c);
  const at::Tensor sigma_x = moments.narrow(1, 2 * c, c) - mu_x * mu_x;
  const at::Tensor sigma_y = moments.narrow(1, 3 * c, c) - mu_y * mu_y;
  const at::Tensor sigma_xy = moments.narrow(1, 4 * c, c) - mu_x * mu_y;
  const at::Tensor n = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2);
  const at::Tensor d = (mu_x * mu_x + mu_y * mu_y + c1) * (sigma_x + sigma_y + c2);
  return at::clamp((1 - n / d) / 2, 0, 1);
}

TargetStatistics::TargetStatistics(const at::Tensor& target) {
  padded = at::reflection_pad2d(target, {1, 1, 1, 1});
  const int64_t c = target.size(1);
  const at::Tensor moments = at::avg_pool2d(at::cat({padded, padded * padded}, 1), {3, 3}, {1, 1});
  mean = moments.narrow(1, 0, c);
  variance = moments.narrow(1, c, c) - mean * mean;
  image = target;
}

at::Tensor PhotometricErrors(const at::Tensor& x, const TargetStatistics& y, double alpha) {
  // x holds K images per target image: [K * B, C, H, W] against [B, C, H, W].
  const int64_t b = y.image.size(0), c = y.image.size(1), h = y.image.size(2), w = y.image.size(3);
  const int64_t k = x.size(0) / b;
  const at::Tensor l1 = (x.view({k, b, c, h, w}) - y.image.unsqueeze(0)).abs().mean(2, true).view({k * b, 1, h, w});
  if (alpha <= 0) return l1;
  constexpr double c1 = 0.01 * 0.01, c2 = 0.03 * 0.03;
  const at::Tensor xp = at::reflection_pad2d(x, {1, 1, 1, 1});
  const at::Tensor xy = (xp.view({k, b, c, h + 2, w + 2}) * y.padded.unsqueeze(0)).view({k * b, c, h + 2, w + 2});
  const at::Tensor moments = at::avg_pool2d(at::cat({xp, xp * xp, xy}, 1), {3, 3}, {1, 1});
  const at::Tensor mu_x = moments.narrow(1, 0, c).view({k, b, c, h, w});
  const at::Tensor sigma_x = moments.narrow(1, c, c).view({k, b, c, h, w}) - mu_x * mu_x;
  const at::Tensor mu_y = y.mean.unsqueeze(0);
  const at::Tensor sigma_xy = moments.narrow(1, 2 * c, c).view({k, b, c, h, w}) - mu_x * mu_y;
  const at::Tensor n = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2);
  const at::Tensor d = (mu_x * mu_x + mu_y * mu_y + c1) * (sigma_x + y.variance.unsqueeze(0) + c2);
  const at::Tensor ssim = at::clamp((1 - n / d) / 2, 0, 1).mean(2, true).view({k * b, 1, h, w});
  return alpha * ssim + (1 - alpha) * l1;
}

// ---- The fused photometric error: forward and backward in a few passes over memory, instead of the
// ~30 tensor operations (and as many saved intermediates) that autograd records for SSIM + L1.

namespace {

inline int64_t Reflect(int64_t i, int64_t n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); }

constexpr double kC1 = 0.01 * 0.01, kC2 = 0.03 * 0.03;

// The moments of x over the 3x3 window of (i, j) (reflection at the borders) and y's product term.
struct Window {
  double mean, square, cross;  // E[x], E[x^2], E[x y].
};
inline Window Moments(const float* x, const float* y, int64_t h, int64_t w, int64_t i, int64_t j) {
  double sx = 0, sxx = 0, sxy = 0;
  for (int64_t di = -1; di <= 1; ++di) {
    const int64_t r = Reflect(i + di, h) * w;
    for (int64_t dj = -1; dj <= 1; ++dj) {
      const int64_t k = r + Reflect(j + dj, w);
      const double v = x[k];
      sx += v, sxx += v * v, sxy += v * y[k];
    }
  }
  return {sx / 9, sxx / 9, sxy / 9};
}

class FusedPhotometric : public torch::autograd::Function<FusedPhotometric> {
 public:
  // x [K*B, C, H, W] float contiguous; target image, mean, variance [B, C, H, W]. -> [K*B, 1, H, W].
  static at::Tensor forward(torch::autograd::AutogradContext* ctx, const at::Tensor& x, const at::Tensor& image,
                            const at::Tensor& mean, const at::Tensor& variance, double alpha) {
    const at::Tensor xc = x.contiguous(), yc = image.contiguous(), mc = mean.contiguous(), vc = variance.contiguous();
    const int64_t n = xc.size(0), c = xc.size(1), h = xc.size(2), w = xc.size(3), b = yc.size(0);
    at::Tensor out = at::zeros({n, 1, h, w}, xc.options());
    const float *px = xc.data_ptr<float>(), *py = yc.data_ptr<float>(), *pm = mc.data_ptr<float>(),
                *pv = vc.data_ptr<float>();
    float* po = out.data_ptr<float>();
    const int64_t plane = h * w;
    at::parallel_for(0, n * h, 1, [&](int64_t begin, int64_t end) {
      for (int64_t row = begin; row < end; ++row) {
        const int64_t s = row / h, i = row % h, t = s % b;
        float* o = po + s * plane + i * w;
        for (int64_t ch = 0; ch < c; ++ch) {
          const float* xs = px + (s * c + ch) * plane;
          const float* ys = py + (t * c + ch) * plane;
          const float* ms = pm + (t * c + ch) * plane;
          const float* vs = pv + (t * c + ch) * plane;
          for (int64_t j = 0; j < w; ++j) {
            const Window m = Moments(xs, ys, h, w, i, j);
            const double my = ms[i * w + j], vy = vs[i * w + j];
            const double n1 = 2 * m.mean * my + kC1, n2 = 2 * (m.cross - m.mean * my) + kC2;
            const double d1 = m.mean * m.mean + my * my + kC1, d2 = m.square - m.mean * m.mean + vy + kC2;
            const double dissimilarity = std::clamp((1 - n1 * n2 / (d1 * d2)) / 2, 0.0, 1.0);
            const double l1 = std::abs(static_cast<double>(xs[i * w + j]) - ys[i * w + j]);
            o[j] += static_cast<float>((alpha * dissimilarity + (1 - alpha) * l1) / static_cast<double>(c));
          }
        }
      }
    });
    ctx->save_for_backward({xc, yc, mc, vc});
    ctx->saved_data["alpha"] = alpha;
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const at::Tensor &x = saved[0], &y = saved[1], &mean = saved[2], &variance = saved[3];
    const double alpha = ctx->saved_data["alpha"].toDouble();
    const at::Tensor grad = grad_outputs[0].contiguous();
    const int64_t n = x.size(0), c = x.size(1), h = x.size(2), w = x.size(3), b = y.size(0);
    at::Tensor grad_x = at::zeros_like(x);
    const float *px = x.data_ptr<float>(), *py = y.data_ptr<float>(), *pm = mean.data_ptr<float>(),
                *pv = variance.data_ptr<float>(), *pg = grad.data_ptr<float>();
    float* pgx = grad_x.data_ptr<float>();
    const int64_t plane = h * w;
    // One plane (sample, channel) per task: the 3x3 scatter stays inside it.
    at::parallel_for(0, n * c, 1, [&](int64_t begin, int64_t end) {
      std::vector<double> a(static_cast<size_t>(plane)), bq(static_cast<size_t>(plane)), cq(static_cast<size_t>(plane));
      for (int64_t task = begin; task < end; ++task) {
        const int64_t s = task / c, ch = task % c, t = s % b;
        const float* xs = px + task * plane;
        const float* ys = py + (t * c + ch) * plane;
        const float* ms = pm + (t * c + ch) * plane;
        const float* vs = pv + (t * c + ch) * plane;
        const float* gs = pg + s * plane;
        float* gx = pgx + task * plane;
        // Per output pixel: dL/d(E[x]), dL/d(E[x^2]), dL/d(E[xy]) of its window, each / 9.
        for (int64_t i = 0; i < h; ++i) {
          for (int64_t j = 0; j < w; ++j) {
            const int64_t k = i * w + j;
            const Window m = Moments(xs, ys, h, w, i, j);
            const double my = ms[k], vy = vs[k];
            const double n1 = 2 * m.mean * my + kC1, n2 = 2 * (m.cross - m.mean * my) + kC2;
            const double d1 = m.mean * m.mean + my * my + kC1, d2 = m.square - m.mean * m.mean + vy + kC2;
            const double ssim = n1 * n2 / (d1 * d2);
            const double raw = (1 - ssim) / 2;
            const double g = raw >= 0 && raw <= 1 ? -0.5 * alpha * gs[k] / static_cast<double>(c) : 0.0;
            const double inv = 1.0 / (d1 * d2);
            const double ds_dmean =
                n2 * inv * 2 * my - n1 * inv * 2 * my - ssim / d1 * 2 * m.mean + ssim / d2 * 2 * m.mean;
            a[static_cast<size_t>(k)] = g * ds_dmean / 9;
            bq[static_cast<size_t>(k)] = g * (-ssim / d2) / 9;
            cq[static_cast<size_t>(k)] = g * (2 * n1 * inv) / 9;
            const double diff = static_cast<double>(xs[k]) - ys[k];
            gx[k] += static_cast<float>((1 - alpha) / static_cast<double>(c) * gs[k] *
                                        (diff > 0   ? 1.0
                                         : diff < 0 ? -1.0
                                                    : 0.0));
          }
        }
        for (int64_t i = 0; i < h; ++i) {
          for (int64_t j = 0; j < w; ++j) {
            const size_t k = static_cast<size_t>(i * w + j);
            const double ak = a[k], bk = bq[k], ck = cq[k];
            if (ak == 0 && bk == 0 && ck == 0) continue;
            for (int64_t di = -1; di <= 1; ++di) {
              const int64_t r = Reflect(i + di, h) * w;
              for (int64_t dj = -1; dj <= 1; ++dj) {
                const int64_t q = r + Reflect(j + dj, w);
                gx[q] += static_cast<float>(ak + 2 * xs[q] * bk + ys[q] * ck);
              }
            }
          }
        }
      }
    });
    return {grad_x, at::Tensor(), at::Tensor(), at::Tensor(), at::Tensor()};
  }
};

}  // namespace

at::Tensor FusedPhotometricErrors(const at::Tensor& x, const TargetStatistics& target, double alpha) {
  if (!x.device().is_cpu() || x.scalar_type() != at::kFloat || target.image.scalar_type() != at::kFloat) {
    return PhotometricErrors(x, target, alpha);  // CUDA and double: the tensor-operation version.
  }
  return FusedPhotometric::apply(x, target.image, target.mean, target.variance, alpha);
}

at::Tensor PhotometricError(const at::Tensor& x, const at::Tensor& y, double alpha) {
  const at::Tensor l1 = (x - y).abs().mean(1, true);
  if (alpha <= 0) return l1;
  return alpha * SsimDissimilarity(x, y).mean(1, true) + (1 - alpha) * l1;
}

at::Tensor InvertRigid(const at::Tensor& transform) {
  const at::Tensor r_t = transform.narrow(1, 0, 3).narrow(2, 0, 3).transpose(1, 2);
  const at::Tensor t = transform.narrow(1, 0, 3).narrow(2, 3, 1);
  at::Tensor out = at::zeros_like(transform);
  out.narrow(1, 0, 3).narrow(2, 0, 3).copy_(r_t);
  out.narrow(1, 0, 3).narrow(2, 3, 1).copy_(-r_t.bmm(t));
  out.select(1, 3).select(1, 3).fill_(1.0);
  return out;
}

at::Tensor StereoTransform(const at::Tensor& baseline, double sign) {
  const int64_t b = baseline.size(0);
  at::Tensor m = at::eye(4, baseline.options()).unsqueeze(0).repeat({b, 1, 1});
  // A point x in the left camera is x - (baseline, 0, 0) in the right one.
  m.select(1, 0).select(1, 3).copy_(-sign * baseline);
  return m;
}

at::Tensor WarpSource(const at::Tensor& source, const at::Tensor& depth, const at::Tensor& intrinsics,
                      const at::Tensor& source_from_target) {
  const int64_t b = depth.size(0), h = depth.size(2), w = depth.size(3);
  const auto options = depth.options();
  const at::Tensor ys = at::arange(h, options).view({h, 1}).expand({h, w});
  const at::Tensor xs = at::arange(w, options).view({1, w}).expand({h, w});
  const at::Tensor pixels = at::stack({xs, ys, at::ones({h, w}, options)}, 0).view({1, 3, h * w});  // [1, 3, HW]
  // p_source ~ K R K^-1 (depth * pixel) + K t.
  const at::Tensor rotation = source_from_target.narrow(1, 0, 3).narrow(2, 0, 3);
  const at::Tensor translation = source_from_target.narrow(1, 0, 3).narrow(2, 3, 1);
  const at::Tensor krk = intrinsics.bmm(rotation).bmm(at::inverse(intrinsics));
  const at::Tensor p = krk.bmm(pixels.expand({b, 3, h * w}) * depth.view({b, 1, h * w})) + intrinsics.bmm(translation);
  const at::Tensor z = p.narrow(1, 2, 1).clamp_min(1e-3);
  const at::Tensor u = p.narrow(1, 0, 1) / z, v = p.narrow(1, 1, 1) / z;
  // align_corners = true pairs pixel centre u with u / (W - 1) * 2 - 1.
  const at::Tensor grid = at::cat({u / static_cast<double>(w - 1) * 2 - 1, v / static_cast<double>(h - 1) * 2 - 1}, 1)
                              .view({b, 2, h, w})
                              .permute({0, 2, 3, 1});
  return at::grid_sampler(source, grid, /*bilinear*/ 0, /*border*/ 1, /*align_corners=*/true);
}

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

LossTerms ComputeLoss(const LossOptions& options, const LossBatch& batch, const DepthOutput& depth,
                      const SourceMotion& motion) {
  const int64_t bsize = batch.target.size(0), h = batch.target.size(2), w = batch.target.size(3);
  const std::vector<at::Tensor> sources = {batch.prev, batch.next, batch.stereo};
  const at::Tensor right_from_left = StereoTransform(batch.baseline, +1.0);
  const std::vector<at::Tensor> source_from_target = {motion.prev_from_target, motion.next_from_target,
                                                      right_from_left};
  const double alpha = options.ssim_weight;
  const at::Tensor valid = options.overexposed < 1.0
                               ? (std::get<0>(batch.target.max(1, true)) < options.overexposed).to(batch.target.dtype())
                               : at::ones({bsize, 1, h, w}, batch.target.options());

  // The target's (and the right image's) SSIM statistics are the same for every source and scale.
  std::optional<TargetStatistics> target_stats, stereo_stats;
  if (options.shared_target_statistics) {
    at::NoGradGuard no_grad;
    target_stats.emplace(batch.target);
    if (options.right_depth) stereo_stats.emplace(batch.stereo);
  }
  // The unwarped sources' errors (auto-mask), once for all scales; a tiny offset lets a warped
  // source win ties.
  at::Tensor identity;
  if (options.automask) {
    at::NoGradGuard no_grad;
    const at::Tensor unwarped = at::cat(sources, 0);
    const at::Tensor errors = options.shared_target_statistics
                                  ? FusedPhotometricErrors(unwarped, *target_stats, alpha)
                                  : PhotometricError(unwarped, batch.target.repeat({3, 1, 1, 1}), alpha);
    identity = std::get<0>(errors.view({3, bsize, 1, h, w}).min(0)) + 1e-5;
  }
  LossTerms terms;
  at::Tensor total = at::zeros({}, batch.target.options());
  const int scales = options.scales;
  for (int s = 0; s < scales; ++s) {
    const at::Tensor disparity = Upsample(depth.disparity[s], h, w);
    const at::Tensor left_depth = DisparityToDepth(disparity, options.min_depth, options.max_depth);
    // All sources warped in one batch.
    std::vector<at::Tensor> warped;
    for (size_t k = 0; k < sources.size(); ++k) {
      at::Tensor image = WarpSource(sources[k], left_depth, batch.intrinsics, source_from_target[k]);
      if (options.affine) image = Brightness(image, motion.a[k], motion.b[k]);
      warped.push_back(image);
    }
    const at::Tensor errors = (options.shared_target_statistics
                                   ? FusedPhotometricErrors(at::cat(warped, 0), *target_stats, alpha)
                                   : PhotometricError(at::cat(warped, 0), batch.target.repeat({3, 1, 1, 1}), alpha))
                                  .view({3, bsize, 1, h, w})
                                  .permute({1, 0, 2, 3, 4})
                                  .reshape({bsize, 3, h, w});
    at::Tensor min_error = std::get<0>(errors.min(1, true));
    at::Tensor mask = valid;
    if (options.automask) {
      const at::Tensor moving = (min_error < identity).to(min_error.dtype());
      mask = mask * moving;
      if (s == 0) terms.automasked = 1.0 - moving.mean().item<double>();
    }
    const at::Tensor mask_sum = mask.sum().clamp_min(1.0);
    const at::Tensor reprojection = (min_error * mask).sum() / mask_sum;
    terms.reprojection += reprojection.item<double>() / scales;
    at::Tensor photometric = reprojection;
    if (options.uncertainty) {
      photometric = UncertaintyLoss(min_error, Upsample(depth.uncertainty[s], h, w), mask);
    }
    terms.photometric += photometric.item<double>() / scales;
    at::Tensor scale_loss = photometric;

    if (options.right_depth) {
      // I_t^s synthesized from I_t with the right depth D_t^s.
      const at::Tensor right_depth =
          DisparityToDepth(Upsample(depth.right_disparity[s], h, w), options.min_depth, options.max_depth);
      at::Tensor synthesized =
          WarpSource(batch.target, right_depth, batch.intrinsics, StereoTransform(batch.baseline, -1.0));
      // The stereo brightness map is I_t ~ a I^s + b, so I^s ~ (I_t - b) / a.
      if (options.affine)
        synthesized = (synthesized - motion.b[2].view({-1, 1, 1, 1})) / motion.a[2].view({-1, 1, 1, 1});
      at::Tensor right_valid =
          options.overexposed < 1.0
              ? (std::get<0>(batch.stereo.max(1, true)) < options.overexposed).to(batch.stereo.dtype())
              : at::ones_like(right_depth);
      // D^s is the depth of the camera to the target's right: samples whose stereo partner is on
      // the left (a right-camera target of a split file) do not train it.
      right_valid = right_valid * (batch.baseline > 0).to(right_valid.dtype()).view({-1, 1, 1, 1});
      const at::Tensor right_error = options.shared_target_statistics
                                         ? FusedPhotometricErrors(synthesized, *stereo_stats, alpha)
                                         : PhotometricError(synthesized, batch.stereo, alpha);
      const at::Tensor right = (right_error * right_valid).sum() / right_valid.sum().clamp_min(1.0);
      terms.right += right.item<double>() / scales;
      scale_loss = scale_loss + right;
    }

    if (options.smoothness > 0) {
      const double weight = options.smoothness / std::pow(2.0, s);
      const int64_t sh = depth.disparity[s].size(2), sw = depth.disparity[s].size(3);
      at::Tensor smooth = EdgeAwareSmoothness(depth.disparity[s], Downsample(batch.target, sh, sw));
      if (options.right_depth) {
        smooth = smooth + EdgeAwareSmoothness(depth.right_disparity[s], Downsample(batch.stereo, sh, sw));
      }
      smooth = weight * smooth;
      terms.smoothness += smooth.item<double>() / scales;
      scale_loss = scale_loss + smooth;
    }
    total = total + scale_loss / scales;
  }

  if (options.affine && options.ab_weight > 0) {
    at::Tensor ab = at::zeros({}, batch.target.options());
    for (size_t k = 0; k < 3; ++k) ab = ab + ((motion.raw_a[k] - 1).pow(2) + motion.raw_b[k].pow(2)).mean();
    ab = options.ab_weight * ab;
    terms.ab = ab.item<double>();
    total = total + ab;
  }
  terms.total = total;
  return terms;
}

}  // namespace d3vo

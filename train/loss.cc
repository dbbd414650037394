#include "train/loss.h"

#include <ATen/Parallel.h>
#include <ATen/record_function.h>
#include <torch/csrc/autograd/custom_function.h>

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

namespace {
void BoxMomentsOfPlanes(const at::Tensor& image, at::Tensor& mean, at::Tensor& variance);
}  // namespace

TargetStatistics::TargetStatistics(const at::Tensor& target) : image(target) {
  if (target.device().is_cpu() && target.scalar_type() == at::kFloat && target.size(2) >= 2 && target.size(3) >= 2) {
    BoxMomentsOfPlanes(target.contiguous(), mean, variance);
    return;
  }
  const int64_t c = target.size(1);
  const at::Tensor moments =
      at::avg_pool2d(at::cat({Padded(), Padded() * Padded()}, 1), {3, 3}, {1, 1});
  mean = moments.narrow(1, 0, c);
  variance = moments.narrow(1, c, c) - mean * mean;
}

at::Tensor TargetStatistics::Padded() const {
  if (!padded.defined()) padded = at::reflection_pad2d(image, {1, 1, 1, 1});
  return padded;
}

at::Tensor PhotometricErrors(const at::Tensor& x, const TargetStatistics& y, double alpha) {
  // x holds K images per target image: [K * B, C, H, W] against [B, C, H, W].
  const int64_t b = y.image.size(0), c = y.image.size(1), h = y.image.size(2), w = y.image.size(3);
  const int64_t k = x.size(0) / b;
  const at::Tensor l1 = (x.view({k, b, c, h, w}) - y.image.unsqueeze(0)).abs().mean(2, true).view({k * b, 1, h, w});
  if (alpha <= 0) return l1;
  constexpr double c1 = 0.01 * 0.01, c2 = 0.03 * 0.03;
  const at::Tensor xp = at::reflection_pad2d(x, {1, 1, 1, 1});
  const at::Tensor xy = (xp.view({k, b, c, h + 2, w + 2}) * y.Padded().unsqueeze(0)).view({k * b, c, h + 2, w + 2});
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
constexpr float kNinth = 1.0f / 9.0f;

// out[j] = (v[j-1] + v[j] + v[j+1]) / 9 with reflection at both ends (w >= 2).
inline void BoxRow(const float* __restrict v, float* __restrict out, int64_t w) {
  out[0] = (2 * v[1] + v[0]) * kNinth;
  for (int64_t j = 1; j + 1 < w; ++j) out[j] = (v[j - 1] + v[j] + v[j + 1]) * kNinth;
  out[w - 1] = (2 * v[w - 2] + v[w - 1]) * kNinth;
}

// The adjoint of BoxRow without the 1/9: t[k] = sum_j a[j] * (how often v[k] enters out[j]).
inline void BoxRowAdjoint(const float* __restrict a, float* __restrict t, int64_t w) {
  t[0] = a[0] + a[1];
  for (int64_t k = 1; k + 1 < w; ++k) t[k] = a[k - 1] + a[k] + a[k + 1];
  t[w - 1] = a[w - 2] + a[w - 1];
  t[1] += a[0];          // out[0]'s reflected left neighbour is v[1] ...
  t[w - 2] += a[w - 1];  // ... and out[w-1]'s right one v[w-2].
}

// E[x], E[x^2] and E[x y] over the 3x3 window of every pixel of one plane (reflection at the
// borders, as reflection_pad2d + avg_pool2d): separable sums, rows first.
struct BoxScratch {
  explicit BoxScratch(int64_t w) : vx(w), vxx(w), vxy(w) {}
  std::vector<float> vx, vxx, vxy;
};
void BoxMoments(const float* __restrict x, const float* __restrict y, int64_t h, int64_t w, BoxScratch& s,
                float* __restrict mean, float* __restrict square, float* __restrict cross) {
  float* __restrict vx = s.vx.data();
  float* __restrict vxx = s.vxx.data();
  float* __restrict vxy = s.vxy.data();
  for (int64_t i = 0; i < h; ++i) {
    const int64_t r0 = Reflect(i - 1, h) * w, r1 = i * w, r2 = Reflect(i + 1, h) * w;
    for (int64_t j = 0; j < w; ++j) {
      const float a = x[r0 + j], b = x[r1 + j], c = x[r2 + j];
      vx[j] = a + b + c;
      vxx[j] = a * a + b * b + c * c;
      vxy[j] = a * y[r0 + j] + b * y[r1 + j] + c * y[r2 + j];
    }
    BoxRow(vx, mean + r1, w);
    BoxRow(vxx, square + r1, w);
    BoxRow(vxy, cross + r1, w);
  }
}

// The per-pixel parts, in float (as the tensor-operation version) and written so that the
// compiler vectorizes them.
constexpr float kC1f = static_cast<float>(kC1), kC2f = static_cast<float>(kC2);

// o += ssim_weight * clamp((1 - SSIM) / 2, 0, 1) + l1_weight * |x - y| from the window moments.
void SsimAndL1(const float* __restrict x, const float* __restrict y, const float* __restrict mean,
               const float* __restrict square, const float* __restrict cross, const float* __restrict mean_y,
               const float* __restrict variance_y, int64_t n, float ssim_weight, float l1_weight,
               float* __restrict o) {
#pragma omp simd
  for (int64_t k = 0; k < n; ++k) {
    const float m = mean[k], my = mean_y[k];
    const float n1 = 2 * m * my + kC1f, n2 = 2 * (cross[k] - m * my) + kC2f;
    const float d1 = m * m + my * my + kC1f, d2 = square[k] - m * m + variance_y[k] + kC2f;
    // Clamped to [0, 1] without branches (so that the loop vectorizes), exactly inside the range:
    // max(d, 0) = (d + |d|) / 2, then min(d, 1) = d - max(d - 1, 0).
    float dissimilarity = (1 - n1 * n2 / (d1 * d2)) * 0.5f;
    dissimilarity = 0.5f * (dissimilarity + __builtin_fabsf(dissimilarity));
    const float over = dissimilarity - 1.0f;
    dissimilarity -= 0.5f * (over + __builtin_fabsf(over));
    o[k] += ssim_weight * dissimilarity + l1_weight * __builtin_fabsf(x[k] - y[k]);
  }
}

// In place: the moments (mean, square, cross) become the loss's derivatives by them, each / 9.
void SsimDerivatives(const float* __restrict mean_y, const float* __restrict variance_y,
                     const float* __restrict grad, int64_t n, float ssim_weight, float* __restrict mean,
                     float* __restrict square, float* __restrict cross) {
#pragma omp simd
  for (int64_t k = 0; k < n; ++k) {
    const float m = mean[k], my = mean_y[k];
    const float n1 = 2 * m * my + kC1f, n2 = 2 * (cross[k] - m * my) + kC2f;
    const float d1 = m * m + my * my + kC1f, d2 = square[k] - m * m + variance_y[k] + kC2f;
    const float inv = 1.0f / (d1 * d2);
    const float ssim = n1 * n2 * inv;
    const float raw = (1 - ssim) * 0.5f;
    const float inside = static_cast<float>(raw >= 0) * static_cast<float>(raw <= 1);  // The clamp's derivative.
    const float g = inside * -0.5f * ssim_weight * grad[k] * kNinth;
    const float inv1 = 1.0f / d1, inv2 = 1.0f / d2;
    mean[k] = g * (2 * my * (n2 - n1) * inv - 2 * m * ssim * inv1 + 2 * m * ssim * inv2);
    square[k] = g * (-ssim * inv2);
    cross[k] = g * (2 * n1 * inv);
  }
}

inline void AddRow(const float* __restrict from, float* __restrict to, int64_t w) {
  for (int64_t j = 0; j < w; ++j) to[j] += from[j];
}

// dL/dx = box'(A) + 2 x box'(B) + y box'(C) + the L1 term.
void CombineGradient(const float* __restrict x, const float* __restrict y, const float* __restrict grad,
                     const float* __restrict ga, const float* __restrict gb, const float* __restrict gc, int64_t n,
                     float l1_weight, float* __restrict out) {
#pragma omp simd
  for (int64_t k = 0; k < n; ++k) {
    const float diff = x[k] - y[k];
    const float sign = static_cast<float>(diff > 0) - static_cast<float>(diff < 0);
    out[k] = ga[k] + 2 * x[k] * gb[k] + y[k] * gc[k] + l1_weight * grad[k] * sign;
  }
}

// E[x] and E[x^2] - E[x]^2 over the 3x3 windows of every plane of a [B, C, H, W] image.
void BoxMomentsOfPlanes(const at::Tensor& image, at::Tensor& mean, at::Tensor& variance) {
  const int64_t planes = image.size(0) * image.size(1), h = image.size(2), w = image.size(3), plane = h * w;
  mean = at::empty_like(image);
  variance = at::empty_like(image);
  const float* px = image.data_ptr<float>();
  float *pm = mean.data_ptr<float>(), *pv = variance.data_ptr<float>();
  at::parallel_for(0, planes, 1, [&](int64_t begin, int64_t end) {
    BoxScratch scratch(w);
    std::vector<float> cross(static_cast<size_t>(plane));
    for (int64_t q = begin; q < end; ++q) {
      const float* x = px + q * plane;
      float* __restrict m = pm + q * plane;
      float* __restrict v = pv + q * plane;
      BoxMoments(x, x, h, w, scratch, m, v, cross.data());
      for (int64_t k = 0; k < plane; ++k) v[k] -= m[k] * m[k];
    }
  });
}

class FusedPhotometric : public torch::autograd::Function<FusedPhotometric> {
 public:
  // x [K*B, C, H, W] float contiguous; target image, mean, variance [B, C, H, W]. -> [K*B, 1, H, W].
  static at::Tensor forward(torch::autograd::AutogradContext* ctx, const at::Tensor& x, const at::Tensor& image,
                            const at::Tensor& mean, const at::Tensor& variance, double alpha) {
    RECORD_FUNCTION("d3vo::FusedPhotometric::forward", std::vector<c10::IValue>());
    const at::Tensor xc = x.contiguous(), yc = image.contiguous(), mc = mean.contiguous(), vc = variance.contiguous();
    const int64_t n = xc.size(0), c = xc.size(1), h = xc.size(2), w = xc.size(3), b = yc.size(0);
    D3VO_CHECK(h >= 2 && w >= 2, "photometric error of a " << w << "x" << h << " image");
    at::Tensor out = at::zeros({n, 1, h, w}, xc.options());
    const float *px = xc.data_ptr<float>(), *py = yc.data_ptr<float>(), *pm = mc.data_ptr<float>(),
                *pv = vc.data_ptr<float>();
    float* po = out.data_ptr<float>();
    const int64_t plane = h * w;
    const float l1_weight = static_cast<float>((1 - alpha) / static_cast<double>(c));
    const float ssim_weight = static_cast<float>(alpha / static_cast<double>(c));
    // One sample per task (its channels add into one output plane).
    at::parallel_for(0, n, 1, [&](int64_t begin, int64_t end) {
      BoxScratch scratch(w);
      std::vector<float> mx(static_cast<size_t>(plane)), sx(static_cast<size_t>(plane)), cx(static_cast<size_t>(plane));
      for (int64_t s = begin; s < end; ++s) {
        const int64_t t = s % b;
        float* o = po + s * plane;
        for (int64_t ch = 0; ch < c; ++ch) {
          const float* xs = px + (s * c + ch) * plane;
          const float* ys = py + (t * c + ch) * plane;
          const float* ms = pm + (t * c + ch) * plane;
          const float* vs = pv + (t * c + ch) * plane;
          BoxMoments(xs, ys, h, w, scratch, mx.data(), sx.data(), cx.data());
          SsimAndL1(xs, ys, mx.data(), sx.data(), cx.data(), ms, vs, plane, ssim_weight, l1_weight, o);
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
    at::Tensor grad_x = at::empty_like(x);
    const float *px = x.data_ptr<float>(), *py = y.data_ptr<float>(), *pm = mean.data_ptr<float>(),
                *pv = variance.data_ptr<float>(), *pg = grad.data_ptr<float>();
    float* pgx = grad_x.data_ptr<float>();
    const int64_t plane = h * w;
    const float ssim_weight = static_cast<float>(alpha / static_cast<double>(c));
    const float l1_weight = static_cast<float>((1 - alpha) / static_cast<double>(c));
    // One plane (sample, channel) per task. The error at p depends on x through its window's
    // E[x], E[x^2], E[xy]: per pixel the derivatives by those three (A, B, C, each / 9), then the
    // adjoint of the box filter spreads them back: dL/dx = box'(A) + 2 x box'(B) + y box'(C).
    at::parallel_for(0, n * c, 1, [&](int64_t begin, int64_t end) {
      BoxScratch scratch(w);
      const size_t p = static_cast<size_t>(plane), ws = static_cast<size_t>(w);
      std::vector<float> ca(p), cb(p), cc(p), ga(p), gb(p), gc(p), ta(ws), tb(ws), tc(ws);
      for (int64_t task = begin; task < end; ++task) {
        const int64_t s = task / c, ch = task % c, t = s % b;
        const float* xs = px + task * plane;
        const float* ys = py + (t * c + ch) * plane;
        const float* ms = pm + (t * c + ch) * plane;
        const float* vs = pv + (t * c + ch) * plane;
        const float* gs = pg + s * plane;
        float* gx = pgx + task * plane;
        BoxMoments(xs, ys, h, w, scratch, ca.data(), cb.data(), cc.data());
        SsimDerivatives(ms, vs, gs, plane, ssim_weight, ca.data(), cb.data(), cc.data());
        std::fill(ga.begin(), ga.end(), 0.0f);
        std::fill(gb.begin(), gb.end(), 0.0f);
        std::fill(gc.begin(), gc.end(), 0.0f);
        for (int64_t i = 0; i < h; ++i) {
          BoxRowAdjoint(ca.data() + i * w, ta.data(), w);
          BoxRowAdjoint(cb.data() + i * w, tb.data(), w);
          BoxRowAdjoint(cc.data() + i * w, tc.data(), w);
          for (const int64_t r : {Reflect(i - 1, h), i, Reflect(i + 1, h)}) {
            AddRow(ta.data(), ga.data() + r * w, w);
            AddRow(tb.data(), gb.data() + r * w, w);
            AddRow(tc.data(), gc.data() + r * w, w);
          }
        }
        CombineGradient(xs, ys, gs, ga.data(), gb.data(), gc.data(), plane, l1_weight, gx);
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

// ---- The fused warp: back-projection, motion, projection, bilinear sampling (border padding,
// align_corners = true, as WarpSource) and the brightness map a I + b of K sources in one pass per
// pixel, and a backward that recomputes the projection instead of keeping ~15 saved intermediates.
// The sources take no gradient (they are images); depth, the transforms and a, b do.

namespace {

// Pinhole intrinsics of one sample (the last row of K is (0, 0, 1)).
struct PinholeK {
  float fx, s, cx, fy, cy;
};
PinholeK ReadIntrinsics(const float* k) { return {k[0], k[1], k[2], k[4], k[5]}; }

// The row buffers of one image row and one source: the point in the source camera and its
// (unclipped) projection. Written by a loop the compiler vectorizes.
struct RowProjection {
  explicit RowProjection(int64_t w) : px(w), py(w), iz(w), unclamped(w), u(w), v(w) {}
  std::vector<float> px, py, iz, unclamped, u, v;
};

// Row i of one target: x = depth * K^-1 (j, i, 1), p = R x + t, z = max(p_z, 1e-3).
void ProjectRow(const PinholeK& k, const float* t, const float* __restrict depth, int64_t i, int64_t w,
                RowProjection& out) {
  const float ry = (static_cast<float>(i) - k.cy) / k.fy;
  const float ifx = 1.0f / k.fx;
  float* __restrict px = out.px.data();
  float* __restrict py = out.py.data();
  float* __restrict iz = out.iz.data();
  float* __restrict unclamped = out.unclamped.data();
  float* __restrict u = out.u.data();
  float* __restrict v = out.v.data();
#pragma omp simd
  for (int64_t j = 0; j < w; ++j) {
    const float d = depth[j];
    const float rx = (static_cast<float>(j) - k.cx - k.s * ry) * ifx;
    const float x0 = d * rx, x1 = d * ry, x2 = d;
    const float p0 = t[0] * x0 + t[1] * x1 + t[2] * x2 + t[3];
    const float p1 = t[4] * x0 + t[5] * x1 + t[6] * x2 + t[7];
    const float p2 = t[8] * x0 + t[9] * x1 + t[10] * x2 + t[11];
    const float ok = static_cast<float>(p2 >= 1e-3f);
    const float z = ok * p2 + (1 - ok) * 1e-3f;
    const float inv = 1.0f / z;
    px[j] = p0, py[j] = p1, iz[j] = inv, unclamped[j] = ok;
    u[j] = (k.fx * p0 + k.s * p1) * inv + k.cx;
    v[j] = k.fy * p1 * inv + k.cy;
  }
}

// A bilinear sample of the source at (u, v) with border padding (align_corners = true, as
// grid_sample): coordinates clipped to the image, corners outside it count as 0.
struct Bilinear {
  int64_t offset;  // Of the top-left corner.
  float wx, wy;
  bool in_x1, in_y1;
  float du_ok, dv_ok;  // 1 where the coordinate was not clipped (its derivative passes), else 0.
};
inline Bilinear BilinearAt(float u, float v, int64_t h, int64_t w) {
  const float umax = static_cast<float>(w - 1), vmax = static_cast<float>(h - 1);
  Bilinear b;
  b.du_ok = u > 0 && u < umax ? 1.0f : 0.0f;
  b.dv_ok = v > 0 && v < vmax ? 1.0f : 0.0f;
  u = std::min(std::max(u, 0.0f), umax);
  v = std::min(std::max(v, 0.0f), vmax);
  const int64_t x0 = static_cast<int64_t>(u), y0 = static_cast<int64_t>(v);  // floor: both >= 0.
  b.offset = y0 * w + x0;
  b.wx = u - static_cast<float>(x0);
  b.wy = v - static_cast<float>(y0);
  b.in_x1 = x0 + 1 < w;
  b.in_y1 = y0 + 1 < h;
  return b;
}
struct Corners4 {
  float i00, i01, i10, i11;
};
inline Corners4 CornersAt(const float* img, const Bilinear& b, int64_t w) {
  const float* p = img + b.offset;
  return {p[0], b.in_x1 ? p[1] : 0.0f, b.in_y1 ? p[w] : 0.0f, b.in_x1 && b.in_y1 ? p[w + 1] : 0.0f};
}
inline float Interpolate(const Corners4& q, const Bilinear& b) {
  return (q.i00 * (1 - b.wx) + q.i01 * b.wx) * (1 - b.wy) + (q.i10 * (1 - b.wx) + q.i11 * b.wx) * b.wy;
}

class FusedWarp : public torch::autograd::Function<FusedWarp> {
 public:
  // sources [K*B, C, H, W] (grouped by k), depth [B, 1, H, W], intrinsics [B, 3, 3],
  // transforms [K*B, 4, 4] (source_from_target), gain and bias [K*B]: -> [K*B, C, H, W].
  static at::Tensor forward(torch::autograd::AutogradContext* ctx, const at::Tensor& sources,
                            const at::Tensor& depth, const at::Tensor& intrinsics, const at::Tensor& transforms,
                            const at::Tensor& gain, const at::Tensor& bias) {
    RECORD_FUNCTION("d3vo::FusedWarp::forward", std::vector<c10::IValue>());
    const at::Tensor src = sources.contiguous(), dep = depth.contiguous(), kk = intrinsics.contiguous(),
                     tr = transforms.contiguous(), ga = gain.contiguous(), bi = bias.contiguous();
    const int64_t n = src.size(0), c = src.size(1), h = src.size(2), w = src.size(3), b = dep.size(0);
    const int64_t sources_per_target = n / b;
    at::Tensor out = at::empty_like(src);
    const float *ps = src.data_ptr<float>(), *pd = dep.data_ptr<float>(), *pk = kk.data_ptr<float>(),
                *pt = tr.data_ptr<float>(), *pa = ga.data_ptr<float>(), *pb = bi.data_ptr<float>();
    float* po = out.data_ptr<float>();
    const int64_t plane = h * w;
    at::parallel_for(0, b * h, 1, [&](int64_t begin, int64_t end) {
      RowProjection row_projection(w);
      for (int64_t row = begin; row < end; ++row) {
        const int64_t target = row / h, i = row % h;
        const PinholeK k = ReadIntrinsics(pk + 9 * target);
        for (int64_t s = 0; s < sources_per_target; ++s) {
          const int64_t sample = s * b + target;
          ProjectRow(k, pt + 16 * sample, pd + target * plane + i * w, i, w, row_projection);
          const float gain_s = pa[sample], bias_s = pb[sample];
          for (int64_t j = 0; j < w; ++j) {
            const float u = row_projection.u[j], v = row_projection.v[j];
            float* o = po + sample * c * plane + i * w + j;
            if (!(std::isfinite(u) && std::isfinite(v))) {
              for (int64_t ch = 0; ch < c; ++ch) o[ch * plane] = NAN;
              continue;
            }
            const Bilinear bl = BilinearAt(u, v, h, w);
            for (int64_t ch = 0; ch < c; ++ch) {
              const Corners4 q = CornersAt(ps + (sample * c + ch) * plane, bl, w);
              const float value = Interpolate(q, bl);
              o[ch * plane] = gain_s * value + bias_s;
            }
          }
        }
      }
    });
    ctx->save_for_backward({src, dep, kk, tr, ga});
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const at::Tensor &src = saved[0], &dep = saved[1], &kk = saved[2], &tr = saved[3], &ga = saved[4];
    const at::Tensor grad = grad_outputs[0].contiguous();
    const int64_t n = src.size(0), c = src.size(1), h = src.size(2), w = src.size(3), b = dep.size(0);
    const int64_t sources_per_target = n / b;
    at::Tensor grad_depth = at::empty_like(dep);
    // Per image row and source: d/d(transform 3x4), d/da, d/db, summed per sample afterwards in a
    // fixed order (the result does not depend on the thread count).
    constexpr int kParts = 14;
    at::Tensor partial = at::zeros({b * h, sources_per_target, kParts}, dep.options().dtype(at::kDouble));
    const float *ps = src.data_ptr<float>(), *pd = dep.data_ptr<float>(), *pk = kk.data_ptr<float>(),
                *pt = tr.data_ptr<float>(), *pa = ga.data_ptr<float>(), *pg = grad.data_ptr<float>();
    float* pgd = grad_depth.data_ptr<float>();
    double* pp = partial.data_ptr<double>();
    const int64_t plane = h * w;
    at::parallel_for(0, b * h, 1, [&](int64_t begin, int64_t end) {
      RowProjection rp(w);
      std::vector<float> grad_u(static_cast<size_t>(w)), grad_v(static_cast<size_t>(w));
      for (int64_t row = begin; row < end; ++row) {
        const int64_t target = row / h, i = row % h;
        const PinholeK k = ReadIntrinsics(pk + 9 * target);
        const float* __restrict depth = pd + target * plane + i * w;
        float* __restrict gd = pgd + target * plane + i * w;
        std::fill(gd, gd + w, 0.0f);
        const float ry = (static_cast<float>(i) - k.cy) / k.fy, ifx = 1.0f / k.fx;
        for (int64_t s = 0; s < sources_per_target; ++s) {
          const int64_t sample = s * b + target;
          const float* t = pt + 16 * sample;
          ProjectRow(k, t, depth, i, w, rp);
          const float gain_s = pa[sample];
          // The image part (gathers): d/du, d/dv per pixel, d/da, d/db summed.
          double g_gain = 0, g_bias = 0;
          for (int64_t j = 0; j < w; ++j) {
            const float u = rp.u[j], v = rp.v[j];
            grad_u[j] = grad_v[j] = 0;
            if (!(std::isfinite(u) && std::isfinite(v))) continue;
            const Bilinear bl = BilinearAt(u, v, h, w);
            float gu = 0, gv = 0;
            for (int64_t ch = 0; ch < c; ++ch) {
              const Corners4 q = CornersAt(ps + (sample * c + ch) * plane, bl, w);
              const float value = Interpolate(q, bl);
              const float g = pg[(sample * c + ch) * plane + i * w + j];
              g_gain += static_cast<double>(g * value);
              g_bias += static_cast<double>(g);
              const float gs = g * gain_s;
              gu += gs * ((q.i01 - q.i00) * (1 - bl.wy) + (q.i11 - q.i10) * bl.wy);
              gv += gs * ((q.i10 - q.i00) * (1 - bl.wx) + (q.i11 - q.i01) * bl.wx);
            }
            grad_u[j] = gu * bl.du_ok;
            grad_v[j] = gv * bl.dv_ok;
          }
          // The geometric part (vectorized): u = (fx p0 + s p1) / z + cx, v = fy p1 / z + cy,
          // p = R x + t, x = depth * ray.
          float s00 = 0, s01 = 0, s02 = 0, s03 = 0, s10 = 0, s11 = 0, s12 = 0, s13 = 0, s20 = 0, s21 = 0, s22 = 0,
                s23 = 0;
          const float* __restrict gu_row = grad_u.data();
          const float* __restrict gv_row = grad_v.data();
          const float* __restrict px = rp.px.data();
          const float* __restrict py = rp.py.data();
          const float* __restrict iz = rp.iz.data();
          const float* __restrict unclamped = rp.unclamped.data();
#pragma omp simd reduction(+ : s00, s01, s02, s03, s10, s11, s12, s13, s20, s21, s22, s23)
          for (int64_t j = 0; j < w; ++j) {
            const float gu = gu_row[j], gv = gv_row[j], inv = iz[j];
            const float gp0 = gu * k.fx * inv, gp1 = (gu * k.s + gv * k.fy) * inv;
            const float gp2 = -unclamped[j] * (gu * (k.fx * px[j] + k.s * py[j]) + gv * k.fy * py[j]) * inv * inv;
            const float rx = (static_cast<float>(j) - k.cx - k.s * ry) * ifx;
            const float d = depth[j];
            const float x0 = d * rx, x1 = d * ry, x2 = d;
            s00 += gp0 * x0, s01 += gp0 * x1, s02 += gp0 * x2, s03 += gp0;
            s10 += gp1 * x0, s11 += gp1 * x1, s12 += gp1 * x2, s13 += gp1;
            s20 += gp2 * x0, s21 += gp2 * x1, s22 += gp2 * x2, s23 += gp2;
            gd[j] += gp0 * (t[0] * rx + t[1] * ry + t[2]) + gp1 * (t[4] * rx + t[5] * ry + t[6]) +
                     gp2 * (t[8] * rx + t[9] * ry + t[10]);
          }
          double* part = pp + (row * sources_per_target + s) * kParts;
          const float sums[12] = {s00, s01, s02, s03, s10, s11, s12, s13, s20, s21, s22, s23};
          std::copy(sums, sums + 12, part);
          part[12] = g_gain;
          part[13] = g_bias;
        }
      }
    });
    // [B*H, K, 14] -> [K*B, 14]: rows of one target image summed in order.
    const at::Tensor per_sample =
        partial.view({b, h, sources_per_target, kParts}).sum(1).permute({1, 0, 2}).reshape({n, kParts}).to(at::kFloat);
    at::Tensor grad_transform = at::zeros({n, 4, 4}, dep.options());
    grad_transform.narrow(1, 0, 3).copy_(per_sample.narrow(1, 0, 12).view({n, 3, 4}));
    return {at::Tensor(), grad_depth, at::Tensor(), grad_transform, per_sample.select(1, 12).contiguous(),
            per_sample.select(1, 13).contiguous()};
  }
};

}  // namespace

at::Tensor WarpSources(const at::Tensor& sources, const at::Tensor& depth, const at::Tensor& intrinsics,
                       const at::Tensor& source_from_target, const at::Tensor& gain, const at::Tensor& bias) {
  const int64_t b = depth.size(0), k = sources.size(0) / b;
  D3VO_CHECK(sources.size(0) == k * b && source_from_target.size(0) == k * b, "WarpSources: " << sources.size(0)
                                                                                   << " sources for " << b << " targets");
  const bool fused = sources.device().is_cpu() && sources.scalar_type() == at::kFloat &&
                     depth.scalar_type() == at::kFloat && source_from_target.scalar_type() == at::kFloat;
  if (fused) {
    return FusedWarp::apply(sources, depth, intrinsics.to(at::kFloat), source_from_target, gain.reshape({k * b}),
                            bias.reshape({k * b}));
  }
  // CUDA and double: the tensor-operation version.
  const int64_t c = sources.size(1), h = sources.size(2), w = sources.size(3);
  const at::Tensor warped = WarpSource(sources, depth.repeat({k, 1, 1, 1}), intrinsics.repeat({k, 1, 1}),
                                       source_from_target);
  return warped * gain.reshape({k * b, 1, 1, 1}).expand({k * b, c, h, w}) + bias.reshape({k * b, 1, 1, 1});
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

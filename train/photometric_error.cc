#include "train/photometric_error.h"

#include <ATen/Parallel.h>
#include <ATen/record_function.h>
#include <torch/csrc/autograd/custom_function.h>

#include <algorithm>
#include <cmath>

#include "common/error.h"

namespace d3vo {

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

}  // namespace d3vo

#include "train/warp.h"

#include <ATen/Parallel.h>
#include <ATen/record_function.h>
#include <torch/csrc/autograd/custom_function.h>

#include <algorithm>
#include <cmath>

#include "common/error.h"

namespace d3vo {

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

}  // namespace d3vo

// The photometric residual of DSO with affine brightness, its analytic Jacobians, and the
// robust weights. Derivation: docs/photometric_residual.md.
//
// A point hosted in frame h at pixel u (pyramid level l) with inverse depth d is seen in frame t at
//   p_t = pi(K (R_th K^-1 [u; 1] / d + t_th)).
// For each pixel u + delta of the 8-pixel pattern (all with the point's inverse depth):
//   r = I_t(p_t) - (e^a I_h(u + delta) + b),
// with (a, b) the affine brightness of t relative to h (I_t ~ e^a I_h + b). With absolute per-frame
// parameters (a_k, b_k) of DSO's model (I_t - b_t) = e^(a_t - a_h) (I_h - b_h), the relative ones are
// a = a_t - a_h and b = b_t - e^a b_h.
#pragma once

#include <array>
#include <cmath>
#include <string>

#include "common/camera.h"
#include "common/config.h"
#include "vo/frame.h"

namespace d3vo {

// The photometric residual's model, one value per quantity for the tracker, the window and the
// immature points' epipolar search alike (VoOptions::photometric; the VO copies it into their
// options: ShareModel in vo/options.h).
struct PhotometricOptions {
  double residual_sigma = 8.0;    // Image noise sigma_I the residuals are divided by (grey levels).
  double huber = 9.0;             // Huber threshold, grey levels.
  double gradient_weight = 50.0;  // c of the gradient weight c^2 / (c^2 + |grad I|^2); 0: off.
  // > 0: D3VO's Du: points with the predictor's uncertainty Sigma weighted alpha^2 / (alpha^2 +
  // Sigma^2) (alpha in Sigma's units): in the window in place of the gradient weight (the paper's
  // Eq. 11), in tracking with it or in its place (vo.tracker.uncertainty_with_gradient_weight); 0: off.
  double uncertainty_alpha = 0.0;

  template <class V>
  void VisitFields(V& v) {
    v("residual_sigma", residual_sigma);
    v("huber", huber);
    v("gradient_weight", gradient_weight);
    v("uncertainty_alpha", uncertainty_alpha);
  }
  void Check(const std::string& prefix) const;
};

// DSO's residual pattern: 8 pixels in a diamond of radius 2 (pixel offsets).
constexpr int kPatternSize = 8;
constexpr std::array<std::array<int, 2>, kPatternSize> kPattern = {
    {{0, -2}, {-1, -1}, {1, -1}, {-2, 0}, {0, 0}, {2, 0}, {-1, 1}, {0, 2}}};
constexpr int kPatternRadius = 2;

// Relative affine brightness: I_target ~ e^a I_host + b.
struct AffineBrightness {
  double a = 0.0, b = 0.0;
  double scale = 0.0;  // e^a when cached by the caller (0: computed from a).
  // The relative parameters between frames with absolute parameters (a_h, b_h) and (a_t, b_t).
  static AffineBrightness Relative(double a_host, double b_host, double a_target, double b_target);
  AffineBrightness WithScale() const { return {a, b, std::exp(a)}; }
};

// Huber IRLS weight: 1 inside [-k, k], k / |r| outside.
inline double HuberWeight(double r, double k) {
  const double abs_r = r < 0 ? -r : r;
  return abs_r <= k ? 1.0 : k / abs_r;
}
// Huber cost: r^2 / 2 inside, k (|r| - k / 2) outside.
inline double HuberCost(double r, double k) {
  const double abs_r = r < 0 ? -r : r;
  return abs_r <= k ? 0.5 * r * r : k * (abs_r - 0.5 * k);
}
// DSO's gradient-dependent weight: c^2 / (c^2 + |grad I|^2); down-weights pixels on strong edges,
// where small geometric errors cause large photometric ones.
inline double GradientWeight(double gx, double gy, double c) { return c * c / (c * c + gx * gx + gy * gy); }
// D3VO's deep-uncertainty weight alpha^2 / (alpha^2 + Sigma^2) (paper Eq. 11), Sigma the
// predictor's photometric uncertainty at the pixel: replaces the gradient weight where it is known.
inline double UncertaintyWeight(double sigma, double alpha) { return alpha * alpha / (alpha * alpha + sigma * sigma); }

// h += w j j^T on the upper triangle of h (column-major: each column's upper part is contiguous,
// so the inner loop vectorizes); the hot loop of bundle adjustment, where Eigen's rankUpdate
// costs a call per residual (tracking accumulates four residuals at a time, vo/coarse_tracker.cc).
template <int N>
inline void AddOuterProductUpper(Eigen::Matrix<double, N, N>* h, const Eigen::Matrix<double, N, 1>& j, double w) {
  double* data = h->data();
  for (int c = 0; c < N; ++c) {
    const double wc = w * j(c);
    for (int r = 0; r <= c; ++r) data[c * N + r] += wc * j(r);
  }
}

struct PixelResidual {
  double r = 0.0;                      // Residual in grey levels.
  Eigen::Matrix<double, 1, 6> d_xi;    // dr / d xi, left perturbation of target_from_host, [v; w].
  double d_a = 0.0, d_b = 0.0;         // dr / da, dr / db.
  double d_idepth = 0.0;               // dr / d (inverse depth).
  Vec2 target_uv = Vec2::Zero();       // Where the pixel landed.
  float target_gx = 0, target_gy = 0;  // Target gradient there.
};

// Evaluates one pattern pixel. `ray` = K^-1 [u + delta; 1] in the host (z = 1); `host_intensity`
// = I_h(u + delta). Returns false (residual unusable) when the point is behind the target camera
// or lands outside [border, size - 1 - border]. Jacobians only when `jacobians`.
inline bool EvaluatePixelResidual(const PinholeCamera& camera, const GradientImage& target, const Mat3& r_th,
                                  const Vec3& t_th, const Vec3& ray, double idepth, double host_intensity,
                                  const AffineBrightness& affine, bool jacobians, PixelResidual* out,
                                  double border = 1.0) {
  // Y = R ray + d t is the target point scaled by d (projection is scale invariant); X = Y / d.
  const Vec3 y = r_th * ray + idepth * t_th;
  if (!(y.z() > 1e-9)) return false;  // Behind the target camera.
  const double inv_z = 1.0 / y.z();
  const double u = camera.fx() * y.x() * inv_z + camera.cx();
  const double v = camera.fy() * y.y() * inv_z + camera.cy();
  if (!(u >= border && v >= border && u <= target.width() - 1.0 - border && v <= target.height() - 1.0 - border)) {
    return false;
  }
  Vec3f sample;
  if (!SampleIntensityAndGradient(target, u, v, &sample)) return false;
  const double scale = affine.scale > 0 ? affine.scale : std::exp(affine.a);
  out->r = sample[0] - (scale * host_intensity + affine.b);
  out->target_uv = Vec2(u, v);
  out->target_gx = sample[1];
  out->target_gy = sample[2];
  if (!jacobians) return true;
  // dr/dp = grad I_t; dp/dY = [fx/z 0 -fx x/z^2; 0 fy/z -fy y/z^2] (same form for X = Y / d, with
  // the inverse depth folded in where X is needed).
  const double gx = sample[1], gy = sample[2];
  const double du_dy0 = camera.fx() * inv_z, du_dy2 = -camera.fx() * y.x() * inv_z * inv_z;
  const double dv_dy1 = camera.fy() * inv_z, dv_dy2 = -camera.fy() * y.y() * inv_z * inv_z;
  // dr/dY.
  const Vec3 dr_dy(gx * du_dy0, gy * dv_dy1, gx * du_dy2 + gy * dv_dy2);
  out->d_idepth = dr_dy.dot(t_th);
  // X = Y / d; dX/dxi = [I, -[X]x]; dr/dX = d * dr/dY, so the rotational part -dr/dX [X]x =
  // (X x dr/dX)^T = (Y x dr/dY)^T needs no division (points at infinity, d = 0, are fine).
  out->d_xi.head<3>() = (idepth * dr_dy).transpose();
  out->d_xi.tail<3>() = y.cross(dr_dy).transpose();
  out->d_a = -scale * host_intensity;
  out->d_b = -1.0;
  return true;
}

// Chain rule from the relative residual to the absolute parameters of host h and target t
// (left increments of cam_from_world, then a, b): with T_th = T_t T_h^-1,
//   dr/dxi_t = dr/dxi_th,  dr/dxi_h = -dr/dxi_th Ad(T_th),
//   dr/da_t = -e^a (I_h - b_h), dr/da_h = e^a (I_h - b_h), dr/db_t = -1, dr/db_h = e^a,
// where a = a_t - a_h (DSO's model (I_t - b_t) = e^(a_t - a_h) (I_h - b_h)).
void AbsoluteJacobians(const PixelResidual& residual, const Mat6& adjoint_th, double a_relative, double host_intensity,
                       double host_b, Eigen::Matrix<double, 1, 8>* j_host, Eigen::Matrix<double, 1, 8>* j_target);

// The maps from absolute host / target parameters to the relative ones of a pair:
// d(xi_th, a, b) = M_host d(xi_h, a_h, b_h) + M_target d(xi_t, a_t, b_t), so that
// J_host = J_rel M_host and J_target = J_rel M_target (J_rel = [dr/dxi_th, dr/da, dr/db]).
void RelativeParameterMaps(const Mat6& adjoint_th, double a_relative, double host_b,
                           Eigen::Matrix<double, 8, 8>* m_host, Eigen::Matrix<double, 8, 8>* m_target);

}  // namespace d3vo

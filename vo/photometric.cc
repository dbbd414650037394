#include "vo/photometric.h"

#include <cmath>

namespace d3vo {

AffineBrightness AffineBrightness::Relative(double a_host, double b_host, double a_target, double b_target) {
  AffineBrightness rel;
  rel.a = a_target - a_host;
  rel.b = b_target - std::exp(rel.a) * b_host;
  return rel;
}

bool EvaluatePixelResidual(const PinholeCamera& camera, const GradientImage& target, const Mat3& r_th, const Vec3& t_th,
                           const Vec3& ray, double idepth, double host_intensity, const AffineBrightness& affine,
                           bool jacobians, PixelResidual* out, double border) {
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
  const double scale = std::exp(affine.a);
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

void AbsoluteJacobians(const PixelResidual& residual, const Mat6& adjoint_th, double a_relative, double host_intensity,
                       double host_b, Eigen::Matrix<double, 1, 8>* j_host, Eigen::Matrix<double, 1, 8>* j_target) {
  const double scale = std::exp(a_relative);
  j_target->head<6>() = residual.d_xi;
  (*j_target)(6) = -scale * (host_intensity - host_b);
  (*j_target)(7) = -1.0;
  j_host->head<6>() = -residual.d_xi * adjoint_th;
  (*j_host)(6) = scale * (host_intensity - host_b);
  (*j_host)(7) = scale;
}

void RelativeParameterMaps(const Mat6& adjoint_th, double a_relative, double host_b,
                           Eigen::Matrix<double, 8, 8>* m_host, Eigen::Matrix<double, 8, 8>* m_target) {
  const double scale = std::exp(a_relative);
  m_host->setZero();
  m_target->setZero();
  m_host->topLeftCorner<6, 6>() = -adjoint_th;
  m_target->topLeftCorner<6, 6>().setIdentity();
  // a = a_t - a_h, b = b_t - e^a b_h.
  (*m_host)(6, 6) = -1.0;
  (*m_host)(7, 6) = scale * host_b;
  (*m_host)(7, 7) = -scale;
  (*m_target)(6, 6) = 1.0;
  (*m_target)(7, 6) = -scale * host_b;
  (*m_target)(7, 7) = 1.0;
}

}  // namespace d3vo

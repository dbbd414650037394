#include "vo/photometric.h"

#include <cmath>

namespace d3vo {

void PhotometricOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "residual_sigma", residual_sigma, 0.01, 255.0);
  CheckRange(prefix, "huber", huber, 0.1, 255.0);
  CheckRange(prefix, "gradient_weight", gradient_weight, 0.0, 1e4);
  CheckRange(prefix, "uncertainty_alpha", uncertainty_alpha, 0.0, 1e6);
}

AffineBrightness AffineBrightness::Relative(double a_host, double b_host, double a_target, double b_target) {
  AffineBrightness rel;
  rel.a = a_target - a_host;
  rel.b = b_target - std::exp(rel.a) * b_host;
  return rel;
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

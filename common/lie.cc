#include "common/lie.h"

#include <algorithm>
#include <cmath>

#include "common/error.h"

namespace d3vo {
namespace {

constexpr double kSmallAngle = 1e-6;

// Sum_{k>=0} ad^k / (k+1)!  — the left Jacobian of any matrix Lie group, from its ad matrix.
// ad^k grows only polynomially in the translation part (the translation blocks are nilpotent), so
// the series is accurate for any translation and rotation angles up to pi.
template <int N>
Eigen::Matrix<double, N, N> JacobianSeries(const Eigen::Matrix<double, N, N>& ad) {
  using Mat = Eigen::Matrix<double, N, N>;
  Mat result = Mat::Identity();
  Mat term = Mat::Identity();
  for (int k = 1; k < 80; ++k) {
    term = term * ad / static_cast<double>(k + 1);
    result += term;
    if (term.template lpNorm<Eigen::Infinity>() < 1e-18 * result.template lpNorm<Eigen::Infinity>()) break;
  }
  return result;
}

// The matrix W(w, sigma) = integral_0^1 exp(sigma t) exp(t hat(w)) dt = a0 I + a1 hat(w) + a2 hat(w)^2,
// which maps the Sim(3) tangent translation to the group translation.
Mat3 Sim3W(const Vec3& w, double sigma) {
  const double theta = w.norm();
  const double e = std::exp(sigma);
  const double a0 = std::abs(sigma) < 1e-12 ? 1.0 + sigma / 2 : std::expm1(sigma) / sigma;
  double a1;
  double a2;
  if (theta < 1e-5) {
    // The hat(w) terms are tiny; limits theta -> 0 of the general expressions.
    if (std::abs(sigma) < 1e-3) {
      a1 = 0.5 + sigma / 3 + sigma * sigma / 8;
      a2 = 1.0 / 6 + sigma / 8;
    } else {
      a1 = ((sigma - 1) * e + 1) / (sigma * sigma);
      a2 = ((sigma * sigma - 2 * sigma + 2) * e - 2) / (2 * sigma * sigma * sigma);
    }
  } else {
    const double s = std::sin(theta);
    const double c = std::cos(theta);
    const double d = sigma * sigma + theta * theta;
    const double int_sin = (e * (sigma * s - theta * c) + theta) / d;  // integral e^{st} sin(theta t)
    const double int_cos = (e * (sigma * c + theta * s) - sigma) / d;  // integral e^{st} cos(theta t)
    a1 = int_sin / theta;
    a2 = (a0 - int_cos) / (theta * theta);
  }
  const Mat3 W = Hat(w);
  return a0 * Mat3::Identity() + a1 * W + a2 * W * W;
}

}  // namespace

Mat3 Hat(const Vec3& w) {
  Mat3 m;
  m << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  return m;
}

Vec3 Vee(const Mat3& m) { return Vec3(m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)) / 2; }

// ---------------------------------------------------------------- SO3

SO3::SO3(const Quat& q) : q_(q.normalized()) {}

SO3 SO3::FromMatrix(const Mat3& m) {
  const double orthogonality = (m.transpose() * m - Mat3::Identity()).norm();
  D3VO_CHECK_AS(DataError, m.allFinite() && orthogonality < 1e-3 && m.determinant() > 0,
                "matrix is not a rotation (|R^T R - I| = " << orthogonality << ", det = " << m.determinant()
                                                           << "), expected an orthonormal matrix with det +1");
  return SO3(Quat(m));
}

SO3 SO3::Exp(const Vec3& w) {
  const double theta = w.norm();
  const double half = theta / 2;
  // sin(theta/2)/theta, with its Taylor expansion near 0.
  const double k = theta < kSmallAngle ? 0.5 - theta * theta / 48 : std::sin(half) / theta;
  return SO3(Quat(std::cos(half), k * w.x(), k * w.y(), k * w.z()));
}

Vec3 SO3::Log() const {
  Quat q = q_;
  if (q.w() < 0) q.coeffs() = -q.coeffs();  // Same rotation, angle in [0, pi].
  const Vec3 v = q.vec();
  const double sin_half = v.norm();
  const double theta = 2 * std::atan2(sin_half, q.w());
  // theta / sin(theta/2), with its Taylor expansion near 0.
  const double k =
      sin_half < kSmallAngle ? 2.0 / q.w() * (1 - sin_half * sin_half / (3 * q.w() * q.w())) : theta / sin_half;
  return k * v;
}

Mat3 SO3::LeftJacobian(const Vec3& w) {
  const double theta = w.norm();
  const Mat3 W = Hat(w);
  double a;
  double b;
  if (theta < 1e-4) {
    a = 0.5 - theta * theta / 24;
    b = 1.0 / 6 - theta * theta / 120;
  } else {
    a = (1 - std::cos(theta)) / (theta * theta);
    b = (theta - std::sin(theta)) / (theta * theta * theta);
  }
  return Mat3::Identity() + a * W + b * W * W;
}

Mat3 SO3::LeftJacobianInverse(const Vec3& w) {
  const double theta = w.norm();
  const Mat3 W = Hat(w);
  const double b = theta < 1e-4 ? 1.0 / 12 + theta * theta / 720
                                : 1 / (theta * theta) - (1 + std::cos(theta)) / (2 * theta * std::sin(theta));
  return Mat3::Identity() - 0.5 * W + b * W * W;
}

// ---------------------------------------------------------------- SE3

SE3 SE3::FromMatrix(const Mat34& m) { return SE3(SO3::FromMatrix(m.leftCols<3>()), m.col(3)); }

SE3 SE3::Exp(const Vec6& xi) {
  const Vec3 v = xi.head<3>();
  const Vec3 w = xi.tail<3>();
  return SE3(SO3::Exp(w), SO3::LeftJacobian(w) * v);
}

Vec6 SE3::Log() const {
  const Vec3 w = rotation_.Log();
  Vec6 xi;
  xi << SO3::LeftJacobianInverse(w) * translation_, w;
  return xi;
}

Mat4 SE3::matrix() const {
  Mat4 m = Mat4::Identity();
  m.topRows<3>() = matrix3x4();
  return m;
}

Mat34 SE3::matrix3x4() const {
  Mat34 m;
  m << rotation_.matrix(), translation_;
  return m;
}

SE3 SE3::inverse() const {
  const SO3 r_inv = rotation_.inverse();
  return SE3(r_inv, -(r_inv * translation_));
}

SE3 SE3::operator*(const SE3& other) const {
  return SE3(rotation_ * other.rotation_, rotation_ * other.translation_ + translation_);
}

Mat6 SE3::Adjoint() const {
  const Mat3 R = rotation_.matrix();
  Mat6 adj = Mat6::Zero();
  adj.topLeftCorner<3, 3>() = R;
  adj.topRightCorner<3, 3>() = Hat(translation_) * R;
  adj.bottomRightCorner<3, 3>() = R;
  return adj;
}

Mat6 SE3::ad(const Vec6& xi) {
  Mat6 m = Mat6::Zero();
  const Mat3 W = Hat(xi.tail<3>());
  m.topLeftCorner<3, 3>() = W;
  m.topRightCorner<3, 3>() = Hat(xi.head<3>());
  m.bottomRightCorner<3, 3>() = W;
  return m;
}

Mat6 SE3::LeftJacobian(const Vec6& xi) { return JacobianSeries<6>(ad(xi)); }

// ---------------------------------------------------------------- Sim3

Sim3::Sim3(double scale, const SO3& rotation, const Vec3& translation)
    : scale_(scale), rotation_(rotation), translation_(translation) {
  D3VO_CHECK_AS(DataError, scale > 0 && std::isfinite(scale), "Sim3 scale must be positive, got " << scale);
}

Sim3 Sim3::Exp(const Vec7& xi) {
  const Vec3 w = xi.segment<3>(3);
  const double sigma = xi(6);
  return Sim3(std::exp(sigma), SO3::Exp(w), Sim3W(w, sigma) * xi.head<3>());
}

Vec7 Sim3::Log() const {
  const Vec3 w = rotation_.Log();
  const double sigma = std::log(scale_);
  Vec7 xi;
  xi << Sim3W(w, sigma).lu().solve(translation_), w, sigma;
  return xi;
}

Mat4 Sim3::matrix() const {
  Mat4 m = Mat4::Identity();
  m.topLeftCorner<3, 3>() = scale_ * rotation_.matrix();
  m.topRightCorner<3, 1>() = translation_;
  return m;
}

Sim3 Sim3::inverse() const {
  const SO3 r_inv = rotation_.inverse();
  return Sim3(1 / scale_, r_inv, -(r_inv * translation_) / scale_);
}

Sim3 Sim3::operator*(const Sim3& other) const {
  return Sim3(scale_ * other.scale_, rotation_ * other.rotation_, (*this) * other.translation_);
}

SE3 Sim3::TransformPose(const SE3& world_from_cam) const {
  return SE3(rotation_ * world_from_cam.rotation(), (*this) * world_from_cam.translation());
}

Mat7 Sim3::Adjoint() const {
  const Mat3 R = rotation_.matrix();
  Mat7 adj = Mat7::Zero();
  adj.block<3, 3>(0, 0) = scale_ * R;
  adj.block<3, 3>(0, 3) = Hat(translation_) * R;
  adj.block<3, 1>(0, 6) = -translation_;
  adj.block<3, 3>(3, 3) = R;
  adj(6, 6) = 1;
  return adj;
}

Mat7 Sim3::ad(const Vec7& xi) {
  Mat7 m = Mat7::Zero();
  const Vec3 v = xi.head<3>();
  const Mat3 W = Hat(xi.segment<3>(3));
  m.block<3, 3>(0, 0) = W + xi(6) * Mat3::Identity();
  m.block<3, 3>(0, 3) = Hat(v);
  m.block<3, 1>(0, 6) = -v;
  m.block<3, 3>(3, 3) = W;
  return m;
}

Mat7 Sim3::LeftJacobian(const Vec7& xi) { return JacobianSeries<7>(ad(xi)); }

// ---------------------------------------------------------------- free functions

SO3 Interpolate(const SO3& a, const SO3& b, double alpha) { return a * SO3::Exp(alpha * (a.inverse() * b).Log()); }
SE3 Interpolate(const SE3& a, const SE3& b, double alpha) { return a * SE3::Exp(alpha * (a.inverse() * b).Log()); }
Sim3 Interpolate(const Sim3& a, const Sim3& b, double alpha) { return a * Sim3::Exp(alpha * (a.inverse() * b).Log()); }

SO3 RotationFromEuler(const Vec3& euler_xyz) {
  const Quat q = Eigen::AngleAxisd(euler_xyz.z(), Vec3::UnitZ()) * Eigen::AngleAxisd(euler_xyz.y(), Vec3::UnitY()) *
                 Eigen::AngleAxisd(euler_xyz.x(), Vec3::UnitX());
  return SO3(q);
}

Vec3 EulerFromRotation(const SO3& rotation) {
  const Mat3 R = rotation.matrix();
  // R = Rz Ry Rx: R(2,0) = -sin(ry), R(2,1) = cos(ry) sin(rx), R(2,2) = cos(ry) cos(rx),
  //               R(1,0) = sin(rz) cos(ry), R(0,0) = cos(rz) cos(ry).
  const double sy = std::clamp(-R(2, 0), -1.0, 1.0);
  const double ry = std::asin(sy);
  const double cy = std::sqrt(R(2, 1) * R(2, 1) + R(2, 2) * R(2, 2));
  if (cy < 1e-9) {
    // Gimbal lock: only rz - rx (or rz + rx) is defined; choose rx = 0.
    return Vec3(0, ry, std::atan2(-R(0, 1), R(1, 1)));
  }
  return Vec3(std::atan2(R(2, 1), R(2, 2)), ry, std::atan2(R(1, 0), R(0, 0)));
}

double RotationAngle(const SO3& rotation) { return rotation.Log().norm(); }

}  // namespace d3vo

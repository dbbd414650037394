// SO(3), SE(3) and Sim(3) on Eigen (double precision), with exp/log, adjoints and Jacobians.
//
// Conventions (see docs/lie_groups.md):
// - Tangent vectors put translation first: SE(3) xi = [v; w] (6), Sim(3) xi = [v; w; sigma] (7),
//   sigma = log(scale). The hat of xi acts on homogeneous points: T = exp(hat(xi)).
// - Poses are named by the frames they map: `world_from_cam * p_cam = p_world`, and
//   `c_from_a = c_from_b * b_from_a`.
// - Left Jacobian:  exp(xi + d) ~= exp(J_l(xi) d) * exp(xi);
//   right Jacobian: exp(xi + d) ~= exp(xi) * exp(J_r(xi) d), for small d.
// - Adjoint: T * exp(xi) * T^-1 = exp(Adjoint(T) * xi).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace d3vo {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Vec4 = Eigen::Vector4d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Vec7 = Eigen::Matrix<double, 7, 1>;
using Mat2 = Eigen::Matrix2d;
using Mat3 = Eigen::Matrix3d;
using Mat4 = Eigen::Matrix4d;
using Mat34 = Eigen::Matrix<double, 3, 4>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Mat7 = Eigen::Matrix<double, 7, 7>;
using Quat = Eigen::Quaterniond;

// Skew-symmetric matrix: Hat(a) * b == a.cross(b).
Mat3 Hat(const Vec3& w);
// Inverse of Hat (reads the skew part of m).
Vec3 Vee(const Mat3& m);

class SO3 {
 public:
  SO3() : q_(Quat::Identity()) {}
  // Normalizes q.
  explicit SO3(const Quat& q);
  // Projects a near-rotation matrix onto SO(3) (through a quaternion). Throws DataError when
  // `m` is far from a rotation (|m^T m - I| > 1e-3 or det < 0).
  static SO3 FromMatrix(const Mat3& m);

  // Rodrigues: exp of the axis-angle vector w (angle = |w|).
  static SO3 Exp(const Vec3& w);
  // Axis-angle vector with angle in [0, pi].
  Vec3 Log() const;

  Mat3 matrix() const { return q_.toRotationMatrix(); }
  const Quat& quaternion() const { return q_; }
  SO3 inverse() const { return SO3(q_.conjugate(), true); }
  SO3 operator*(const SO3& other) const { return SO3(q_ * other.q_); }
  Vec3 operator*(const Vec3& p) const { return q_ * p; }
  Mat3 Adjoint() const { return matrix(); }

  static Mat3 LeftJacobian(const Vec3& w);
  static Mat3 RightJacobian(const Vec3& w) { return LeftJacobian(-w); }
  static Mat3 LeftJacobianInverse(const Vec3& w);
  static Mat3 RightJacobianInverse(const Vec3& w) { return LeftJacobianInverse(-w); }

 private:
  SO3(const Quat& q, bool /*already_normalized*/) : q_(q) {}
  Quat q_;
};

class SE3 {
 public:
  SE3() : translation_(Vec3::Zero()) {}
  SE3(const SO3& rotation, const Vec3& translation) : rotation_(rotation), translation_(translation) {}
  // From a 3x4 [R|t] or 4x4 matrix; the rotation is re-orthonormalized (see SO3::FromMatrix).
  static SE3 FromMatrix(const Mat34& m);
  static SE3 FromMatrix(const Mat4& m) { return FromMatrix(Mat34(m.topRows<3>())); }

  static SE3 Exp(const Vec6& xi);
  Vec6 Log() const;

  const SO3& rotation() const { return rotation_; }
  const Vec3& translation() const { return translation_; }
  SO3& rotation() { return rotation_; }
  Vec3& translation() { return translation_; }
  Mat4 matrix() const;
  Mat34 matrix3x4() const;

  SE3 inverse() const;
  SE3 operator*(const SE3& other) const;
  Vec3 operator*(const Vec3& p) const { return rotation_ * p + translation_; }

  Mat6 Adjoint() const;
  // Lie bracket matrix: ad(a) * b = vee([hat(a), hat(b)]).
  static Mat6 ad(const Vec6& xi);
  static Mat6 LeftJacobian(const Vec6& xi);
  static Mat6 RightJacobian(const Vec6& xi) { return LeftJacobian(-xi); }

 private:
  SO3 rotation_;
  Vec3 translation_;
};

class Sim3 {
 public:
  Sim3() : translation_(Vec3::Zero()) {}
  // p -> scale * R p + t. Throws DataError when scale <= 0.
  Sim3(double scale, const SO3& rotation, const Vec3& translation);
  explicit Sim3(const SE3& pose) : Sim3(1.0, pose.rotation(), pose.translation()) {}

  static Sim3 Exp(const Vec7& xi);
  Vec7 Log() const;

  double scale() const { return scale_; }
  const SO3& rotation() const { return rotation_; }
  const Vec3& translation() const { return translation_; }
  Mat4 matrix() const;

  Sim3 inverse() const;
  Sim3 operator*(const Sim3& other) const;
  Vec3 operator*(const Vec3& p) const { return scale_ * (rotation_ * p) + translation_; }
  // Applies the similarity to a pose: rotation composed, translation transformed, so that the
  // camera centre moves with the points (used to align trajectories).
  SE3 TransformPose(const SE3& world_from_cam) const;

  Mat7 Adjoint() const;
  static Mat7 ad(const Vec7& xi);
  static Mat7 LeftJacobian(const Vec7& xi);
  static Mat7 RightJacobian(const Vec7& xi) { return LeftJacobian(-xi); }

 private:
  double scale_ = 1.0;
  SO3 rotation_;
  Vec3 translation_;
};

// Geodesic interpolation a * exp(alpha * log(a^-1 b)); alpha in [0, 1] gives a..b.
SO3 Interpolate(const SO3& a, const SO3& b, double alpha);
SE3 Interpolate(const SE3& a, const SE3& b, double alpha);
Sim3 Interpolate(const Sim3& a, const Sim3& b, double alpha);

// Euler angles (rx, ry, rz) in radians with R = Rz(rz) * Ry(ry) * Rx(rx) (roll about x first,
// then pitch about y, then yaw about z, all in the fixed frame).
SO3 RotationFromEuler(const Vec3& euler_xyz);
// Inverse of RotationFromEuler; ry in [-pi/2, pi/2]. At the singularity (|ry| = pi/2) rx is 0.
Vec3 EulerFromRotation(const SO3& rotation);

// Rotation angle of R in radians, in [0, pi].
double RotationAngle(const SO3& rotation);

}  // namespace d3vo

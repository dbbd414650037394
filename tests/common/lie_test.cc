#include "common/lie.h"

#include <gtest/gtest.h>

#include <cmath>

#include "common/error.h"
#include "tests/test_util.h"

namespace d3vo {
namespace {

template <int N>
Eigen::Matrix<double, N, 1> RandomVector(std::mt19937_64& rng, double scale) {
  std::uniform_real_distribution<double> u(-scale, scale);
  Eigen::Matrix<double, N, 1> v;
  for (int i = 0; i < N; ++i) v(i) = u(rng);
  return v;
}

Vec6 RandomTwist(std::mt19937_64& rng) {
  Vec6 xi;
  xi << RandomVector<3>(rng, 5.0), RandomVector<3>(rng, 1.5);
  return xi;
}

Vec7 RandomSim3Tangent(std::mt19937_64& rng) {
  Vec7 xi;
  xi << RandomVector<3>(rng, 5.0), RandomVector<3>(rng, 1.5), RandomVector<1>(rng, 1.0);
  return xi;
}

TEST(SO3, ExpMatchesRodrigues) {
  const Vec3 axis = Vec3(1, 2, -0.5).normalized();
  const double angle = 0.7;
  const Mat3 expected = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
  EXPECT_MATRIX_NEAR(SO3::Exp(angle * axis).matrix(), expected, 1e-14);
}

TEST(SO3, ExpLogRoundTripIncludingSmallAndNearPiAngles) {
  std::mt19937_64 rng = testing::SeededRng();
  for (double angle : {0.0, 1e-12, 1e-7, 1e-3, 0.5, 2.0, 3.0, M_PI - 1e-6}) {
    for (int trial = 0; trial < 10; ++trial) {
      const Vec3 w = angle * RandomVector<3>(rng, 1.0).normalized();
      const SO3 r = SO3::Exp(w);
      EXPECT_MATRIX_NEAR(r.Log(), w, 1e-9 + 1e-9 * angle) << "angle " << angle;
      EXPECT_MATRIX_NEAR(SO3::Exp(r.Log()).matrix(), r.matrix(), 1e-12);
    }
  }
}

TEST(SO3, FromMatrixRejectsNonRotations) {
  EXPECT_THROW_WITH(SO3::FromMatrix(2 * Mat3::Identity()), DataError, "not a rotation");
  Mat3 reflection = Mat3::Identity();
  reflection(2, 2) = -1;
  EXPECT_THROW_WITH(SO3::FromMatrix(reflection), DataError, "det");
}

TEST(SO3, JacobiansMatchFiniteDifferences) {
  std::mt19937_64 rng = testing::SeededRng();
  const double h = 1e-6;
  for (int trial = 0; trial < 20; ++trial) {
    const Vec3 w = RandomVector<3>(rng, 2.0);
    Mat3 left_fd, right_fd;
    for (int k = 0; k < 3; ++k) {
      const Vec3 d = h * Vec3::Unit(k);
      // exp(w + d) = exp(J_l d) exp(w)  =>  J_l d = log(exp(w + d) exp(w)^-1).
      left_fd.col(k) = ((SO3::Exp(w + d) * SO3::Exp(w - d).inverse()).Log()) / (2 * h);
      right_fd.col(k) = ((SO3::Exp(w - d).inverse() * SO3::Exp(w + d)).Log()) / (2 * h);
    }
    EXPECT_MATRIX_NEAR(SO3::LeftJacobian(w), left_fd, 1e-6);
    EXPECT_MATRIX_NEAR(SO3::RightJacobian(w), right_fd, 1e-6);
    EXPECT_MATRIX_NEAR(SO3::LeftJacobianInverse(w) * SO3::LeftJacobian(w), Mat3::Identity(), 1e-12);
    EXPECT_MATRIX_NEAR(SO3::RightJacobianInverse(w) * SO3::RightJacobian(w), Mat3::Identity(), 1e-12);
  }
}

TEST(SE3, ExpLogRoundTripAndGroupIdentities) {
  std::mt19937_64 rng = testing::SeededRng();
  for (int trial = 0; trial < 50; ++trial) {
    const Vec6 xi = RandomTwist(rng);
    const SE3 a = SE3::Exp(xi);
    EXPECT_MATRIX_NEAR(a.Log(), xi, 1e-9);
    const SE3 b = SE3::Exp(RandomTwist(rng));
    const SE3 c = SE3::Exp(RandomTwist(rng));
    // Matrix representation is a homomorphism; associativity; inverse.
    EXPECT_MATRIX_NEAR((a * b).matrix(), a.matrix() * b.matrix(), 1e-12);
    EXPECT_MATRIX_NEAR(((a * b) * c).matrix(), (a * (b * c)).matrix(), 1e-12);
    EXPECT_MATRIX_NEAR((a * a.inverse()).matrix(), Mat4::Identity(), 1e-12);
    const Vec3 p = RandomVector<3>(rng, 10.0);
    EXPECT_MATRIX_NEAR(a * p, (a.matrix() * p.homogeneous()).head<3>(), 1e-12);
    EXPECT_MATRIX_NEAR(SE3::FromMatrix(a.matrix()).matrix(), a.matrix(), 1e-12);
  }
}

TEST(SE3, ExpMatchesMatrixExponential) {
  // exp of the 4x4 twist matrix by its (converging) power series, as an independent reference.
  std::mt19937_64 rng = testing::SeededRng();
  const Vec6 xi = RandomTwist(rng);
  Mat4 hat = Mat4::Zero();
  hat.topLeftCorner<3, 3>() = Hat(xi.tail<3>());
  hat.topRightCorner<3, 1>() = xi.head<3>();
  Mat4 sum = Mat4::Identity(), term = Mat4::Identity();
  for (int k = 1; k < 60; ++k) {
    term = term * hat / k;
    sum += term;
  }
  EXPECT_MATRIX_NEAR(SE3::Exp(xi).matrix(), sum, 1e-10);
}

TEST(SE3, AdjointConjugatesTwists) {
  std::mt19937_64 rng = testing::SeededRng();
  for (int trial = 0; trial < 20; ++trial) {
    const SE3 t = SE3::Exp(RandomTwist(rng));
    const Vec6 xi = 0.3 * RandomTwist(rng);
    EXPECT_MATRIX_NEAR((t * SE3::Exp(xi) * t.inverse()).matrix(), SE3::Exp(t.Adjoint() * xi).matrix(), 1e-10);
  }
}

TEST(SE3, JacobiansMatchFiniteDifferences) {
  std::mt19937_64 rng = testing::SeededRng();
  const double h = 1e-6;
  for (int trial = 0; trial < 20; ++trial) {
    const Vec6 xi = RandomTwist(rng);
    Mat6 left_fd, right_fd;
    for (int k = 0; k < 6; ++k) {
      const Vec6 d = h * Vec6::Unit(k);
      left_fd.col(k) = (SE3::Exp(xi + d) * SE3::Exp(xi - d).inverse()).Log() / (2 * h);
      right_fd.col(k) = (SE3::Exp(xi - d).inverse() * SE3::Exp(xi + d)).Log() / (2 * h);
    }
    EXPECT_MATRIX_NEAR(SE3::LeftJacobian(xi), left_fd, 2e-6);
    EXPECT_MATRIX_NEAR(SE3::RightJacobian(xi), right_fd, 2e-6);
  }
}

TEST(SE3, InterpolationIsGeodesic) {
  std::mt19937_64 rng = testing::SeededRng();
  const SE3 a = SE3::Exp(RandomTwist(rng));
  const SE3 b = SE3::Exp(RandomTwist(rng));
  EXPECT_MATRIX_NEAR(Interpolate(a, b, 0.0).matrix(), a.matrix(), 1e-12);
  EXPECT_MATRIX_NEAR(Interpolate(a, b, 1.0).matrix(), b.matrix(), 1e-10);
  // Halfway twice is the whole way.
  const SE3 half = Interpolate(a, b, 0.5);
  EXPECT_MATRIX_NEAR((half * a.inverse() * half).matrix(), b.matrix(), 1e-9);
  // Pure translation interpolates linearly.
  const SE3 t0(SO3(), Vec3(0, 0, 0)), t1(SO3(), Vec3(2, -4, 6));
  EXPECT_MATRIX_NEAR(Interpolate(t0, t1, 0.25).translation(), Vec3(0.5, -1, 1.5), 1e-12);
}

TEST(Sim3, ExpLogRoundTripAndActions) {
  std::mt19937_64 rng = testing::SeededRng();
  for (int trial = 0; trial < 50; ++trial) {
    const Vec7 xi = RandomSim3Tangent(rng);
    const Sim3 s = Sim3::Exp(xi);
    EXPECT_MATRIX_NEAR(s.Log(), xi, 1e-9);
    EXPECT_NEAR(s.scale(), std::exp(xi(6)), 1e-12);
    const Sim3 t = Sim3::Exp(RandomSim3Tangent(rng));
    EXPECT_MATRIX_NEAR((s * t).matrix(), s.matrix() * t.matrix(), 1e-10);
    EXPECT_MATRIX_NEAR((s * s.inverse()).matrix(), Mat4::Identity(), 1e-12);
  }
  // Small-angle and small-scale branches.
  for (const Vec7& xi :
       {Vec7((Vec7() << 1, 2, 3, 0, 0, 0, 0).finished()), Vec7((Vec7() << 1, 2, 3, 1e-8, 0, 0, 0.3).finished()),
        Vec7((Vec7() << 1, 2, 3, 0.5, 0, 0, 1e-9).finished()),
        Vec7((Vec7() << 1, 2, 3, 1e-7, 1e-7, 0, 1e-4).finished())}) {
    EXPECT_MATRIX_NEAR(Sim3::Exp(xi).Log(), xi, 1e-9);
  }
}

TEST(Sim3, ExpMatchesMatrixExponential) {
  std::mt19937_64 rng = testing::SeededRng();
  for (int trial = 0; trial < 10; ++trial) {
    const Vec7 xi = RandomSim3Tangent(rng);
    Mat4 hat = Mat4::Zero();
    hat.topLeftCorner<3, 3>() = Hat(xi.segment<3>(3)) + xi(6) * Mat3::Identity();
    hat.topRightCorner<3, 1>() = xi.head<3>();
    Mat4 sum = Mat4::Identity(), term = Mat4::Identity();
    for (int k = 1; k < 80; ++k) {
      term = term * hat / k;
      sum += term;
    }
    EXPECT_MATRIX_NEAR(Sim3::Exp(xi).matrix(), sum, 1e-9);
  }
}

TEST(Sim3, AdjointAndJacobiansMatchFiniteDifferences) {
  std::mt19937_64 rng = testing::SeededRng();
  const double h = 1e-6;
  for (int trial = 0; trial < 10; ++trial) {
    const Sim3 t = Sim3::Exp(RandomSim3Tangent(rng));
    const Vec7 small = 0.2 * RandomSim3Tangent(rng);
    EXPECT_MATRIX_NEAR((t * Sim3::Exp(small) * t.inverse()).matrix(), Sim3::Exp(t.Adjoint() * small).matrix(), 1e-9);

    const Vec7 xi = RandomSim3Tangent(rng);
    Mat7 left_fd, right_fd;
    for (int k = 0; k < 7; ++k) {
      const Vec7 d = h * Vec7::Unit(k);
      left_fd.col(k) = (Sim3::Exp(xi + d) * Sim3::Exp(xi - d).inverse()).Log() / (2 * h);
      right_fd.col(k) = (Sim3::Exp(xi - d).inverse() * Sim3::Exp(xi + d)).Log() / (2 * h);
    }
    EXPECT_MATRIX_NEAR(Sim3::LeftJacobian(xi), left_fd, 5e-6);
    EXPECT_MATRIX_NEAR(Sim3::RightJacobian(xi), right_fd, 5e-6);
  }
}

TEST(Sim3, RejectsNonPositiveScale) {
  EXPECT_THROW_WITH(Sim3(0.0, SO3(), Vec3::Zero()), DataError, "scale must be positive");
  EXPECT_THROW_WITH(Sim3(-1.0, SO3(), Vec3::Zero()), DataError, "scale must be positive");
}

TEST(Euler, RoundTripAndConvention) {
  // R = Rz Ry Rx: a pure yaw rotates x towards y.
  EXPECT_MATRIX_NEAR(RotationFromEuler(Vec3(0, 0, M_PI / 2)) * Vec3(1, 0, 0), Vec3(0, 1, 0), 1e-15);
  EXPECT_MATRIX_NEAR(RotationFromEuler(Vec3(M_PI / 2, 0, 0)) * Vec3(0, 1, 0), Vec3(0, 0, 1), 1e-15);
  const Vec3 e(0.3, -0.4, 1.2);
  const Mat3 expected = (Eigen::AngleAxisd(e.z(), Vec3::UnitZ()) * Eigen::AngleAxisd(e.y(), Vec3::UnitY()) *
                         Eigen::AngleAxisd(e.x(), Vec3::UnitX()))
                            .toRotationMatrix();
  EXPECT_MATRIX_NEAR(RotationFromEuler(e).matrix(), expected, 1e-14);
  std::mt19937_64 rng = testing::SeededRng();
  std::uniform_real_distribution<double> u(-1.5, 1.5);
  for (int trial = 0; trial < 100; ++trial) {
    const Vec3 angles(2 * u(rng), u(rng), 2 * u(rng));
    EXPECT_MATRIX_NEAR(EulerFromRotation(RotationFromEuler(angles)), angles, 1e-10);
  }
  // At the singularity the rotation, not the angles, round-trips.
  const SO3 locked = RotationFromEuler(Vec3(0.4, M_PI / 2, 0.1));
  EXPECT_MATRIX_NEAR(RotationFromEuler(EulerFromRotation(locked)).matrix(), locked.matrix(), 1e-9);
}

TEST(SO3, RotationAngle) {
  EXPECT_NEAR(RotationAngle(SO3::Exp(Vec3(0, 0.25, 0))), 0.25, 1e-15);
  EXPECT_NEAR(RotationAngle(RotationFromEuler(Vec3(0, 0, -2.0))), 2.0, 1e-14);
}

}  // namespace
}  // namespace d3vo

#include "common/alignment.h"

#include <gtest/gtest.h>

#include "common/error.h"
#include "tests/test_util.h"

namespace d3vo {
namespace {

Eigen::Matrix3Xd RandomPoints(std::mt19937_64& rng, int n) {
  std::uniform_real_distribution<double> u(-20, 20);
  Eigen::Matrix3Xd points(3, n);
  for (int i = 0; i < n; ++i) points.col(i) = Vec3(u(rng), u(rng), u(rng));
  return points;
}

Eigen::Matrix3Xd Apply(const Sim3& t, const Eigen::Matrix3Xd& points) {
  Eigen::Matrix3Xd out(3, points.cols());
  for (int i = 0; i < points.cols(); ++i) out.col(i) = t * Vec3(points.col(i));
  return out;
}

TEST(Umeyama, RecoversRandomSim3) {
  std::mt19937_64 rng = testing::SeededRng();
  std::uniform_real_distribution<double> u(-1, 1);
  for (int trial = 0; trial < 20; ++trial) {
    Vec7 xi;
    xi << 10 * u(rng), 10 * u(rng), 10 * u(rng), 2 * u(rng), 2 * u(rng), 2 * u(rng), u(rng);
    const Sim3 truth = Sim3::Exp(xi);
    const Eigen::Matrix3Xd src = RandomPoints(rng, 3 + trial * 5);
    const Sim3 estimate = AlignUmeyama(src, Apply(truth, src), /*with_scale=*/true);
    EXPECT_NEAR(estimate.scale(), truth.scale(), 1e-6 * truth.scale());
    EXPECT_MATRIX_NEAR(estimate.rotation().matrix(), truth.rotation().matrix(), 1e-6);
    EXPECT_MATRIX_NEAR(estimate.translation(), truth.translation(), 1e-6);
  }
}

TEST(Umeyama, RecoversRigidTransformWithoutScale) {
  std::mt19937_64 rng = testing::SeededRng();
  const Sim3 truth(1.0, RotationFromEuler(Vec3(0.1, -0.7, 2.0)), Vec3(3, -1, 8));
  const Eigen::Matrix3Xd src = RandomPoints(rng, 50);
  const Sim3 estimate = AlignUmeyama(src, Apply(truth, src), /*with_scale=*/false);
  EXPECT_EQ(estimate.scale(), 1.0);
  EXPECT_MATRIX_NEAR(estimate.matrix(), truth.matrix(), 1e-9);
}

TEST(Umeyama, LeastSquaresWithNoise) {
  // With noise the fit is not exact, but it must beat a perturbed solution.
  std::mt19937_64 rng = testing::SeededRng();
  std::normal_distribution<double> noise(0, 0.05);
  const Sim3 truth(2.5, RotationFromEuler(Vec3(0.3, 0.2, -0.1)), Vec3(1, 2, 3));
  const Eigen::Matrix3Xd src = RandomPoints(rng, 200);
  Eigen::Matrix3Xd dst = Apply(truth, src);
  for (int i = 0; i < dst.size(); ++i) dst.data()[i] += noise(rng);
  const Sim3 estimate = AlignUmeyama(src, dst, true);
  const double best = (Apply(estimate, src) - dst).squaredNorm();
  const Sim3 perturbed = Sim3::Exp((Vec7() << 0.01, 0, 0, 0, 0.001, 0, 0.001).finished()) * estimate;
  EXPECT_LT(best, (Apply(perturbed, src) - dst).squaredNorm());
  EXPECT_NEAR(estimate.scale(), 2.5, 1e-3);
}

TEST(Umeyama, RejectsTooFewAndDegeneratePoints) {
  const Eigen::Matrix3Xd two = Eigen::Matrix3Xd::Random(3, 2);
  EXPECT_THROW_WITH(AlignUmeyama(two, two, true), DataError, "at least 3");
  EXPECT_THROW_WITH(AlignUmeyama(Eigen::Matrix3Xd::Random(3, 4), Eigen::Matrix3Xd::Random(3, 5), true), DataError,
                    "corresponding");
  Eigen::Matrix3Xd same(3, 4);
  same.colwise() = Vec3(1, 2, 3);
  EXPECT_THROW_WITH(AlignUmeyama(same, same, true), DataError, "coincide");
  Eigen::Matrix3Xd line(3, 5);
  for (int i = 0; i < 5; ++i) line.col(i) = Vec3(i, 2 * i, 3 * i);
  EXPECT_THROW_WITH(AlignUmeyama(line, line, false), DataError, "collinear");
  // Allowed for collinear input: still an exact fit of the points.
  const Sim3 shift(2.0, SO3(), Vec3(1, 1, 1));
  const Sim3 fit = AlignUmeyama(line, Apply(shift, line), true, /*allow_collinear=*/true);
  EXPECT_MATRIX_NEAR(Apply(fit, line), Apply(shift, line), 1e-9);
}

}  // namespace
}  // namespace d3vo

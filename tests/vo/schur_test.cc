// The block normal equations: Schur-complement solve equals the dense solve, and marginalization
// equals exact Gaussian elimination.
#include <Eigen/Dense>

#include "common/error.h"
#include "tests/test_util.h"
#include "vo/schur_system.h"

namespace d3vo {
namespace {

SchurSystem RandomSystem(int frames, int points, std::mt19937_64& rng) {
  std::normal_distribution<double> n(0, 1);
  std::uniform_int_distribution<int> pick(0, frames - 1);
  std::uniform_real_distribution<double> weight(0.2, 1.5);
  SchurSystem s(frames, points);
  const auto row = [&] {
    RowVec8 j;
    for (int i = 0; i < 8; ++i) j(i) = n(rng);
    return j;
  };
  for (int p = 0; p < points; ++p) {
    const int host = pick(rng);
    for (int k = 0; k < 3; ++k) {
      int target = pick(rng);
      if (target == host) target = (target + 1) % frames;
      for (int pixel = 0; pixel < 8; ++pixel) s.AddResidual(host, row(), target, row(), p, n(rng), n(rng), weight(rng));
    }
    if (p % 3 == 0) s.AddPointPrior(p, n(rng), 0.5);
  }
  // Gauge: a prior on the first frame.
  s.AddFrameDiagonalPrior(0, Vec8::Constant(10.0), Vec8::Constant(0.1));
  return s;
}

TEST(SchurSystem, SolveEqualsTheDenseSolve) {
  std::mt19937_64 rng = testing::SeededRng();
  const SchurSystem s = RandomSystem(5, 40, rng);
  for (const double lambda : {0.0, 0.1, 3.0}) {
    MatX h;
    VecX g;
    s.Dense(&h, &g);
    h.diagonal() *= 1.0 + lambda;
    const VecX dense = -h.ldlt().solve(g);
    VecX frames, points;
    ASSERT_TRUE(s.Solve(lambda, &frames, &points));
    EXPECT_MATRIX_NEAR(frames, dense.head(40), 1e-8 * std::max(1.0, dense.norm()));
    EXPECT_MATRIX_NEAR(points, dense.tail(40), 1e-8 * std::max(1.0, dense.norm()));
  }
}

TEST(SchurSystem, MarginalizationEqualsExactGaussianElimination) {
  std::mt19937_64 rng = testing::SeededRng();
  const SchurSystem s = RandomSystem(4, 25, rng);
  MatX h;
  VecX g;
  s.Dense(&h, &g);
  const int marg = 1;
  MatX h_prior;
  VecX g_prior;
  s.MarginalizeFrame(marg, &h_prior, &g_prior);
  ASSERT_EQ(h_prior.rows(), 24);
  // The marginal of the Gaussian exp(-g^T x - x^T H x / 2) over the kept frames has information
  // (Sigma_kk)^-1 and the same mean as the full problem.
  const MatX sigma = h.inverse();
  std::vector<int> keep;
  for (int i = 0; i < 32; ++i) {
    if (i < 8 * marg || i >= 8 * marg + 8) keep.push_back(i);
  }
  MatX sigma_kk(24, 24);
  for (int a = 0; a < 24; ++a)
    for (int b = 0; b < 24; ++b) sigma_kk(a, b) = sigma(keep[a], keep[b]);
  const MatX expected = sigma_kk.inverse();
  EXPECT_MATRIX_NEAR(h_prior, expected, 1e-7 * expected.norm());
  const VecX mean = -h.ldlt().solve(g);
  VecX mean_k(24);
  for (int a = 0; a < 24; ++a) mean_k(a) = mean(keep[a]);
  EXPECT_MATRIX_NEAR(VecX(-h_prior.ldlt().solve(g_prior)), mean_k, 1e-7 * std::max(1.0, mean_k.norm()));
}

TEST(SchurSystem, APriorAddsToTheFrameBlock) {
  SchurSystem s(2, 1);
  RowVec8 j = RowVec8::Zero();
  j(0) = 1.0;
  s.AddResidual(-1, RowVec8::Zero(), 1, j, 0, 2.0, 0.5, 1.0);
  MatX prior = MatX::Identity(16, 16);
  s.AddFramePrior(prior, VecX::Zero(16));
  MatX h;
  VecX g;
  s.Dense(&h, &g);
  EXPECT_DOUBLE_EQ(h(8, 8), 2.0);   // 1 (residual) + 1 (prior).
  EXPECT_DOUBLE_EQ(h(8, 16), 2.0);  // Frame 1 x point coupling.
  EXPECT_DOUBLE_EQ(h(16, 16), 4.0);
  EXPECT_DOUBLE_EQ(g(8), 0.5);
  EXPECT_THROW(s.AddFramePrior(MatX::Identity(8, 8), VecX::Zero(8)), InternalError);
}

}  // namespace
}  // namespace d3vo

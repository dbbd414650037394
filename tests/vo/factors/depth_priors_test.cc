// The depth priors (vo/factors/depth_priors.h): each point's inverse depth held to the predictor's
// with information 1 / (sigma_d d)^2 (sigma_d = depth_prior_sigma, relative), times the weight.
#include "vo/factors/depth_priors.h"

#include <gtest/gtest.h>

#include "tests/vo/factors/factor_check.h"
#include "vo/window.h"

namespace d3vo {
namespace {

// One keyframe and no gauge: nothing else has energy, so the window's energy, gradient and normal
// equations over the points are the priors' alone.
TEST(DepthPriors, EnergyGradientAndCurvatureAreThePriorsFormula) {
  WindowOptions options;
  options.gauge_weight = 0;
  options.depth_prior_weight = 2.0;
  options.depth_prior_sigma = 0.3;
  WindowedBundleAdjustment ba(options);
  testing::AddSmoothKeyframe(&ba, 0);
  testing::AddSmoothPoints(&ba, 0);
  ASSERT_TRUE(ba.AddPoint(0, Vec2(100, 110), 0.4, 0.0));  // No prior: no term.
  ASSERT_EQ(ba.num_active_points(), 36);
  double expected = 0;
  for (const WindowPoint& p : ba.points()) {
    if (p.idepth_prior <= 0) continue;
    const double sigma = 0.3 * p.idepth_prior;  // Relative to the predicted inverse depth.
    expected += 0.5 * 2.0 / (sigma * sigma) * (p.idepth - p.idepth_prior) * (p.idepth - p.idepth_prior);
  }
  EXPECT_GT(expected, 0.0);
  EXPECT_NEAR(testing::FactorEnergy(ba, "depth_priors"), expected, 1e-12 * expected);
  EXPECT_NEAR(ba.Energy(), expected, 1e-12 * expected);
  testing::ExpectPointGradient(ba, 1e-5, 1e-6, 1e-9);
  // A residual linear in the inverse depth: the curvature is the information itself.
  testing::ExpectCurvature(ba, 1e-3, 1e-6, 0, -1, true);
  MatX h;
  VecX g;
  ba.NormalEquations(&h, &g);
  EXPECT_NEAR(h(8, 8), 2.0 / (0.3 * 0.25 * 0.3 * 0.25), 1e-9 * h(8, 8));  // Every grid point's prior is 0.25.
  EXPECT_EQ(h(8 + 35, 8 + 35), 0.0);                                       // The point without one.
  EXPECT_EQ(g(8 + 35), 0.0);

  // Without the weight the term is off.
  WindowOptions off = options;
  off.depth_prior_weight = 0.0;
  WindowedBundleAdjustment none(off);
  testing::AddSmoothKeyframe(&none, 0);
  testing::AddSmoothPoints(&none, 0);
  EXPECT_EQ(testing::FactorEnergy(none, "depth_priors"), 0.0);
}

}  // namespace
}  // namespace d3vo

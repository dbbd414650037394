// The photometric factor (vo/factors/photometric_factor.h): its gradient over keyframes and points
// against finite differences, and its weights (gradient-based, or D3VO's uncertainty maps).

#include "vo/factors/photometric_factor.h"

#include <gtest/gtest.h>

#include <memory>

#include "tests/vo/analytic_image.h"
#include "tests/vo/factors/factor_check.h"
#include "vo/window.h"

namespace d3vo {
namespace {

TEST(PhotometricFactor, UncertaintyMapsReplaceTheGradientWeight) {
  const PinholeCamera cam(180, 175, 99.5, 74.5, 200, 150);
  const auto frame = std::make_shared<Frame>(0, 0.0, testing::AnalyticImage(200, 150, 0.0), CameraPyramid(cam, 1));
  const GreyImage sigma(200, 150, 0.1f);
  WindowOptions options;
  options.uncertainty_alpha = 0.05;
  WindowedBundleAdjustment ba(options);
  ba.AddKeyframe(frame, 0, SE3(), 0, 0);
  ASSERT_TRUE(ba.AddPoint(0, Vec2(100, 70), 0.25, 0.25, nullptr, &sigma));
  ASSERT_TRUE(ba.AddPoint(0, Vec2(60, 50), 0.25, 0.25));  // No map: the gradient weight.
  for (float w : ba.points()[0].weight) EXPECT_NEAR(w, 0.05 * 0.05 / (0.05 * 0.05 + 0.1 * 0.1), 1e-6);
  WindowOptions plain_options;
  WindowedBundleAdjustment plain(plain_options);  // alpha = 0: the map is ignored.
  plain.AddKeyframe(frame, 0, SE3(), 0, 0);
  ASSERT_TRUE(plain.AddPoint(0, Vec2(100, 70), 0.25, 0.25, nullptr, &sigma));
  ASSERT_TRUE(plain.AddPoint(0, Vec2(60, 50), 0.25, 0.25));
  EXPECT_EQ(plain.points()[1].weight, ba.points()[1].weight);
  EXPECT_NE(plain.points()[0].weight, ba.points()[0].weight);
}

// Three keyframes, each hosting points seen in the other two; Huber quadratic over these residuals,
// no gauge, no outlier rejection: the energy is the photometric term plus the depth priors, smooth.
TEST(PhotometricFactor, GradientMatchesFiniteDifferencesOnASmoothImage) {
  WindowOptions options;
  options.gauge_weight = 0;
  options.huber = 255;
  options.outlier_threshold = 500;
  WindowedBundleAdjustment ba(options);
  for (int i = 0; i < 3; ++i) {
    testing::AddSmoothKeyframe(&ba, i);
    testing::AddSmoothPoints(&ba, i);
  }
  ASSERT_GT(testing::FactorEnergy(ba, "photometric"), 10 * testing::FactorEnergy(ba, "depth_priors"));
  testing::ExpectKeyframeGradient(ba, 1e-6, 0.03, 1e-3);
  // Tighter, and the points too, on images the sampling reproduces exactly (BilinearImage says why
  // not on these): within half a percent of each entry (a 2% error in dr/d(inverse depth) fails).
  WindowedBundleAdjustment exact(options);
  for (int i = 0; i < 3; ++i) {
    testing::AddSmoothKeyframe(&exact, i, /*bilinear=*/true);
    testing::AddSmoothPoints(&exact, i);
  }
  ASSERT_GT(testing::FactorEnergy(exact, "photometric"), 10 * testing::FactorEnergy(exact, "depth_priors"));
  testing::ExpectPointGradient(exact, 1e-4, 5e-3, 1e-4);
  testing::ExpectKeyframeGradient(exact, 1e-4, 5e-3, 1e-4);
}

}  // namespace
}  // namespace d3vo

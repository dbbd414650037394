// The frame priors (vo/factors/frame_priors.h): the gauge on the first keyframe, the hold of a
// keyframe whose frame did not track, the affine prior, each against its formula, with gradient and
// curvature against finite differences.
#include "vo/factors/frame_priors.h"

#include <gtest/gtest.h>

#include "tests/vo/factors/factor_check.h"
#include "vo/window.h"

namespace d3vo {
namespace {

// No points: the energy is the frame priors' alone. Keyframe 0 is moved off the gauge by d0,
// keyframe 1 off its hold by d1 (both left increments, so the priors' residuals are d0 and d1's
// pose part exactly).
TEST(FramePriors, GaugeHoldAndAffinePriorAreTheirFormulas) {
  WindowOptions options;
  options.gauge_weight = 50.0;
  options.affine_prior_weight = 3.0;
  WindowedBundleAdjustment ba(options);
  testing::AddSmoothKeyframe(&ba, 0);
  testing::AddSmoothKeyframe(&ba, 1);
  ba.HoldKeyframe(1, 7.0);
  const Vec8 d0 = (Vec8() << 2e-3, -1e-3, 3e-3, 4e-4, -2e-4, 1e-4, 0.01, 0.2).finished();
  const Vec8 d1 = (Vec8() << -1e-3, 2e-3, 1e-3, -3e-4, 1e-4, 2e-4, 0.03, -0.4).finished();
  ba.MoveKeyframe(0, d0);
  ba.MoveKeyframe(1, d1);
  const WindowKeyframe& k0 = ba.keyframes()[0];
  const WindowKeyframe& k1 = ba.keyframes()[1];
  const auto affine = [&](const WindowKeyframe& k) { return 0.5 * 3.0 * (k.a * k.a + 1e-4 * k.b * k.b); };
  const double expected =
      0.5 * 50.0 * d0.squaredNorm() + 0.5 * 7.0 * d1.head<6>().squaredNorm() + affine(k0) + affine(k1);
  EXPECT_NEAR(k1.a, 0.02 + 0.03, 1e-15);
  EXPECT_NEAR(testing::FactorEnergy(ba, "frame_priors"), expected, 1e-9 * expected);
  EXPECT_NEAR(ba.Energy(), expected, 1e-9 * expected);
  // The priors' gradient is w d (the tangent's Jacobian taken as the identity, as for every frame
  // prior): off the energy's by a relative |d0| |omega| / 2 in the translation rows here.
  testing::ExpectKeyframeGradient(ba, 1e-6, 1e-3, 1e-6);
  // Residuals that are the tangent itself up to second order at these offsets.
  testing::ExpectCurvature(ba, 1e-4, 1e-2, 0, 7, false);
  MatX h;
  VecX g;
  ba.NormalEquations(&h, &g);
  EXPECT_NEAR(h(6, 6), 50.0 + 3.0, 1e-9);         // Gauge and affine prior on a of keyframe 0.
  EXPECT_NEAR(h(8 + 6, 8 + 6), 3.0, 1e-9);        // The hold leaves a and b free.
  EXPECT_NEAR(h(8 + 7, 8 + 7), 3.0 * 1e-4, 1e-12);
  EXPECT_NEAR(h(8, 8), 7.0, 1e-2 * 7.0);          // The hold on the pose.
}

}  // namespace
}  // namespace d3vo

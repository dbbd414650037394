// D3VO's pose factors between keyframes (vo/factors/pose_factors.h): gradient and curvature
// against finite differences, the weight, and what marginalization keeps of them.

#include "vo/factors/pose_factors.h"

#include <gtest/gtest.h>

#include <memory>
#include <vector>

#include "common/error.h"
#include "tests/vo/analytic_image.h"
#include "vo/window.h"

namespace d3vo {
namespace {

// D3VO's E_pose between keyframes: its gradient against central differences of the energy, its
// block of the normal equations against the energy's curvature, and its weight.
TEST(PoseFactors, MatchFiniteDifferences) {
  const PinholeCamera cam(180, 175, 99.5, 74.5, 200, 150);
  WindowOptions options;
  options.gauge_weight = 0;
  options.pose_factor_weight = 1.0;
  WindowedBundleAdjustment ba(options);
  std::vector<SE3> poses;
  for (int i = 0; i < 3; ++i) {
    auto frame = std::make_shared<Frame>(i, 0.1 * i, testing::AnalyticImage(200, 150, 0.3 * i), CameraPyramid(cam, 1));
    poses.push_back(SE3::Exp((Vec6() << 0.3 * i, -0.1 * i, 1.0 * i, 0.05 * i, -0.02 * i, 0.01 * i).finished()));
    ba.AddKeyframe(frame, i, poses.back(), 0.0, 0.0);
  }
  Vec6 sigma;
  sigma << 0.05, 0.04, 0.08, 0.01, 0.02, 0.005;
  const Mat6 information = sigma.cwiseInverse().cwiseAbs2().asDiagonal();
  for (int i = 0; i + 1 < 3; ++i) {
    PoseFactor f;
    f.first_id = i, f.second_id = i + 1;
    // The measurement a few centimetres and tenths of a degree from the estimate.
    const Vec6 off = (Vec6() << 0.03, -0.02, 0.05, 0.004, 0.003, -0.006).finished() * (i + 1);
    f.second_from_first = SE3::Exp(off) * poses[i + 1] * poses[i].inverse();
    f.information = information;
    ba.AddPoseFactor(f);
  }
  EXPECT_GT(ba.PoseFactorEnergy(), 0.0);
  EXPECT_NEAR(ba.Energy(), ba.PoseFactorEnergy(), 1e-9 * ba.Energy());  // No points: nothing else.
  MatX h;
  VecX g;
  ba.NormalEquations(&h, &g);
  const double e0 = ba.Energy();
  for (int kf = 0; kf < 3; ++kf) {
    for (int p = 0; p < 6; ++p) {
      const double eps = 1e-6;
      Vec8 d = Vec8::Zero();
      d(p) = eps;
      const double numeric = (ba.EnergyAfter(kf, d) - ba.EnergyAfter(kf, -d)) / (2 * eps);
      EXPECT_NEAR(g(8 * kf + p), numeric, 1e-4 * std::abs(numeric) + 1e-6 * g.cwiseAbs().maxCoeff())
          << "keyframe " << kf << " parameter " << p;
      // Curvature: Gauss-Newton's J^T Lambda J, exact up to terms of the order of the residual.
      const double step = 1e-4;
      d(p) = step;
      const double curvature = (ba.EnergyAfter(kf, d) + ba.EnergyAfter(kf, -d) - 2 * e0) / (step * step);
      EXPECT_NEAR(h(8 * kf + p, 8 * kf + p), curvature, 0.05 * curvature) << "keyframe " << kf << " parameter " << p;
    }
    // a and b are not touched.
    EXPECT_EQ(h.block(8 * kf + 6, 0, 2, h.cols()).cwiseAbs().maxCoeff(), 0.0);
  }
  // The weight scales it; the image noise does not (the energy is normalized: the information is
  // the measurement's own).
  WindowOptions doubled = options;
  doubled.pose_factor_weight = 2.0;
  doubled.residual_sigma = 4.0;
  WindowedBundleAdjustment ba2(doubled);
  for (int i = 0; i < 3; ++i) {
    auto frame = std::make_shared<Frame>(i, 0.1 * i, testing::AnalyticImage(200, 150, 0.3 * i), CameraPyramid(cam, 1));
    ba2.AddKeyframe(frame, i, poses[i], 0.0, 0.0);
  }
  for (const PoseFactor& f : ba.pose_factors()) ba2.AddPoseFactor(f);
  EXPECT_NEAR(ba2.PoseFactorEnergy(), ba.PoseFactorEnergy() * 2.0, 1e-9 * ba.PoseFactorEnergy());
  // A factor needs both keyframes in the window.
  PoseFactor stray;
  stray.first_id = 1, stray.second_id = 9;
  EXPECT_THROW(ba.AddPoseFactor(stray), InternalError);
}

// Marginalizing a keyframe moves its pose factors into the prior: with the first keyframe held by
// the gauge, the second keeps the factor's information.
TEST(PoseFactors, AreKeptThroughMarginalization) {
  const PinholeCamera cam(180, 175, 99.5, 74.5, 200, 150);
  WindowOptions options;
  options.pose_factor_weight = 1.0;
  options.residual_sigma = 1.0;
  WindowedBundleAdjustment ba(options);
  for (int i = 0; i < 3; ++i) {
    auto frame = std::make_shared<Frame>(i, 0.1 * i, testing::AnalyticImage(200, 150, 0.3 * i), CameraPyramid(cam, 1));
    ba.AddKeyframe(frame, i, SE3(SO3(), Vec3(0, 0, -1.0 * i)), 0.0, 0.0);
  }
  Vec6 sigma;
  sigma << 0.1, 0.1, 0.2, 0.01, 0.01, 0.02;
  PoseFactor f;
  f.first_id = 0, f.second_id = 1;
  f.second_from_first = SE3(SO3(), Vec3(0, 0, -1.0));
  f.information = sigma.cwiseInverse().cwiseAbs2().asDiagonal();
  ba.AddPoseFactor(f);
  MatX before, after;
  VecX g;
  ba.NormalEquations(&before, &g);
  EXPECT_LT((before.block<6, 6>(8, 8) - f.information).norm(), 1e-9 * f.information.norm());
  ba.MarginalizeOldest();
  EXPECT_TRUE(ba.pose_factors().empty());
  ba.NormalEquations(&after, &g);
  // What was keyframe 1 is now keyframe 0: its pose block is the factor's information (less the
  // tiny share the gauge, 1e8, leaves undetermined).
  EXPECT_LT((after.block<6, 6>(0, 0) - f.information).norm(), 1e-3 * f.information.norm());
  EXPECT_LT((after.block<6, 6>(8, 8)).norm(), 1e-9);  // Keyframe 2 had no factor.
}

}  // namespace
}  // namespace d3vo

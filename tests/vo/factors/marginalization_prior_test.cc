// The marginalization prior (vo/factors/marginalization_prior.h): what leaves the window is kept
// as the Schur complement of every factor's normal equations, and the prior's own gradient and
// curvature match finite differences as the window moves on.

#include "vo/factors/marginalization_prior.h"

#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <vector>

#include "tests/vo/analytic_image.h"
#include "tests/vo/factors/factor_check.h"
#include "vo/window.h"

namespace d3vo {
namespace {

// Marginalization linearizes the same list of factors as the optimizer: with every point hosted
// in the leaving keyframe (photometric blocks into both others, depth priors, virtual stereo) and
// a pose factor from it, the prior left on the other keyframes is exactly the Schur complement of
// the full normal equations, eliminating the points and the keyframe.
TEST(MarginalizationPrior, KeepsEveryFactorOfWhatLeaves) {
  const PinholeCamera cam(180, 175, 99.5, 74.5, 200, 150);
  WindowOptions options;
  options.virtual_stereo_weight = 2.0;
  options.pose_factor_weight = 1.0;
  options.outlier_factor = 0.0;  // Every block takes part (no median-based dropping).
  WindowedBundleAdjustment ba(options);
  GreyImage right_depth(200, 150);
  for (int y = 0; y < 150; ++y) {
    for (int x = 0; x < 200; ++x) right_depth.at(x, y) = static_cast<float>(3.0 + 0.01 * x);
  }
  for (int i = 0; i < 3; ++i) {
    auto frame = std::make_shared<Frame>(i, 0.1 * i, testing::AnalyticImage(200, 150, 0.3 * i), CameraPyramid(cam, 1));
    const SE3 pose = SE3::Exp((Vec6() << 0.02 * i, -0.01 * i, 0.03 * i, 0.002 * i, -0.001 * i, 0.001 * i).finished());
    ba.AddKeyframe(frame, i, pose, 0.02 * i, 1.5 * i);
  }
  ba.SetVirtualStereo(0, MakeVirtualStereoImage(ba.keyframes()[0].frame->level(0), right_depth, cam.fx(), 0.3));
  for (int y = 50; y < 100; y += 12)
    for (int x = 60; x < 140; x += 12) ba.AddPoint(0, Vec2(x, y), 0.25 + 0.001 * x, 0.25 + 0.0005 * y);
  PoseFactor f;
  f.first_id = 0, f.second_id = 1;
  f.second_from_first = SE3::Exp((Vec6() << 0.01, 0, 0.02, 0, 0.001, 0).finished());
  f.information = Mat6::Identity() * 1e3;
  ba.AddPoseFactor(f);
  ba.MoveKeyframe(0, (Vec8() << 1e-3, 0, 0, 0, 1e-4, 0, 0.01, 0.1).finished());  // Off the gauge.

  // Every factor is in the energy, and the energy is their sum.
  double sum = 0.0;
  std::vector<std::string> names;
  for (const auto& [name, energy] : ba.EnergyTerms()) {
    names.push_back(name);
    sum += energy;
    if (name != "marginalization_prior") {
      EXPECT_GT(energy, 0.0) << name;
    }
  }
  EXPECT_EQ(names, (std::vector<std::string>{"photometric", "virtual_stereo", "pose_factors", "depth_priors",
                                             "frame_priors", "marginalization_prior"}));
  EXPECT_NEAR(sum, ba.Energy(), 1e-12 * std::abs(sum));

  MatX h;
  VecX g;
  ba.NormalEquations(&h, &g);
  const int points = ba.num_active_points();
  ASSERT_EQ(h.rows(), 24 + points);
  // Eliminate keyframe 0 (rows 0-7) and the points (rows 24-); keep keyframes 1, 2 (rows 8-23).
  std::vector<int> keep, drop;
  for (int i = 0; i < h.rows(); ++i) (i >= 8 && i < 24 ? keep : drop).push_back(i);
  const auto block = [&](const std::vector<int>& rows, const std::vector<int>& cols) {
    MatX m(rows.size(), cols.size());
    for (size_t r = 0; r < rows.size(); ++r)
      for (size_t c = 0; c < cols.size(); ++c) m(r, c) = h(rows[r], cols[c]);
    return m;
  };
  VecX g_keep(keep.size()), g_drop(drop.size());
  for (size_t i = 0; i < keep.size(); ++i) g_keep(i) = g(keep[i]);
  for (size_t i = 0; i < drop.size(); ++i) g_drop(i) = g(drop[i]);
  const MatX h_kd = block(keep, drop);
  const Eigen::LDLT<MatX> h_dd(block(drop, drop));
  const MatX expected_h = block(keep, keep) - h_kd * h_dd.solve(h_kd.transpose());
  const VecX expected_g = g_keep - h_kd * h_dd.solve(g_drop);

  ba.MarginalizeOldest();
  EXPECT_EQ(ba.num_active_points(), 0);
  EXPECT_TRUE(ba.pose_factors().empty());
  MatX after_h;
  VecX after_g;
  ba.NormalEquations(&after_h, &after_g);
  ASSERT_EQ(after_h.rows(), 16);
  EXPECT_LT((after_h - expected_h).norm(), 1e-6 * expected_h.norm());
  EXPECT_LT((after_g - expected_g).norm(), 1e-6 * expected_g.norm() + 1e-9);
  EXPECT_GT(expected_h.norm(), 0.0);
}

// After marginalization the prior is the remaining keyframes' energy (no points, no pose factors,
// the gauge left with keyframe 0): zero at its linearization point with the Schur complement's
// gradient there, and as the window moves on g dx + dx^T H dx / 2 in the tangent dx, with gradient
// and curvature matching finite differences.
TEST(MarginalizationPrior, IsTheQuadraticItStoredAsTheWindowMovesOn) {
  WindowOptions options;
  options.outlier_factor = 0.0;
  WindowedBundleAdjustment ba(options);
  for (int i = 0; i < 3; ++i) testing::AddSmoothKeyframe(&ba, i);
  testing::AddSmoothPoints(&ba, 0);
  ba.MoveKeyframe(1, (Vec8() << 1e-3, 0, -1e-3, 0, 2e-4, 0, 0.01, 0.1).finished());  // Off the photometric minimum.
  ba.MarginalizeOldest();
  ASSERT_EQ(ba.num_active_points(), 0);
  EXPECT_EQ(ba.Energy(), testing::FactorEnergy(ba, "marginalization_prior"));
  EXPECT_NEAR(ba.Energy(), 0.0, 1e-12);
  MatX h0;
  VecX g0;
  ba.NormalEquations(&h0, &g0);
  ASSERT_EQ(h0.rows(), 16);
  ASSERT_GT(g0.norm(), 0.0);
  VecX dx(16);
  dx << 2e-4, -1e-4, 3e-4, 2e-5, -1e-5, 3e-5, 0.002, 0.05, -1e-4, 2e-4, 1e-4, -2e-5, 1e-5, 2e-5, -0.001, 0.03;
  ba.MoveKeyframe(0, dx.head<8>());
  ba.MoveKeyframe(1, dx.tail<8>());
  const double expected = g0.dot(dx) + 0.5 * dx.dot(h0 * dx);
  EXPECT_NEAR(ba.Energy(), expected, 1e-6 * std::abs(expected));
  MatX h;
  VecX g;
  ba.NormalEquations(&h, &g);
  EXPECT_LT((h - h0).norm(), 1e-12 * h0.norm());  // The stored H, not relinearized.
  EXPECT_LT((g - (g0 + h0 * dx)).norm(), 1e-9 * g.norm());
  testing::ExpectKeyframeGradient(ba, 1e-6, 1e-2, 1e-4);
  testing::ExpectCurvature(ba, 1e-4, 1e-2, 0, 7, false);
}

}  // namespace
}  // namespace d3vo

// The keyframe policy against known answers: the flow score of a known motion, the decision's
// rules, and which keyframe leaves a window built by hand (exposure, visibility, distance).
#include "vo/keyframe_policy.h"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <vector>

namespace d3vo {
namespace {

const PinholeCamera kCamera(200.0, 200.0, 160.0, 120.0, 320, 240);

std::vector<TrackPoint> PointsAtDepth(double z) {
  std::vector<TrackPoint> points;
  for (int y = 60; y <= 180; y += 10) {
    for (int x = 80; x <= 240; x += 10) points.push_back({Vec2(x, y), 1.0 / z, -1.0f});
  }
  return points;
}

TEST(KeyframePolicy, TheScoreOfASidewaysStepIsItsFlow) {
  const KeyframePolicyOptions o;
  const std::vector<TrackPoint> points = PointsAtDepth(4.0);
  EXPECT_EQ(KeyframeScore(kCamera, points, SE3(), AffineBrightness(), o), 0.0);
  // Exposure alone: global x exposure weight x |a|.
  EXPECT_NEAR(KeyframeScore(kCamera, points, SE3(), AffineBrightness{0.5, 0.0}, o),
              o.global_weight * o.exposure_weight * 0.5, 1e-12);
  // A sideways step t at depth z shifts every point by fx t / z, for +t and -t, translation only
  // and full motion alike (no rotation).
  const double t = 0.1, flow = 200.0 * t / 4.0;
  const double scale = (640.0 + 480.0) / (320 + 240);
  const SE3 step(SO3(), Vec3(t, 0, 0));
  EXPECT_NEAR(KeyframeScore(kCamera, points, step, AffineBrightness(), o),
              o.global_weight * scale * flow * (o.flow_translation_weight + o.flow_weight), 1e-9);
  // Every point out of the image: a keyframe at once.
  EXPECT_GT(KeyframeScore(kCamera, points, SE3(SO3(), Vec3(10.0, 0, 0)), AffineBrightness(), o), 1e8);
}

TEST(KeyframePolicy, TheDecisionFollowsEachRule) {
  const KeyframePolicyOptions o;
  KeyframeCandidate f;
  f.tracked = true, f.score = 0.5, f.frames_since_keyframe = 3, f.rmse = 5.0, f.reference_rmse = 4.0;
  EXPECT_FALSE(NeedKeyframe(f, o));
  KeyframeCandidate g = f;
  g.tracked = false;
  EXPECT_TRUE(NeedKeyframe(g, o)) << "a frame that did not track";
  g = f, g.score = 1.01;
  EXPECT_TRUE(NeedKeyframe(g, o)) << "the flow score";
  g = f, g.frames_since_keyframe = o.max_interval;
  EXPECT_TRUE(NeedKeyframe(g, o)) << "the interval";
  g = f, g.rmse = o.residual_growth * f.reference_rmse + 0.01;
  EXPECT_TRUE(NeedKeyframe(g, o)) << "the residual growth";
  g.reference_rmse = -1;
  EXPECT_FALSE(NeedKeyframe(g, o)) << "no first RMSE yet";
  g = f, g.score = 5.0, g.pending = true;
  EXPECT_FALSE(NeedKeyframe(g, o)) << "one pending";
  g.tracked = false;
  EXPECT_TRUE(NeedKeyframe(g, o)) << "pending, but the frame did not track";
}

// A window of five keyframes along x at `centres` (the newest last), looking down z; keyframe 0
// hosts points 5 m ahead. `newest_turned`: the newest looks back (no point of keyframe 0 visible).
std::unique_ptr<WindowedBundleAdjustment> Window(const std::vector<double>& centres, double exposure_of_2,
                                                 bool newest_turned) {
  const std::vector<PinholeCamera> cameras = {kCamera};
  GreyImage image(kCamera.width(), kCamera.height());
  for (int y = 0; y < image.height(); ++y) {
    for (int x = 0; x < image.width(); ++x) image.at(x, y) = static_cast<float>(128 + 60 * std::sin(0.3 * x + 0.2 * y));
  }
  auto window = std::make_unique<WindowedBundleAdjustment>(WindowOptions());
  for (size_t k = 0; k < centres.size(); ++k) {
    const bool turned = newest_turned && k + 1 == centres.size();
    const SO3 rotation = turned ? SO3::Exp(Vec3(0, M_PI, 0)) : SO3();
    // cam_from_world of a camera at (c, 0, 0).
    const SE3 world_from_cam(rotation, Vec3(centres[k], 0, 0));
    const auto frame = std::make_shared<Frame>(static_cast<int>(k), 0.1 * k, image, cameras);
    window->AddKeyframe(frame, static_cast<int>(k), world_from_cam.inverse(), k == 2 ? exposure_of_2 : 0.0, 0.0);
  }
  for (const TrackPoint& p : PointsAtDepth(5.0)) EXPECT_TRUE(window->AddPoint(0, p.uv, 0.2, 0.2));
  return window;
}

TEST(KeyframePolicy, TheKeyframeToDropFollowsDsosRules) {
  // Keyframes 1 and 2 nearly coincide: the distance score drops the first of them, never the
  // newest two.
  const std::vector<double> centres = {0.0, 1.0, 1.05, 2.0, 3.0};
  EXPECT_EQ(KeyframeToDrop(*Window(centres, 0.0, false), Marginalize::kDistance), 1);
  EXPECT_EQ(KeyframeToDrop(*Window(centres, 0.0, false), Marginalize::kOldest), 0);
  // An exposure far from the newest one's goes first.
  EXPECT_EQ(KeyframeToDrop(*Window(centres, 1.0, false), Marginalize::kDistance), 2);
  // Keyframe 0's points are out of the newest one's view: it goes first.
  EXPECT_EQ(KeyframeToDrop(*Window(centres, 0.0, true), Marginalize::kDistance), 0);
  // Spread evenly: s(i) = sqrt(d(i, 4)) x sum of 1 / d(i, j) over j < 4 is 2 x 11/6 = 3.67, sqrt(3) x 5/2 =
  // 4.33 and sqrt(2) x 5/2 = 3.54 for keyframes 0, 1, 2: the second goes.
  EXPECT_EQ(KeyframeToDrop(*Window({0.0, 1.0, 2.0, 3.0, 4.0}, 0.0, false), Marginalize::kDistance), 1);
  // Two keyframes: nothing to choose.
  EXPECT_EQ(KeyframeToDrop(*Window({0.0, 1.0}, 0.0, false), Marginalize::kDistance), 0);
}

}  // namespace
}  // namespace d3vo

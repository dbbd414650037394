// Immature points: the epipolar search narrows a wrong inverse-depth interval to the truth on
// rendered frames with known poses, and finds no match on an unrelated image.
#include <algorithm>
#include <cmath>
#include <memory>
#include <random>

#include "tests/test_util.h"
#include "tools/synth/sequence.h"
#include "vo/immature_point.h"
#include "vo/pixel_selector.h"

namespace d3vo {
namespace {

struct Scene {
  std::unique_ptr<SyntheticSequence> seq;
  std::vector<PinholeCamera> cameras;
};

Scene RoadScene(int frames) {
  SynthOptions o;
  o.frames = frames;
  o.width = 512, o.height = 256;
  o.phenomena = Phenomena::Preset("none");
  o.phenomena.exposure = 1.0;  // Exposure changes: the search must use the affine brightness.
  Scene s;
  s.seq = std::make_unique<SyntheticSequence>(o, 11);
  s.cameras = CameraPyramid(s.seq->rig().left(), 1);
  return s;
}

AffineBrightness RelativeExposure(const SyntheticFrame& host, const SyntheticFrame& target) {
  return AffineBrightness::Relative(std::log(host.exposure.left_gain), host.exposure.left_bias,
                                    std::log(target.exposure.left_gain), target.exposure.left_bias)
      .WithScale();
}

double Median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

TEST(ImmaturePoint, EpipolarSearchNarrowsAWrongIntervalToTheTruth) {
  const Scene s = RoadScene(14);
  const SyntheticFrame host = s.seq->Render(10, false);
  const Frame host_frame(0, host.time, host.left_grey, s.cameras);
  ImmatureOptions o;
  std::mt19937_64 rng = testing::SeededRng();
  std::uniform_real_distribution<double> noise(-0.15, 0.15);
  std::vector<ImmaturePoint> points;
  std::vector<double> truth;
  PixelSelectorOptions selector;
  selector.target_points = 1000;
  for (const SelectedPixel& px : SelectPixels(host_frame, selector)) {
    const float z = host.left_depth.at(static_cast<int>(px.uv.x()), static_cast<int>(px.uv.y()));
    if (!(z > 0) || z > 60) continue;  // Far points hardly move in three frames.
    ImmaturePoint p;
    if (!MakeImmaturePoint(host_frame, px.uv, (1.0 + noise(rng)) / z, o, &p)) continue;
    EXPECT_NEAR(p.idepth_min, p.idepth_prior * 0.75, 1e-12);
    EXPECT_NEAR(p.idepth_max, p.idepth_prior * 1.25, 1e-12);
    points.push_back(p);
    truth.push_back(1.0 / z);
  }
  ASSERT_GT(points.size(), 400u);
  std::vector<double> before;
  for (size_t i = 0; i < points.size(); ++i) before.push_back(std::abs(points[i].idepth() / truth[i] - 1));
  for (size_t t = 11; t <= 13; ++t) {
    const SyntheticFrame target = s.seq->Render(t, false);
    const Frame target_frame(1, target.time, target.left_grey, s.cameras);
    const SE3 target_from_host = target.world_from_left.inverse() * host.world_from_left;
    for (ImmaturePoint& p : points) {
      if (!p.dropped) {
        const double width = p.idepth_max - p.idepth_min;
        TraceImmaturePoint(s.cameras[0], target_frame.level(0), target_from_host, RelativeExposure(host, target), o,
                           &p);
        EXPECT_LE(p.idepth_max - p.idepth_min, width) << "an interval grew: " << TraceStatusName(p.status);
      }
    }
  }
  std::vector<double> after;
  int traced = 0, contained = 0, dropped = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    dropped += points[i].dropped;
    if (points[i].good_traces == 0) continue;
    ++traced;
    after.push_back(std::abs(points[i].idepth() / truth[i] - 1));
    const double slack = 0.01 * truth[i];  // Rendering and interpolation.
    contained += points[i].idepth_min - slack <= truth[i] && truth[i] <= points[i].idepth_max + slack;
  }
  EXPECT_NEAR(Median(before), 0.075, 0.015);
  // (Points whose error bound along the line is not clearly shorter than the segment keep their
  // interval: bad condition.)
  EXPECT_GT(traced, static_cast<int>(points.size() * 55 / 100)) << "of " << points.size();
  // Points near the focus of expansion move little along their lines, so their intervals stay
  // wide: the median error drops three times, not to zero.
  EXPECT_LT(Median(after), Median(before) / 3);
  EXPECT_GT(contained, traced * 8 / 10);
  EXPECT_LT(dropped, static_cast<int>(points.size() / 10)) << "static scene, true poses";
  // Most of these are well traced and may enter the bundle adjustment under DSO's rule; the rule's
  // parts each hold.
  o.activate_only_traced = true;
  int can = 0;
  for (const ImmaturePoint& p : points) {
    if (!CanActivate(p, o)) continue;
    ++can;
    EXPECT_LT(p.last_interval_pixels, o.max_activation_interval);
    EXPECT_GE(p.quality, o.min_quality);
  }
  EXPECT_GT(can, static_cast<int>(points.size() / 2)) << "of " << points.size();
}

TEST(ImmaturePoint, OnlyWellTracedPointsAreActivated) {
  ImmatureOptions o;
  o.activate_only_traced = true;  // DSO's rule (the default activates any point not dropped or an outlier).
  ImmaturePoint p;
  p.idepth_prior = 0.1, p.idepth_min = 0.09, p.idepth_max = 0.11;
  EXPECT_FALSE(CanActivate(p, o)) << "untraced";
  p.status = TraceStatus::kGood, p.quality = 5, p.last_interval_pixels = 3;
  EXPECT_TRUE(CanActivate(p, o));
  for (TraceStatus s : {TraceStatus::kSkipped, TraceStatus::kBadCondition, TraceStatus::kOutOfBounds}) {
    p.status = s;
    EXPECT_TRUE(CanActivate(p, o)) << TraceStatusName(s);
  }
  for (TraceStatus s : {TraceStatus::kUntraced, TraceStatus::kAmbiguous, TraceStatus::kOutlier}) {
    p.status = s;
    EXPECT_FALSE(CanActivate(p, o)) << TraceStatusName(s);
  }
  p.status = TraceStatus::kGood;
  p.last_interval_pixels = o.max_activation_interval;
  EXPECT_FALSE(CanActivate(p, o)) << "interval too wide";
  p.last_interval_pixels = 3, p.quality = 0.5 * o.min_quality;
  EXPECT_FALSE(CanActivate(p, o)) << "ambiguous match";
  p.quality = 5, p.dropped = true;
  EXPECT_FALSE(CanActivate(p, o)) << "dropped";
  p.dropped = false;
  o.activate_only_traced = false;
  p.status = TraceStatus::kUntraced;
  EXPECT_TRUE(CanActivate(p, o));
  p.status = TraceStatus::kOutlier;
  EXPECT_FALSE(CanActivate(p, o));
}

TEST(ImmaturePoint, NoMatchOnAnUnrelatedImageDropsThePoint) {
  const Scene s = RoadScene(12);
  const SyntheticFrame host = s.seq->Render(10, false), next = s.seq->Render(11, false);
  const Frame host_frame(0, host.time, host.left_grey, s.cameras);
  GreyImage noise(host.left_grey.width(), host.left_grey.height());
  std::mt19937_64 rng = testing::SeededRng();
  std::uniform_real_distribution<float> u(0, 255);
  for (int i = 0; i < noise.width() * noise.height(); ++i) noise.data()[i] = u(rng);
  const Frame unrelated(1, 0.0, noise, s.cameras);
  const SE3 target_from_host = next.world_from_left.inverse() * host.world_from_left;
  ImmatureOptions o;
  PixelSelectorOptions selector;
  selector.target_points = 500;
  int points = 0, checked = 0, outliers = 0, dropped = 0;
  for (const SelectedPixel& px : SelectPixels(host_frame, selector)) {
    const float z = host.left_depth.at(static_cast<int>(px.uv.x()), static_cast<int>(px.uv.y()));
    ImmaturePoint p;
    if (!(z > 0) || !MakeImmaturePoint(host_frame, px.uv, 1.0 / z, o, &p)) continue;
    ++points;
    TraceStatus status = TraceStatus::kUntraced;
    for (int k = 0; k < o.max_outlier_traces; ++k) {
      status = TraceImmaturePoint(s.cameras[0], unrelated.level(0), target_from_host, AffineBrightness(), o, &p);
    }
    // Off the image, or with an error bound along the line not clearly shorter than the segment
    // (bad condition), a point cannot be checked.
    checked += status != TraceStatus::kOutOfBounds && status != TraceStatus::kBadCondition;
    outliers += status == TraceStatus::kOutlier;
    dropped += p.dropped;
    if (p.dropped) {
      EXPECT_EQ(p.outlier_traces, o.max_outlier_traces);
    }
  }
  ASSERT_GT(points, 300);
  EXPECT_GT(checked, points * 6 / 10);
  EXPECT_GT(outliers, checked * 95 / 100);
  EXPECT_EQ(dropped, outliers);
}

TEST(ImmaturePoint, WithoutTranslationThereIsNothingToSearch) {
  const Scene s = RoadScene(11);
  const SyntheticFrame host = s.seq->Render(10, false);
  const Frame frame(0, host.time, host.left_grey, s.cameras);
  ImmatureOptions o;
  ImmaturePoint p;
  ASSERT_TRUE(MakeImmaturePoint(frame, Vec2(200, 150), 0.1, o, &p));
  // A pure rotation: every depth lands on the same pixel.
  const SE3 rotation(SO3::Exp(Vec3(0, 0.01, 0)), Vec3::Zero());
  EXPECT_EQ(TraceImmaturePoint(s.cameras[0], frame.level(0), rotation, AffineBrightness(), o, &p),
            TraceStatus::kSkipped);
  EXPECT_EQ(p.good_traces, 0);
  EXPECT_DOUBLE_EQ(p.idepth(), 0.1);
  // Nothing to host: no depth, or the pattern off the image.
  EXPECT_FALSE(MakeImmaturePoint(frame, Vec2(200, 150), 0.0, o, &p));
  EXPECT_FALSE(MakeImmaturePoint(frame, Vec2(1, 150), 0.1, o, &p));
  o.initial_interval = -1;
  EXPECT_THROW_WITH(o.Check("vo.immature"), ConfigError, "initial_interval");
}

}  // namespace
}  // namespace d3vo

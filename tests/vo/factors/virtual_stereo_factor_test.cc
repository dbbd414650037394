// D3VO's virtual stereo term (vo/factors/virtual_stereo_factor.h): the point gradient against
// finite differences, and that the term is a real part of it.

#include "vo/factors/virtual_stereo_factor.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>

#include "tests/vo/analytic_image.h"
#include "vo/virtual_stereo.h"
#include "vo/window.h"

namespace d3vo {
namespace {

// dE/d(inverse depth) of the virtual stereo term (with the photometric and prior terms) against
// central differences of the energy, on a smooth image where the energy is smooth.
TEST(VirtualStereoFactor, PointGradientMatchesFiniteDifferences) {
  const PinholeCamera cam(180, 175, 99.5, 74.5, 200, 150);
  WindowOptions options;
  options.gauge_weight = 0;
  options.huber = 255;
  options.outlier_threshold = 500;
  options.virtual_stereo_weight = 2.0;
  WindowedBundleAdjustment ba(options);
  GreyImage right_depth(200, 150);
  for (int y = 0; y < 150; ++y) {
    for (int x = 0; x < 200; ++x) right_depth.at(x, y) = static_cast<float>(3.0 + 0.01 * x + 0.005 * y);
  }
  // The virtual images come from a gentler image than the frames' (any image will do for the
  // derivatives): central-difference gradients then match the interpolated image's slope, which
  // on the frames' sinusoids differs by a few percent near their extrema.
  GreyImage gentle(200, 150);
  for (int y = 0; y < 150; ++y) {
    for (int x = 0; x < 200; ++x)
      gentle.at(x, y) = static_cast<float>(60 + 0.8 * x + 0.3 * y + 15 * std::sin(0.015 * x));
  }
  const Frame gentle_frame(9, 0.0, gentle, CameraPyramid(cam, 1));
  for (int i = 0; i < 2; ++i) {
    auto frame = std::make_shared<Frame>(i, 0.1 * i, testing::AnalyticImage(200, 150, 0.3 * i), CameraPyramid(cam, 1));
    const SE3 pose = SE3::Exp((Vec6() << 0.02 * i, -0.01 * i, 0.03 * i, 0.002 * i, -0.001 * i, 0.001 * i).finished());
    ba.AddKeyframe(frame, i, pose, 0.02 * i, 1.5 * i);
    ba.SetVirtualStereo(i, MakeVirtualStereoImage(gentle_frame.level(0), right_depth, cam.fx(), 0.3));
    for (int y = 50; y < 100; y += 12)
      for (int x = 60; x < 140; x += 12) ba.AddPoint(i, Vec2(x, y), 0.25 + 0.001 * x, 0.25);
  }
  ASSERT_GT(ba.VirtualStereoEnergy(), 0.0);
  const VecX g = ba.Gradient();
  const int points = ba.num_active_points();
  ASSERT_EQ(g.size(), 16 + points);
  double largest = 0;
  for (int p = 0; p < points; ++p) largest = std::max(largest, std::abs(g(16 + p)));
  for (int p = 0; p < points; ++p) {
    const double eps = 1e-4;
    const double numeric = (ba.EnergyAfterPoint(p, eps) - ba.EnergyAfterPoint(p, -eps)) / (2 * eps);
    EXPECT_NEAR(g(16 + p), numeric, 0.02 * std::abs(numeric) + 1e-3 * largest) << "point " << p;
  }
  // The term is a real part of what was checked: without it the point gradients differ.
  WindowOptions no_vs = options;
  no_vs.virtual_stereo_weight = 0.0;
  WindowedBundleAdjustment plain(no_vs);
  for (const WindowKeyframe& kf : ba.keyframes()) plain.AddKeyframe(kf.frame, kf.id, kf.cam_from_world, kf.a, kf.b);
  for (const WindowPoint& p : ba.points()) plain.AddPoint(p.host_id, p.uv, p.idepth, p.idepth_prior);
  const VecX g_plain = plain.Gradient();
  EXPECT_GT((g.tail(points) - g_plain.tail(points)).cwiseAbs().maxCoeff(), 0.05 * largest);
}

}  // namespace
}  // namespace d3vo

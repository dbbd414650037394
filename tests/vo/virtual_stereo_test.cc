// The virtual right image (vo/virtual_stereo.h) on a render: its geometry against the rendered right
// image, and the agreement of the left and right depth maps.

#include "vo/virtual_stereo.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <vector>

#include "common/error.h"
#include "tools/synth/sequence.h"
#include "vo/pixel_selector.h"
#include "vo/window.h"

namespace d3vo {
namespace {

// The rendered stereo pair's exact depths agree (scale 1 up to occlusions and pixel rounding); a
// right depth 5% too far gives 1 / 1.05; maps of other sizes are refused.
TEST(VirtualStereo, RightToLeftDepthScaleMeasuresHowTheTwoMapsDisagree) {
  SynthOptions o;
  o.scene = SynthScene::kRoom;
  o.frames = 1;
  o.width = 320, o.height = 240;
  o.phenomena = Phenomena::Preset("none");
  const SyntheticSequence seq(o, 3);
  const SyntheticFrame f = seq.Render(0, true);
  const double fx = seq.rig().left().fx(), b = seq.rig().baseline();
  EXPECT_NEAR(RightToLeftDepthScale(f.left_depth, f.right_depth, fx, b), 1.0, 0.01);
  GreyImage far = f.right_depth;
  for (int i = 0; i < far.width() * far.height(); ++i) far.data()[i] *= 1.05f;
  EXPECT_NEAR(RightToLeftDepthScale(f.left_depth, far, fx, b), 1.0 / 1.05, 0.01);
  EXPECT_EQ(RightToLeftDepthScale(f.left_depth, GreyImage(320, 240, 0.0f), fx, b), 0.0);  // Nothing pairs.
  EXPECT_THROW(RightToLeftDepthScale(f.left_depth, GreyImage(10, 10), fx, b), DataError);
}

// The rendered left image warped with the true right depth is the rendered right image, and the
// virtual stereo residuals vanish at the true depth (the term's geometry and signs).
TEST(VirtualStereo, VirtualRightImageFromTheTrueRightDepthIsTheRightImage) {
  SynthOptions o;
  o.scene = SynthScene::kRoom;
  o.frames = 1;
  o.width = 320, o.height = 240;
  o.phenomena = Phenomena::Preset("none");
  o.phenomena.exposure = 0.0;  // Both cameras expose alike.
  const SyntheticSequence seq(o, 3);
  const SyntheticFrame f = seq.Render(0, true);
  const std::vector<PinholeCamera> cams = CameraPyramid(seq.rig().left(), 1);
  const auto frame = std::make_shared<Frame>(0, 0.0, f.left_grey, cams);
  const auto v = MakeVirtualStereoImage(frame->level(0), f.right_depth, cams[0].fx(), seq.rig().baseline());
  std::vector<double> errors;
  int unknown = 0;
  for (int y = 2; y + 2 < o.height; ++y) {
    for (int x = 2; x + 2 < o.width; ++x) {
      const float value = v->image.at(x, y);
      if (!std::isfinite(value)) {
        ++unknown;
        continue;
      }
      errors.push_back(std::abs(value - f.right_grey.at(x, y)));
    }
  }
  ASSERT_GT(errors.size(), 0.8 * o.width * o.height);  // Unknown: sky-free room, so only the border band.
  std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
  EXPECT_LT(errors[errors.size() / 2], 1.5) << unknown << " unknown";

  // At its true inverse depth a point's term is lower than 10% nearer or farther (0.7 pixels of
  // disparity here) for most points: not for all, as the selected pixels lie on edges, some next to
  // occlusions (the virtual camera sees another surface there) and some along horizontal edges
  // (which say nothing about disparity).
  WindowOptions options;
  options.virtual_stereo_weight = 1.0;
  options.depth_prior_weight = 0.0;
  WindowedBundleAdjustment ba(options);
  ba.AddKeyframe(frame, 0, SE3(), 0, 0);
  ba.SetVirtualStereo(0, v);
  PixelSelectorOptions select;
  select.target_points = 300;
  for (const SelectedPixel& s : SelectPixels(*frame, select)) {
    const float z = f.left_depth.at(static_cast<int>(s.uv.x()), static_cast<int>(s.uv.y()));
    if (z > 0) ba.AddPoint(0, s.uv, 1.0 / z, 0.0, &f.left_depth);
  }
  const int n = ba.num_active_points();
  ASSERT_GT(n, 100);
  const double at_truth = ba.Energy();
  EXPECT_EQ(at_truth, ba.VirtualStereoEnergy());  // One keyframe, no depth prior: the term alone.
  int lowest = 0;
  for (int p = 0; p < n; ++p) {
    const double d = ba.points()[static_cast<size_t>(p)].idepth;
    lowest += at_truth < std::min(ba.EnergyAfterPoint(p, 0.1 * d), ba.EnergyAfterPoint(p, -0.1 * d));
  }
  EXPECT_GT(lowest, 0.75 * n) << lowest << " of " << n;
  // Without the weight the term is off.
  WindowedBundleAdjustment none{WindowOptions()};
  none.AddKeyframe(frame, 0, SE3(), 0, 0);
  none.SetVirtualStereo(0, v);
  none.AddPoint(0, ba.points()[0].uv, ba.points()[0].idepth, 0.0);
  EXPECT_EQ(none.VirtualStereoEnergy(), 0.0);
}

}  // namespace
}  // namespace d3vo

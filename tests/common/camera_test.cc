#include "common/camera.h"

#include <gtest/gtest.h>

#include "common/error.h"
#include "tests/test_util.h"

namespace d3vo {
namespace {

const PinholeCamera kCamera(718.856, 718.856, 607.1928, 185.2157, 1241, 376);

TEST(PinholeCamera, ProjectUnprojectRoundTripOverGridAndDepths) {
  for (int v = 0; v < kCamera.height(); v += 25) {
    for (int u = 0; u < kCamera.width(); u += 40) {
      for (double depth : {0.1, 1.0, 7.5, 80.0, 1000.0}) {
        const Vec2 uv(u + 0.25, v - 0.125);
        const Vec3 p = kCamera.Unproject(uv, depth);
        EXPECT_NEAR(p.z(), depth, 1e-12 * depth);
        Vec2 back;
        ASSERT_TRUE(kCamera.Project(p, &back));
        EXPECT_MATRIX_NEAR(back, uv, 1e-9);
      }
    }
  }
}

TEST(PinholeCamera, ProjectRejectsPointsBehindTheCamera) {
  Vec2 uv(-1, -1);
  EXPECT_FALSE(kCamera.Project(Vec3(1, 2, -3), &uv));
  EXPECT_FALSE(kCamera.Project(Vec3(1, 2, 0), &uv));
  EXPECT_EQ(uv, Vec2(-1, -1));  // Untouched.
}

TEST(PinholeCamera, JacobiansMatchFiniteDifferences) {
  const Vec3 p(1.3, -0.7, 4.2);
  Vec2 uv;
  Mat23 analytic;
  ASSERT_TRUE(kCamera.Project(p, &uv, &analytic));
  Mat23 numeric;
  const double h = 1e-6;
  for (int k = 0; k < 3; ++k) {
    Vec2 plus, minus;
    kCamera.Project(p + h * Vec3::Unit(k), &plus);
    kCamera.Project(p - h * Vec3::Unit(k), &minus);
    numeric.col(k) = (plus - minus) / (2 * h);
  }
  EXPECT_MATRIX_NEAR(analytic, numeric, 1e-5);

  Mat32 d_uv;
  Vec3 d_depth;
  const Vec2 pixel(300.5, 120.25);
  kCamera.Unproject(pixel, 5.0, &d_uv, &d_depth);
  Mat32 numeric_uv;
  for (int k = 0; k < 2; ++k) {
    numeric_uv.col(k) =
        (kCamera.Unproject(pixel + h * Vec2::Unit(k), 5.0) - kCamera.Unproject(pixel - h * Vec2::Unit(k), 5.0)) /
        (2 * h);
  }
  EXPECT_MATRIX_NEAR(d_uv, numeric_uv, 1e-7);
  EXPECT_MATRIX_NEAR(d_depth, (kCamera.Unproject(pixel, 5.0 + h) - kCamera.Unproject(pixel, 5.0 - h)) / (2 * h), 1e-7);
}

TEST(PinholeCamera, InvalidIntrinsicsAreCalibrationErrors) {
  EXPECT_THROW_WITH(PinholeCamera(0, 500, 10, 10, 20, 20), CalibrationError, "fx=0");
  EXPECT_THROW_WITH(PinholeCamera(500, -1, 10, 10, 20, 20), CalibrationError, "focal lengths must be positive");
  EXPECT_THROW_WITH(PinholeCamera(500, 500, 10, 10, 0, 20), CalibrationError, "size must be positive");
}

TEST(PinholeCamera, ScalingIsPixelCentreCorrect) {
  // A point seen at pixel (u, v) in the full image is at ((u + 0.5) s - 0.5, ...) in the scaled one.
  const PinholeCamera half = kCamera.Scaled(620, 188);
  const Vec3 p(2, -1, 10);
  Vec2 full_uv, half_uv;
  kCamera.Project(p, &full_uv);
  half.Project(p, &half_uv);
  EXPECT_NEAR(half_uv.x(), (full_uv.x() + 0.5) * 620.0 / 1241 - 0.5, 1e-9);
  EXPECT_NEAR(half_uv.y(), (full_uv.y() + 0.5) * 0.5 - 0.5, 1e-9);
  EXPECT_EQ(half.width(), 620);
}

TEST(PinholeCamera, CroppingShiftsThePrincipalPoint) {
  const PinholeCamera crop = kCamera.Cropped(100, 50, 512, 256);
  EXPECT_DOUBLE_EQ(crop.cx(), kCamera.cx() - 100);
  EXPECT_DOUBLE_EQ(crop.cy(), kCamera.cy() - 50);
  EXPECT_EQ(crop.width(), 512);
  EXPECT_THROW_WITH(kCamera.Cropped(1000, 0, 512, 256), CalibrationError, "leaves the");
}

TEST(CameraPyramid, HalvesEachLevelAndRejectsTooManyLevels) {
  const std::vector<PinholeCamera> levels = CameraPyramid(PinholeCamera(400, 400, 319.5, 239.5, 640, 480), 4);
  ASSERT_EQ(levels.size(), 4u);
  EXPECT_EQ(levels[3].width(), 80);
  EXPECT_DOUBLE_EQ(levels[1].fx(), 200);
  EXPECT_DOUBLE_EQ(levels[1].cx(), 159.5);  // The image centre stays the centre.
  EXPECT_THROW_WITH(CameraPyramid(PinholeCamera(4, 4, 1.5, 1.5, 4, 4), 4), ConfigError, "at most 3 levels");
}

TEST(StereoRig, DisparityDepthAndExtrinsics) {
  const StereoRig rig(kCamera, 0.537);
  EXPECT_NEAR(rig.DepthFromDisparity(rig.DisparityFromDepth(12.0)), 12.0, 1e-12);
  // A point in the left camera lands `disparity` pixels to the left in the right image.
  const Vec3 p_left = kCamera.Unproject(Vec2(700, 200), 12.0);
  Vec2 uv_right;
  ASSERT_TRUE(rig.right().Project(rig.right_from_left() * p_left, &uv_right));
  EXPECT_NEAR(700 - uv_right.x(), rig.DisparityFromDepth(12.0), 1e-9);
  EXPECT_NEAR(uv_right.y(), 200, 1e-9);
  EXPECT_THROW_WITH(StereoRig(kCamera, -0.5), CalibrationError, "baseline must be positive");
}

}  // namespace
}  // namespace d3vo

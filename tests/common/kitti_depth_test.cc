// The KITTI depth benchmark's ground truth from velodyne scans: known answers on hand-made scans
// (a plane at a known distance, the nearest of two points on one pixel, points behind the sensor,
// numpy's round-half-to-even, the MATLAB -1) and the Garg crop's bounds.
#include "common/kitti_depth.h"

#include <gtest/gtest.h>

#include <cmath>

namespace d3vo {
namespace {

// A camera looking along the velodyne's x axis (camera x = -velo y, y = -velo z, z = velo x), 0.25 m
// behind it, fx = fy = 100, principal point (50.5, 20.5), 121 x 41 pixels (a small KITTI-like rig).
KittiRawCalibration SmallCalibration() {
  KittiRawCalibration c;
  for (int i = 0; i < 4; ++i) {
    c.p_rect[i] << 100, 0, 50.5, 0, 0, 100, 20.5, 0, 0, 0, 1, 0;
    c.image_size[i] = Vec2(121, 41);
  }
  c.r_rect_00.setIdentity();
  c.velo_to_cam0_raw << 0, -1, 0, 0, 0, 0, -1, 0, 1, 0, 0, 0.25;
  return c;
}

Eigen::Matrix4Xf Points(const std::vector<Eigen::Vector3f>& p) {
  Eigen::Matrix4Xf m(4, static_cast<Eigen::Index>(p.size()));
  for (size_t i = 0; i < p.size(); ++i) m.col(static_cast<Eigen::Index>(i)) << p[i], 0.5f;
  return m;
}

// Where a velodyne point lands, by hand: u = 100 X / Z + 50.5 with X = -y, Z = x + 0.25.
double U(const Eigen::Vector3f& p) { return 100.0 * -p.y() / (p.x() + 0.25) + 50.5; }
double V(const Eigen::Vector3f& p) { return 100.0 * -p.z() / (p.x() + 0.25) + 20.5; }

TEST(VelodyneDepth, APlaneAtAKnownDistanceLandsOnTheRightPixelsWithItsDepth) {
  // A wall 9.75 m ahead of the velodyne (10 m from the camera), sampled on a grid.
  std::vector<Eigen::Vector3f> points;
  for (int i = -20; i <= 20; ++i)
    for (int j = -8; j <= 8; ++j) points.emplace_back(9.75f, 0.113f * i, 0.137f * j);
  const GreyImage depth = VelodyneDepthMap(Points(points), SmallCalibration(), 2);
  ASSERT_EQ(depth.width(), 121);
  ASSERT_EQ(depth.height(), 41);
  int filled = 0;
  for (const auto& p : points) {
    const int x = static_cast<int>(std::nearbyint(U(p))) - 1, y = static_cast<int>(std::nearbyint(V(p))) - 1;
    if (x < 0 || y < 0 || x >= 121 || y >= 41) continue;
    EXPECT_FLOAT_EQ(depth.at(x, y), 9.75f) << "point (" << p.transpose() << ") at pixel " << x << "," << y;
    ++filled;
  }
  EXPECT_GT(filled, 300);
  int nonzero = 0;
  for (int y = 0; y < 41; ++y)
    for (int x = 0; x < 121; ++x) nonzero += depth.at(x, y) > 0;
  EXPECT_EQ(nonzero, filled);  // Nothing anywhere else.
}

TEST(VelodyneDepth, TheNearestOfTwoPointsOnOnePixelWinsAndPointsBehindAreDropped) {
  // Two points on one ray (the same pixel), the far one first; a third behind the sensor whose
  // mirrored projection would fall inside the image.
  const Eigen::Vector3f far(19.75f, -1.0f, 0.4f), near(9.75f, -0.5f, 0.2f), behind(-5.0f, 0.3f, 0.1f);
  const GreyImage depth = VelodyneDepthMap(Points({far, near, behind}), SmallCalibration(), 2);
  const int x = static_cast<int>(std::nearbyint(U(near))) - 1, y = static_cast<int>(std::nearbyint(V(near))) - 1;
  ASSERT_EQ(x, static_cast<int>(std::nearbyint(U(far))) - 1);
  EXPECT_FLOAT_EQ(depth.at(x, y), 9.75f);
  int nonzero = 0;
  for (int yy = 0; yy < 41; ++yy)
    for (int xx = 0; xx < 121; ++xx) nonzero += depth.at(xx, yy) > 0;
  EXPECT_EQ(nonzero, 1);
}

TEST(VelodyneDepth, PixelsRoundHalfToEvenAndShiftByOneAsTheStandardExport) {
  // u = 100.5 exactly rounds down to 100 (pixel 99), u = 101.5 up to 102 (pixel 101); v = 20.5
  // rounds to 20 (row 19). All values exact in binary.
  const Eigen::Vector3f a(9.75f, -5.0f, 0.0f), b(12.25f, -6.375f, 0.0f);
  ASSERT_EQ(U(a), 100.5);
  ASSERT_EQ(U(b), 101.5);
  const GreyImage depth = VelodyneDepthMap(Points({a, b}), SmallCalibration(), 2);
  EXPECT_FLOAT_EQ(depth.at(99, 19), 9.75f);
  EXPECT_FLOAT_EQ(depth.at(101, 19), 12.25f);
  EXPECT_EQ(depth.at(100, 19), 0.0f);
  // A point on the left edge (u rounds to 0 -> pixel -1) is outside.
  const Eigen::Vector3f edge(9.75f, 5.05f, 0.0f);
  ASSERT_LT(std::nearbyint(U(edge)) - 1, 0);
  const GreyImage none = VelodyneDepthMap(Points({edge}), SmallCalibration(), 2);
  for (int y = 0; y < 41; ++y)
    for (int x = 0; x < 121; ++x) EXPECT_EQ(none.at(x, y), 0.0f);
}

// A velodyne point that lands on pixel (column, row) of SmallCalibration's camera at depth `x`.
Eigen::Vector3f PointOnPixel(int column, int row, float x) {
  const float z_cam = x + 0.25f;
  return {x, -(column + 1 - 50.5f) * z_cam / 100.0f, -(row + 1 - 20.5f) * z_cam / 100.0f};
}

// Monodepth2's export, which the published Eigen-split ground truth comes from, resolves several
// points on one pixel through the index row * (W - 1) + col - 1: pixel (0, 5) and (W - 1, 4) share
// one, so the first point's pixel takes the smallest depth of both pixels and the other keeps its
// last point. Reproduced by default; kNearest gives the nearest point on every pixel.
TEST(VelodyneDepth, DuplicatesAreResolvedAsThePublishedGroundTruthOrByTheNearestPoint) {
  const std::vector<Eigen::Vector3f> scan = {
      PointOnPixel(0, 5, 8.0f),     // Alone on its pixel, but first of the colliding index.
      PointOnPixel(120, 4, 3.0f),   // (W - 1, 4): the same index as (0, 5).
      PointOnPixel(120, 4, 6.0f),   // The last point of (W - 1, 4).
      PointOnPixel(50, 20, 7.0f),   // An ordinary duplicate: the nearest wins under both rules.
      PointOnPixel(50, 20, 5.0f),
      PointOnPixel(60, 10, 5.0f),   // ... whatever the order.
      PointOnPixel(60, 10, 7.0f),
      PointOnPixel(0, 0, 4.0f),     // Index -1, alone.
  };
  for (const auto& p : scan) ASSERT_GT(p.x(), 0);
  const GreyImage published = VelodyneDepthMap(Points(scan), SmallCalibration(), 2);
  const GreyImage nearest = VelodyneDepthMap(Points(scan), SmallCalibration(), 2, VelodyneDuplicates::kNearest);
  EXPECT_FLOAT_EQ(published.at(0, 5), 3.0f);    // Its neighbour's depth across the image.
  EXPECT_FLOAT_EQ(published.at(120, 4), 6.0f);  // Its last point, not its nearest.
  EXPECT_FLOAT_EQ(nearest.at(0, 5), 8.0f);
  EXPECT_FLOAT_EQ(nearest.at(120, 4), 3.0f);
  for (const GreyImage* map : {&published, &nearest}) {
    EXPECT_FLOAT_EQ(map->at(50, 20), 5.0f);
    EXPECT_FLOAT_EQ(map->at(60, 10), 5.0f);
    EXPECT_FLOAT_EQ(map->at(0, 0), 4.0f);
    int filled = 0;
    for (int y = 0; y < 41; ++y)
      for (int x = 0; x < 121; ++x) filled += map->at(x, y) > 0;
    EXPECT_EQ(filled, 5);
  }
}

TEST(VelodyneDepth, GargCropBoundsAtKittiSize) {
  const CropBounds c = GargCrop(1242, 375);
  EXPECT_EQ(c.top, 153);     // 0.40810811 * 375 = 153.04
  EXPECT_EQ(c.bottom, 371);  // 0.99189189 * 375 = 371.96
  EXPECT_EQ(c.left, 44);     // 0.03594771 * 1242 = 44.65
  EXPECT_EQ(c.right, 1197);  // 0.96405229 * 1242 = 1197.35
  const GreyImage mask = CropMask(1242, 375, c);
  EXPECT_EQ(mask.at(44, 153), 1.0f);
  EXPECT_EQ(mask.at(1196, 370), 1.0f);
  EXPECT_EQ(mask.at(43, 200), 0.0f);
  EXPECT_EQ(mask.at(1197, 200), 0.0f);
  EXPECT_EQ(mask.at(600, 152), 0.0f);
  EXPECT_EQ(mask.at(600, 371), 0.0f);
  double inside = 0;
  for (int y = 0; y < 375; ++y)
    for (int x = 0; x < 1242; ++x) inside += mask.at(x, y);
  EXPECT_EQ(inside, (371.0 - 153.0) * (1197.0 - 44.0));
}

}  // namespace
}  // namespace d3vo

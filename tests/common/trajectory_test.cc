#include "common/trajectory.h"

#include <gtest/gtest.h>

#include "common/error.h"
#include "common/files.h"
#include "tests/test_util.h"

namespace d3vo {
namespace {

Trajectory MakeTrajectory(int n) {
  Trajectory trajectory;
  for (int i = 0; i < n; ++i) {
    const SE3 pose(RotationFromEuler(Vec3(0.01 * i, 0.2 * i, -0.03 * i)),
                   Vec3(0.5 * i, -0.1 * i, 2.0 * i + 0.123456789));
    trajectory.push_back({1403715273.262142976 + 0.05 * i, pose});
  }
  return trajectory;
}

void ExpectSameTrajectory(const Trajectory& a, const Trajectory& b, double time_tol, double pose_tol) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_NEAR(a[i].timestamp, b[i].timestamp, time_tol);
    EXPECT_MATRIX_NEAR(a[i].world_from_cam.matrix(), b[i].world_from_cam.matrix(), pose_tol);
  }
}

TEST(Trajectory, KittiAndTumRoundTrip) {
  testing::TempDir dir;
  const Trajectory original = MakeTrajectory(20);
  WriteKittiTrajectory(dir.File("k.txt"), original);
  Trajectory kitti = ReadKittiTrajectory(dir.File("k.txt"), 0.05);
  for (size_t i = 0; i < kitti.size(); ++i) kitti[i].timestamp += original[0].timestamp;
  ExpectSameTrajectory(kitti, original, 1e-6, 1e-8);
  EXPECT_EQ(DetectTrajectoryFormat(dir.File("k.txt")), TrajectoryFormat::kKitti);

  WriteTumTrajectory(dir.File("t.txt"), original);
  ExpectSameTrajectory(ReadTumTrajectory(dir.File("t.txt")), original, 1e-6, 1e-8);
  EXPECT_EQ(DetectTrajectoryFormat(dir.File("t.txt")), TrajectoryFormat::kTum);
  // Single spaces, 8 columns.
  const std::string line = ReadTextLines(dir.File("t.txt"))[0].text;
  EXPECT_EQ(std::count(line.begin(), line.end(), ' '), 7);
  EXPECT_EQ(line.find("  "), std::string::npos);
}

TEST(Trajectory, EurocRoundTrip) {
  testing::TempDir dir;
  const Trajectory original = MakeTrajectory(15);
  WriteEurocGroundTruth(dir.File("gt.csv"), original);
  EXPECT_EQ(DetectTrajectoryFormat(dir.File("gt.csv")), TrajectoryFormat::kEuroc);
  ExpectSameTrajectory(ReadEurocGroundTruth(dir.File("gt.csv")), original, 1e-6, 1e-8);
}

TEST(Trajectory, EurocGroundTruthCsv) {
  testing::TempDir dir;
  const std::string path = dir.Write("gt.csv",
                                     "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], "
                                     "q_RS_y [], q_RS_z [], v_x, v_y, v_z\n"
                                     "1403715273262142976,0.878612,2.142470,0.947262,0.060514,-0.828459,-0.058956,"
                                     "-0.553641,0.0,0.0,0.0\n"
                                     "1403715273267142912,0.878574,2.142470,0.947413,0.060765,-0.828533,-0.059382,"
                                     "-0.553445,0.0,0.0,0.0\n");
  const Trajectory gt = ReadEurocGroundTruth(path);
  ASSERT_EQ(gt.size(), 2u);
  EXPECT_NEAR(gt[0].timestamp, 1403715273.262142976, 1e-6);
  EXPECT_MATRIX_NEAR(gt[0].world_from_cam.translation(), Vec3(0.878612, 2.142470, 0.947262), 1e-12);
  EXPECT_NEAR(gt[0].world_from_cam.rotation().quaternion().w(), 0.060514, 1e-5);
  EXPECT_EQ(DetectTrajectoryFormat(path), TrajectoryFormat::kEuroc);
}

TEST(Trajectory, BadLinesNameFileAndLine) {
  testing::TempDir dir;
  const std::string twelve = "1 0 0 0 0 1 0 0 0 0 1 0\n";
  EXPECT_THROW_WITH(ReadKittiTrajectory(dir.Write("a.txt", twelve + "1 0 0 0 0 1 0 0 0 0 1\n")), DataError,
                    "a.txt line 2: 11 columns, expected 12");
  EXPECT_THROW_WITH(ReadKittiTrajectory(dir.Write("b.txt", twelve + "1 0 0 x 0 1 0 0 0 0 1 0\n")), DataError,
                    "b.txt line 2: column 4 'x' is not a finite number");
  EXPECT_THROW_WITH(ReadKittiTrajectory(dir.Write("c.txt", "")), DataError, "empty file");
  EXPECT_THROW_WITH(ReadKittiTrajectory(dir.Write("r.txt", "2 0 0 0 0 1 0 0 0 0 1 0\n")), DataError,
                    "r.txt line 1: pose rotation is invalid");
  // Repeated stamps (camera-rate estimates, TUM RGB-D ground truth) keep the first pose; decreasing
  // ones are refused, with every digit of the stamps in the message.
  const Trajectory repeated =
      ReadTumTrajectory(dir.Write("d.txt", "1 0 0 0 0 0 0 1\n1 5 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n"));
  ASSERT_EQ(repeated.size(), 2u);
  EXPECT_EQ(repeated[0].world_from_cam.translation().x(), 0.0);
  EXPECT_THROW_WITH(
      ReadTumTrajectory(dir.Write("dd.txt", "1403715273.262142 0 0 0 0 0 0 1\n1403715273.262141 0 0 0 0 0 0 1\n")),
      DataError, "dd.txt line 2: timestamp 1403715273.262141 is before 1403715273.262142");
  const Trajectory euroc_repeated =
      ReadEurocGroundTruth(dir.Write("rep.csv", "#h\n5,0,0,0,1,0,0,0\n5,1,0,0,1,0,0,0\n6,0,0,0,1,0,0,0\n"));
  EXPECT_EQ(euroc_repeated.size(), 2u);
  EXPECT_THROW_WITH(ReadTumTrajectory(dir.Write("e.txt", "# comment\n1 0 0 0 0 0 0\n")), DataError,
                    "e.txt line 2: 7 columns, expected 8");
  EXPECT_THROW_WITH(ReadTumTrajectory(dir.Write("q.txt", "1 0 0 0 0 0 0 2\n")), DataError, "quaternion has norm 2");
  EXPECT_THROW_WITH(ReadEurocGroundTruth(dir.Write("f.csv", "#h\n5,0,0,0,1,0,0,0\n4,0,0,0,1,0,0,0\n")), DataError,
                    "f.csv line 3: timestamp 4 ns is before line 2 (5 ns)");
  EXPECT_THROW_WITH(ReadTimestamps(dir.Write("times.txt", "0.0\n0.1\n0.1\n")), DataError,
                    "times.txt line 3: timestamp 0.1 is not after 0.1");
  EXPECT_THROW_WITH(DetectTrajectoryFormat(dir.Write("g.txt", "1 2 3\n")), DataError, "g.txt line 1: 3 columns");
  EXPECT_THROW_WITH(ReadKittiTrajectory(dir.File("missing.txt")), IoError, "does not exist");
}

TEST(Associate, MatchesWithinMaxDtWithGapsAndOffset) {
  const std::vector<double> a = {0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6};
  // b: a shifted by +10.003 s, with 0.2 and 0.5 missing, plus an extra stamp.
  const std::vector<double> b = {10.003, 10.103, 10.303, 10.403, 10.45, 10.603};
  const auto pairs = AssociateTimestamps(a, b, 0.01, 10.0);
  const std::vector<std::pair<size_t, size_t>> expected = {{0, 0}, {1, 1}, {3, 2}, {4, 3}, {6, 5}};
  EXPECT_EQ(pairs, expected);
  EXPECT_TRUE(AssociateTimestamps(a, b, 0.01, 0.0).empty());  // No overlap without the offset.
  EXPECT_THROW_WITH(AssociateTimestamps({0.0, 0.0}, b, 0.01), DataError, "strictly increase");
}

TEST(Associate, EachStampUsedOnce) {
  const std::vector<double> a = {1.0, 1.004, 2.0};
  const std::vector<double> b = {1.003, 2.001};
  const auto pairs = AssociateTimestamps(a, b, 0.01);
  // 1.004 is closer to 1.003 than 1.0 is: it takes it.
  const std::vector<std::pair<size_t, size_t>> expected = {{1, 0}, {2, 1}};
  EXPECT_EQ(pairs, expected);
}

}  // namespace
}  // namespace d3vo

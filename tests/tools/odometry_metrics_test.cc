#include "tools/odometry_metrics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iomanip>
#include <sstream>

#include "common/error.h"
#include "common/trajectory.h"
#include "tests/test_util.h"
#include "tools/plot.h"

namespace d3vo {
namespace {

// Straight drive along +z with `spacing` metres between frames.
std::vector<SE3> StraightLine(size_t n, double spacing) {
  std::vector<SE3> poses;
  for (size_t i = 0; i < n; ++i) poses.push_back(SE3(SO3(), Vec3(0, 0, spacing * static_cast<double>(i))));
  return poses;
}

// A curvy 6-DoF path.
std::vector<SE3> CurvyPath(size_t n) {
  std::vector<SE3> poses;
  for (size_t i = 0; i < n; ++i) {
    const double t = 0.05 * static_cast<double>(i);
    poses.push_back(SE3(RotationFromEuler(Vec3(0.1 * std::sin(t), 0.5 * t, 0.05 * std::cos(2 * t))),
                        Vec3(20 * std::sin(0.3 * t), 0.5 * std::sin(t), 8 * t)));
  }
  return poses;
}

PosePairs Pairs(std::vector<SE3> est, std::vector<SE3> gt) {
  PosePairs p;
  p.estimate = std::move(est);
  p.ground_truth = std::move(gt);
  for (size_t i = 0; i < p.ground_truth.size(); ++i) p.timestamps.push_back(0.1 * static_cast<double>(i));
  return p;
}

TEST(KittiMetric, ConstantScaleDriftGivesKnownTrel) {
  const double spacing = 0.7, drift = 0.02;  // The estimate travels 2% too far.
  const std::vector<SE3> gt = StraightLine(2000, spacing);
  std::vector<SE3> est;
  for (const SE3& p : gt) est.push_back(SE3(SO3(), (1 + drift) * p.translation()));
  const KittiResult result = EvaluateKitti(Pairs(est, gt));
  ASSERT_TRUE(result.valid());
  // The devkit ends a segment at the first frame strictly beyond `length`: k = floor(L / d) + 1
  // frames later, so the error is drift * k * d over L.
  double expected_sum = 0;
  size_t expected_count = 0;
  for (const KittiLengthResult& per : result.per_length) {
    const double k = std::floor(per.length / spacing + 1e-12) + 1;
    const double expected = 100 * drift * k * spacing / per.length;
    EXPECT_NEAR(per.t_rel_percent, expected, 1e-9) << per.length;
    EXPECT_NEAR(per.r_rel_deg_per_100m, 0.0, 1e-9);
    // Segments start every 10 frames while the segment fits.
    const size_t starts = (2000 - 1 - static_cast<size_t>(k) + 10) / 10;
    EXPECT_EQ(per.segments, starts) << per.length;
    expected_sum += expected * per.segments;
    expected_count += per.segments;
  }
  EXPECT_EQ(result.per_length.size(), 8u);
  EXPECT_NEAR(result.t_rel_percent, expected_sum / expected_count, 1e-9);
}

TEST(KittiMetric, ConstantYawDriftGivesKnownRrel) {
  const double alpha = 1e-4;  // Radians of heading error per frame.
  const std::vector<SE3> gt = StraightLine(1500, 1.0);
  std::vector<SE3> est;
  for (size_t i = 0; i < gt.size(); ++i) {
    est.push_back(gt[i] * SE3(SO3::Exp(Vec3(0, alpha * static_cast<double>(i), 0)), Vec3::Zero()));
  }
  const KittiResult result = EvaluateKitti(Pairs(est, gt), {100, 400});
  ASSERT_EQ(result.per_length.size(), 2u);
  for (const KittiLengthResult& per : result.per_length) {
    const double frames = per.length + 1;  // Strictly beyond L at 1 m spacing.
    EXPECT_NEAR(per.r_rel_deg_per_100m, 100 * alpha * frames / per.length * 180 / M_PI, 1e-7);
  }
  // The relative pose error over one frame is alpha.
  const RpeResult rpe = EvaluateRpeFrames(Pairs(est, gt), 1);
  EXPECT_NEAR(rpe.rotation.rmse, alpha * 180 / M_PI, 1e-9);
  EXPECT_NEAR(rpe.rotation.max, alpha * 180 / M_PI, 1e-9);
}

TEST(KittiMetric, ShortTrajectoriesHaveNoSegments) {
  const std::vector<SE3> gt = StraightLine(50, 1.0);
  EXPECT_FALSE(EvaluateKitti(Pairs(gt, gt)).valid());
}

// The KITTI devkit's computation, written out on the files' matrices as they are (its Matrix::inv
// is a general inverse), for comparing digits.
std::pair<double, double> DevkitReference(const std::vector<Mat4>& est, const std::vector<Mat4>& gt) {
  std::vector<double> dist{0.0};
  for (size_t i = 1; i < gt.size(); ++i)
    dist.push_back(dist.back() + (gt[i].block<3, 1>(0, 3) - gt[i - 1].block<3, 1>(0, 3)).norm());
  double t = 0, r = 0;
  int n = 0;
  for (size_t first = 0; first < gt.size(); first += 10) {
    for (double len : {100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0}) {
      size_t last = gt.size();
      for (size_t i = first; i < gt.size(); ++i) {
        if (dist[i] > dist[first] + len) {
          last = i;
          break;
        }
      }
      if (last == gt.size()) continue;
      const Mat4 e = (est[first].inverse() * est[last]).inverse() * (gt[first].inverse() * gt[last]);
      const double d = 0.5 * (e(0, 0) + e(1, 1) + e(2, 2) - 1.0);
      r += std::acos(std::max(std::min(d, 1.0), -1.0)) / len;
      t += e.block<3, 1>(0, 3).norm() / len;
      ++n;
    }
  }
  return {100.0 * t / n, 100.0 * r / n * 180.0 / M_PI};
}

TEST(KittiMetric, MatchesTheDevkitOnTheFilesRawMatrices) {
  // Rotations as real result files hold them: 6 significant digits, so not exactly orthonormal.
  testing::TempDir dir;
  const std::vector<SE3> gt_poses = CurvyPath(400);
  std::vector<SE3> est_poses;
  for (size_t i = 0; i < gt_poses.size(); ++i) {
    est_poses.push_back(SE3(gt_poses[i].rotation() * SO3::Exp(Vec3(0, 2e-4 * i, 0)), gt_poses[i].translation() * 1.01));
  }
  const auto write = [&](const std::vector<SE3>& poses, const std::string& name) {
    std::ostringstream out;
    out << std::setprecision(6);
    for (const SE3& p : poses) {
      const Mat34 m = p.matrix3x4();
      for (int k = 0; k < 12; ++k) out << (k ? " " : "") << m(k / 4, k % 4);
      out << "\n";
    }
    return dir.Write(name, out.str());
  };
  const Trajectory est = ReadKittiTrajectory(write(est_poses, "est.txt"));
  const Trajectory gt = ReadKittiTrajectory(write(gt_poses, "gt.txt"));
  std::vector<Mat4> est_raw, gt_raw;
  for (const auto& [trajectory, raw] : {std::pair{&est, &est_raw}, std::pair{&gt, &gt_raw}}) {
    for (const StampedPose& p : *trajectory) {
      ASSERT_TRUE(p.raw.has_value());
      Mat4 m = Mat4::Identity();
      m.topRows<3>() = *p.raw;
      raw->push_back(m);
    }
  }
  const auto [t_ref, r_ref] = DevkitReference(est_raw, gt_raw);
  const KittiResult result = EvaluateKitti(PairByIndex(est, gt, "est.txt", "gt.txt"));
  ASSERT_TRUE(result.valid());
  EXPECT_NEAR(result.t_rel_percent, t_ref, 1e-12 * t_ref);
  EXPECT_NEAR(result.r_rel_deg_per_100m, r_ref, 1e-12 * r_ref);
  // The re-orthonormalized poses give another r_rel in the digits the devkit prints: the test can tell.
  std::vector<SE3> est_read, gt_read;
  for (const StampedPose& p : est) est_read.push_back(p.world_from_cam);
  for (const StampedPose& p : gt) gt_read.push_back(p.world_from_cam);
  const KittiResult orthonormal = EvaluateKitti(Pairs(est_read, gt_read));
  EXPECT_GT(std::abs(orthonormal.r_rel_deg_per_100m - r_ref), 1e-9);
}

TEST(Ate, AlignmentsRecoverKnownRigidAndSimilarityTransforms) {
  const std::vector<SE3> gt = CurvyPath(300);
  const Sim3 similarity(0.37, RotationFromEuler(Vec3(0.3, -1.1, 2.0)), Vec3(12, -4, 30));
  const Sim3 rigid(1.0, RotationFromEuler(Vec3(-0.2, 0.4, 0.9)), Vec3(-3, 2, 1));
  // Estimates expressed in another world frame: est = T^-1 applied to gt.
  const PosePairs sim_pairs = Pairs(TransformPoses(similarity.inverse(), gt), gt);
  const PosePairs rigid_pairs = Pairs(TransformPoses(rigid.inverse(), gt), gt);

  const AteResult sim = EvaluateAte(sim_pairs, Alignment::kSim3);
  EXPECT_MATRIX_NEAR(sim.gt_from_est.matrix(), similarity.matrix(), 1e-9);
  EXPECT_NEAR(sim.scale, 0.37, 1e-9);
  EXPECT_LT(sim.translation.max, 1e-9);

  const AteResult se3 = EvaluateAte(rigid_pairs, Alignment::kSE3);
  EXPECT_MATRIX_NEAR(se3.gt_from_est.matrix(), rigid.matrix(), 1e-9);
  EXPECT_LT(se3.translation.max, 1e-9);
  // Without alignment the error is the displacement of the frames; SE(3) cannot fix a scale.
  EXPECT_GT(EvaluateAte(rigid_pairs, Alignment::kNone).translation.rmse, 1.0);
  EXPECT_GT(EvaluateAte(sim_pairs, Alignment::kSE3).translation.rmse, 1.0);
  // Aligning on the first 20 poses only recovers the same exact transform.
  EXPECT_MATRIX_NEAR(EvaluateAte(sim_pairs, Alignment::kSim3, 20).gt_from_est.matrix(), similarity.matrix(), 1e-9);
}

TEST(Ate, StatisticsOfAKnownOffset) {
  std::vector<SE3> gt = StraightLine(4, 1.0), est = gt;
  for (size_t i = 0; i < est.size(); ++i) est[i].translation().x() += static_cast<double>(i);  // Errors 0, 1, 2, 3.
  const AteResult ate = EvaluateAte(Pairs(est, gt), Alignment::kNone);
  EXPECT_DOUBLE_EQ(ate.translation.mean, 1.5);
  EXPECT_DOUBLE_EQ(ate.translation.median, 1.5);
  EXPECT_DOUBLE_EQ(ate.translation.max, 3.0);
  EXPECT_DOUBLE_EQ(ate.translation.rmse, std::sqrt(14.0 / 4));
}

TEST(Rpe, PerMetresAndFrames) {
  const std::vector<SE3> gt = StraightLine(101, 0.5);
  std::vector<SE3> est;
  for (const SE3& p : gt) est.push_back(SE3(SO3(), 1.1 * p.translation()));
  const RpeResult metres = EvaluateRpeMetres(Pairs(est, gt), 10.0);  // 20 frames apart: 10 m vs 11 m.
  EXPECT_NEAR(metres.translation.rmse, 1.0, 1e-9);
  EXPECT_EQ(metres.translation.count, 81u);
  const RpeResult frames = EvaluateRpeFrames(Pairs(est, gt), 4);
  EXPECT_NEAR(frames.translation.mean, 0.2, 1e-9);
  EXPECT_THROW_WITH(EvaluateRpeFrames(Pairs(est, gt), 500), DataError, "no pose pair that far apart");
}

TEST(Pairing, IndexNeedsEqualLengthsAndTimestampsNeedOverlap) {
  Trajectory a, b;
  for (int i = 0; i < 10; ++i) a.push_back({0.1 * i, SE3()});
  for (int i = 0; i < 9; ++i) b.push_back({0.1 * i, SE3()});
  EXPECT_THROW_WITH(PairByIndex(a, b, "est.txt", "gt.txt"), DataError, "est.txt has 10 poses and gt.txt has 9");

  // Ground truth at 200 Hz starting 100 s later; estimate at 10 Hz with two frames missing.
  Trajectory est, gt;
  for (int i = 0; i < 20; ++i) {
    if (i == 5 || i == 6) continue;
    est.push_back({0.1 * i, SE3(SO3(), Vec3(i, 0, 0))});
  }
  for (int i = 0; i < 400; ++i) gt.push_back({100.0 + 0.005 * i + 0.001, SE3(SO3(), Vec3(0.05 * i, 0, 0))});
  EXPECT_THROW_WITH(PairByTimestamp(est, gt, 0.01, 0.0, "est.txt", "gt.txt"), DataError, "no timestamps of est.txt");
  const PosePairs pairs = PairByTimestamp(est, gt, 0.003, 100.0, "est.txt", "gt.txt");
  ASSERT_EQ(pairs.estimate.size(), 18u);
  for (size_t i = 0; i < pairs.estimate.size(); ++i) {
    EXPECT_NEAR(pairs.ground_truth[i].translation().x(), pairs.estimate[i].translation().x() + 0.0, 1e-9);
  }
}

TEST(Plot, TicksAndSvg) {
  EXPECT_EQ(NiceTicks(0, 10, 5), (std::vector<double>{0, 2, 4, 6, 8, 10}));
  // Span 0.055 / 5 = 0.011 -> step 0.02 (1-2-5), ticks inside the range.
  const std::vector<double> ticks = NiceTicks(-0.013, 0.042, 5);
  ASSERT_EQ(ticks.size(), 3u);
  EXPECT_NEAR(ticks[0], 0.0, 1e-12);
  EXPECT_NEAR(ticks[2], 0.04, 1e-12);
  PlotSpec spec;
  spec.title = "a <b>";
  PlotSeries line = Series("line", {31, 119, 180});
  line.x = {0, 1, 2};
  line.y = {0, 1, 4};
  spec.series.push_back(line);
  // Coloured per point and markers: a line per segment, a dot per point.
  PlotSeries coloured = Series("coloured", {0, 0, 0});
  coloured.x = {0, 1, 2};
  coloured.y = {1, 2, 3};
  coloured.colours = {ScaleColour(0), ScaleColour(0.5), ScaleColour(1)};
  PlotSeries dots = Series("dots", {9, 9, 9});
  dots.markers = true;
  dots.x = {0, 2};
  dots.y = {0, 4};
  spec.series.push_back(coloured);
  spec.series.push_back(dots);
  const std::string svg = RenderSvg(spec);
  EXPECT_NE(svg.find("<polyline"), std::string::npos);
  EXPECT_NE(svg.find("a &lt;b&gt;"), std::string::npos);
  EXPECT_NE(svg.find("stroke=\"rgb(254,224,144)\""), std::string::npos);  // Segment 1: ScaleColour(0.5).
  EXPECT_NE(svg.find("stroke=\"rgb(165,0,38)\""), std::string::npos);     // ScaleColour(1): red.
  size_t circles = 0;
  for (size_t at = svg.find("fill=\"rgb(9,9,9)\""); at != std::string::npos;
       at = svg.find("fill=\"rgb(9,9,9)\"", at + 1))
    ++circles;
  EXPECT_EQ(circles, 3u);  // Two dots and the legend's.
  testing::TempDir dir;
  WritePlot(spec, dir.File("p"));
  EXPECT_TRUE(std::filesystem::file_size(dir.File("p.png")) > 1000);
}

}  // namespace
}  // namespace d3vo

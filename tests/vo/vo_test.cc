// The VO's front end: residual Jacobians against an analytic image, pixel selection, and the
// coarse tracker recovering known motion on rendered frames.
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>
#include <memory>
#include <random>

#include "common/error.h"
#include "tests/test_util.h"
#include "tests/vo/analytic_image.h"
#include "tools/synth/sequence.h"
#include "vo/coarse_tracker.h"
#include "vo/frame.h"
#include "vo/photometric.h"
#include "vo/pixel_selector.h"

namespace d3vo {
namespace {

using testing::AnalyticImage;
double Analytic(double x, double y) { return testing::AnalyticIntensity(x, y); }

// The residual with the analytic image in place of the interpolated one.
double AnalyticResidual(const PinholeCamera& cam, const SE3& t_th, const Vec3& ray, double idepth, double host,
                        const AffineBrightness& ab) {
  const Vec3 x = t_th * (ray / idepth);
  const double u = cam.fx() * x.x() / x.z() + cam.cx(), v = cam.fy() * x.y() / x.z() + cam.cy();
  return Analytic(u, v) - (std::exp(ab.a) * host + ab.b);
}

TEST(PhotometricResidual, JacobiansMatchCentralDifferences) {
  const PinholeCamera cam(180, 175, 99.5, 74.5, 200, 150);
  const Frame target(1, 0.0, AnalyticImage(200, 150), CameraPyramid(cam, 1));
  std::mt19937_64 rng = testing::SeededRng();
  std::uniform_real_distribution<double> u(-1, 1);
  int checked = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const SE3 t_th(SO3::Exp(Vec3(u(rng), u(rng), u(rng)) * 0.05), Vec3(u(rng), u(rng), u(rng)) * 0.2);
    const Vec3 ray = cam.Ray(Vec2(60 + 80 * (0.5 + 0.5 * u(rng)), 40 + 70 * (0.5 + 0.5 * u(rng))));
    const double idepth = 0.2 + 0.3 * (0.5 + 0.5 * u(rng));
    const AffineBrightness ab{0.1 * u(rng), 5 * u(rng)};
    const double host = 100 + 50 * u(rng);
    PixelResidual res;
    if (!EvaluatePixelResidual(cam, target.level(0), t_th.rotation().matrix(), t_th.translation(), ray, idepth, host,
                               ab, true, &res, 3.0)) {
      continue;
    }
    ++checked;
    EXPECT_NEAR(res.r, AnalyticResidual(cam, t_th, ray, idepth, host, ab), 0.2);
    const double eps = 1e-5;
    for (int k = 0; k < 6; ++k) {
      Vec6 d = Vec6::Zero();
      d(k) = eps;
      const double numeric = (AnalyticResidual(cam, SE3::Exp(d) * t_th, ray, idepth, host, ab) -
                              AnalyticResidual(cam, SE3::Exp(-d) * t_th, ray, idepth, host, ab)) /
                             (2 * eps);
      // Central-difference image gradients vs the exact derivative: about 1% apart on this image.
      EXPECT_NEAR(res.d_xi(k), numeric, 0.02 * std::abs(numeric) + 0.5) << "xi " << k;
    }
    const double numeric_d = (AnalyticResidual(cam, t_th, ray, idepth + eps, host, ab) -
                              AnalyticResidual(cam, t_th, ray, idepth - eps, host, ab)) /
                             (2 * eps);
    EXPECT_NEAR(res.d_idepth, numeric_d, 0.02 * std::abs(numeric_d) + 0.5);
    const AffineBrightness a_plus{ab.a + eps, ab.b}, a_minus{ab.a - eps, ab.b};
    EXPECT_NEAR(res.d_a,
                (AnalyticResidual(cam, t_th, ray, idepth, host, a_plus) -
                 AnalyticResidual(cam, t_th, ray, idepth, host, a_minus)) /
                    (2 * eps),
                1e-4);
    EXPECT_DOUBLE_EQ(res.d_b, -1.0);
  }
  EXPECT_GT(checked, 25);
}

// The residual as a function of absolute host / target parameters, on the analytic image.
double AbsoluteResidual(const PinholeCamera& cam, const SE3& host_cw, const SE3& target_cw, double ah, double bh,
                        double at, double bt, const Vec3& ray, double idepth, double host) {
  return AnalyticResidual(cam, target_cw * host_cw.inverse(), ray, idepth, host,
                          AffineBrightness::Relative(ah, bh, at, bt));
}

TEST(PhotometricResidual, AbsoluteJacobiansMatchCentralDifferences) {
  const PinholeCamera cam(180, 175, 99.5, 74.5, 200, 150);
  const Frame target(1, 0.0, AnalyticImage(200, 150), CameraPyramid(cam, 1));
  std::mt19937_64 rng = testing::SeededRng();
  std::uniform_real_distribution<double> u(-1, 1);
  int checked = 0;
  for (int trial = 0; trial < 30; ++trial) {
    const SE3 host(SO3::Exp(Vec3(u(rng), u(rng), u(rng)) * 0.1), Vec3(u(rng), u(rng), u(rng)));
    const SE3 target_cw = SE3(SO3::Exp(Vec3(u(rng), u(rng), u(rng)) * 0.03), Vec3(u(rng), u(rng), u(rng)) * 0.1) * host;
    const double ah = 0.1 * u(rng), bh = 5 * u(rng), at = 0.1 * u(rng), bt = 5 * u(rng);
    const Vec3 ray = cam.Ray(Vec2(70 + 60 * (0.5 + 0.5 * u(rng)), 50 + 50 * (0.5 + 0.5 * u(rng))));
    const double idepth = 0.3, intensity = 120 + 40 * u(rng);
    const SE3 t_th = target_cw * host.inverse();
    const AffineBrightness rel = AffineBrightness::Relative(ah, bh, at, bt);
    PixelResidual res;
    if (!EvaluatePixelResidual(cam, target.level(0), t_th.rotation().matrix(), t_th.translation(), ray, idepth,
                               intensity, rel, true, &res, 3.0)) {
      continue;
    }
    ++checked;
    Eigen::Matrix<double, 1, 8> j_host, j_target;
    AbsoluteJacobians(res, t_th.Adjoint(), rel.a, intensity, bh, &j_host, &j_target);
    const double eps = 1e-5;
    for (int k = 0; k < 8; ++k) {
      const auto at_delta = [&](double s, bool move_host) {
        Vec6 d = Vec6::Zero();
        double da = 0, db = 0;
        if (k < 6) d(k) = s;
        if (k == 6) da = s;
        if (k == 7) db = s;
        const SE3 h = move_host ? SE3::Exp(d) * host : host;
        const SE3 t = move_host ? target_cw : SE3::Exp(d) * target_cw;
        return AbsoluteResidual(cam, h, t, ah + (move_host ? da : 0), bh + (move_host ? db : 0),
                                at + (move_host ? 0 : da), bt + (move_host ? 0 : db), ray, idepth, intensity);
      };
      const double num_host = (at_delta(eps, true) - at_delta(-eps, true)) / (2 * eps);
      const double num_target = (at_delta(eps, false) - at_delta(-eps, false)) / (2 * eps);
      EXPECT_NEAR(j_host(k), num_host, 0.02 * std::abs(num_host) + 0.5) << "host " << k;
      EXPECT_NEAR(j_target(k), num_target, 0.02 * std::abs(num_target) + 0.5) << "target " << k;
    }
  }
  EXPECT_GT(checked, 15);
}

TEST(PhotometricResidual, AffineRelativeParametersCancelTheExposure) {
  // I_k = g_k R + c_k has absolute parameters (ln g_k, c_k); the relative ones map I_h to I_t.
  const double gh = 1.3, ch = 8, gt = 0.7, ct = -5, radiance = 90;
  const AffineBrightness rel = AffineBrightness::Relative(std::log(gh), ch, std::log(gt), ct);
  EXPECT_NEAR(std::exp(rel.a) * (gh * radiance + ch) + rel.b, gt * radiance + ct, 1e-9);
}

TEST(PhotometricResidual, PointsAtInfinityHaveRotationJacobiansOnly) {
  const PinholeCamera cam(180, 175, 99.5, 74.5, 200, 150);
  const Frame target(1, 0.0, AnalyticImage(200, 150), CameraPyramid(cam, 1));
  PixelResidual res;
  ASSERT_TRUE(EvaluatePixelResidual(cam, target.level(0), Mat3::Identity(), Vec3(0.3, 0, 0), cam.Ray(Vec2(90, 70)), 0.0,
                                    100.0, AffineBrightness(), true, &res));
  EXPECT_MATRIX_NEAR(res.d_xi.head<3>(), Eigen::RowVector3d::Zero(), 1e-12);
  EXPECT_GT(res.d_xi.tail<3>().norm(), 1.0);
  EXPECT_TRUE(std::isfinite(res.d_idepth));
}

// ---------------------------------------------------------------- rendered frames

struct RenderedPair {
  std::unique_ptr<SyntheticSequence> seq;
  std::shared_ptr<Frame> ref, cur;
  SyntheticFrame ref_frame, cur_frame;
  std::vector<PinholeCamera> cameras;
};

RenderedPair Render(SynthScene scene, size_t ref, size_t cur, int levels) {
  SynthOptions o;
  o.scene = scene;
  o.frames = static_cast<int>(cur) + 1;
  o.phenomena = Phenomena::Preset("none");
  o.phenomena.exposure = 1.0;
  o.width = scene == SynthScene::kRoad ? 512 : 320;
  o.height = scene == SynthScene::kRoad ? 256 : 240;
  RenderedPair p;
  p.seq = std::make_unique<SyntheticSequence>(o, 7);
  p.cameras = CameraPyramid(p.seq->rig().left(), levels);
  p.ref_frame = p.seq->Render(ref, false);
  p.cur_frame = p.seq->Render(cur, false);
  p.ref = std::make_shared<Frame>(0, p.ref_frame.time, p.ref_frame.left_grey, p.cameras);
  p.cur = std::make_shared<Frame>(1, p.cur_frame.time, p.cur_frame.left_grey, p.cameras);
  return p;
}

std::vector<TrackPoint> PointsWithTrueDepth(const Frame& frame, const GreyImage& depth, int count) {
  PixelSelectorOptions o;
  o.target_points = count;
  std::vector<TrackPoint> points;
  for (const SelectedPixel& s : SelectPixels(frame, o)) {
    const float z = depth.at(static_cast<int>(s.uv.x()), static_cast<int>(s.uv.y()));
    if (z > 0) points.push_back({s.uv, 1.0 / z});
  }
  return points;
}

// A frame's levels hold the image and exactly ComputeGradients' gradients, borders included (one
// pass of its own computes them), also for one-pixel-wide and one-row images.
TEST(Frame, LevelsHoldTheImageAndComputeGradientsValues) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> grey(0.0f, 255.0f);
  for (const auto& [w, h] : {std::pair<int, int>{37, 23}, {1, 9}, {9, 1}}) {
    GreyImage image(w, h);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) image.at(x, y) = grey(rng);
    const Frame frame(0, 0.0, image, {PinholeCamera(20, 20, w / 2.0, h / 2.0, w, h)});
    GreyImage gx, gy;
    ComputeGradients(image, &gx, &gy);
    const GradientImage& level = frame.level(0);
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        ASSERT_EQ(level.at(x, y, 0), image.at(x, y)) << w << "x" << h << " at " << x << "," << y;
        ASSERT_EQ(level.at(x, y, 1), gx.at(x, y)) << w << "x" << h << " at " << x << "," << y;
        ASSERT_EQ(level.at(x, y, 2), gy.at(x, y)) << w << "x" << h << " at " << x << "," << y;
      }
    }
  }
}

TEST(PixelSelector, ReachesTheTargetAndSpreadsOverTheImage) {
  const RenderedPair p = Render(SynthScene::kRoad, 0, 1, 4);
  PixelSelectorOptions o;
  o.target_points = 2000;
  const std::vector<SelectedPixel> picks = SelectPixels(*p.ref, o);
  EXPECT_GT(picks.size(), 1500u);
  EXPECT_LE(picks.size(), 2000u);
  const int w = p.ref->camera(0).width(), h = p.ref->camera(0).height();
  std::vector<int> cells(8 * 4, 0);
  std::vector<float> texture(8 * 4, 0.0f);  // Strongest gradient per cell: the sky has none.
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      float& t = texture[(y * 4 / h) * 8 + x * 8 / w];
      t = std::max(t, std::hypot(p.ref->level(0).at(x, y, 1), p.ref->level(0).at(x, y, 2)));
    }
  }
  for (const SelectedPixel& s : picks) {
    EXPECT_GE(s.uv.x(), o.border);
    EXPECT_LT(s.uv.x(), w - o.border);
    EXPECT_GE(s.uv.y(), o.border);
    EXPECT_LT(s.uv.y(), h - o.border);
    ++cells[static_cast<int>(s.uv.y() * 4 / h) * 8 + static_cast<int>(s.uv.x() * 8 / w)];
  }
  for (int c = 0; c < 32; ++c) {
    if (texture[c] > 30) {
      EXPECT_GT(cells[c], 0) << "a textured cell without points: " << c;
    }
  }
  // Deterministic.
  const std::vector<SelectedPixel> again = SelectPixels(*p.ref, o);
  ASSERT_EQ(again.size(), picks.size());
  for (size_t i = 0; i < picks.size(); ++i) EXPECT_EQ(again[i].uv, picks[i].uv);
  o.target_points = 500;
  EXPECT_NEAR(static_cast<double>(SelectPixels(*p.ref, o).size()), 500.0, 125.0);
}

void ExpectTracks(SynthScene s, size_t ref, size_t cur, double max_translation_error,
                  double max_rotation_error_deg) {
  const std::string scene = EnumName(s);
  const RenderedPair p = Render(s, ref, cur, 4);
  CoarseTracker tracker(TrackerOptions{});
  tracker.SetReference(p.ref, PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000));
  const SE3 truth = p.cur_frame.world_from_left.inverse() * p.ref_frame.world_from_left;
  // Start from rest: the tracker must find the whole motion.
  const TrackResult r = tracker.Track(*p.cur, {SE3()});
  ASSERT_EQ(r.status, TrackResult::Status::kOk) << scene << ": " << r.reason << " rmse " << r.rmse;
  const SE3 error = r.cur_from_ref * truth.inverse();
  EXPECT_LT(error.translation().norm(), max_translation_error)
      << scene << " moved " << truth.translation().norm() << " m";
  EXPECT_LT(RotationAngle(error.rotation()) * 180 / M_PI, max_rotation_error_deg) << scene;
  const FrameExposure er = p.ref_frame.exposure, ec = p.cur_frame.exposure;
  const AffineBrightness expected =
      AffineBrightness::Relative(std::log(er.left_gain), er.left_bias, std::log(ec.left_gain), ec.left_bias);
  // Gain and bias trade off over the intensities a pair shows, and bilinear lookups in the target
  // (host pixels are exact) flatten contrast a little, which biases the gain low by a few percent:
  // check both loosely here; RecoversAPureExposureChangeExactly checks them without interpolation.
  EXPECT_NEAR(r.affine.a, expected.a, 0.05) << scene;
  EXPECT_NEAR(std::exp(r.affine.a) * 128 + r.affine.b, std::exp(expected.a) * 128 + expected.b, 3.0) << scene;
  // The optimum is at least as good as the truth (selected pixels sit on edges, hence the RMSE).
  const CoarseTracker::LevelSystem at_truth = tracker.Linearize(*p.cur, 0, truth, expected, false);
  const CoarseTracker::LevelSystem at_result = tracker.Linearize(*p.cur, 0, r.cur_from_ref, r.affine, false);
  EXPECT_LE(at_result.cost / at_result.residuals, 1.001 * at_truth.cost / at_truth.residuals) << scene;
  EXPECT_LT(r.rmse, 12.0) << scene;
}

// The tracker's four-lane single-precision normal equations agree with a plain double sum over
// the same residuals (vo/photometric.h's EvaluatePixelResidual): counts, cost, gradient and
// matrix, at a pose off the optimum (Huber and outlier residuals among them), with a point at the
// image edge so that the residual count is not a multiple of four.
TEST(CoarseTracker, NormalEquationsMatchADoubleSum) {
  const RenderedPair p = Render(SynthScene::kRoad, 10, 11, 4);
  // Points of the image's middle (the last group of four, the right-most point's, lands inside the
  // next image), and one whose pattern has a pixel left of the image: 7 entries, so that the count
  // is not a multiple of four.
  const int width = p.ref->camera(0).width(), height = p.ref->camera(0).height();
  std::vector<TrackPoint> points;
  for (const TrackPoint& tp : PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000)) {
    if (tp.uv.x() > 0.3 * width && tp.uv.x() < 0.6 * width && tp.uv.y() > 0.3 * height && tp.uv.y() < 0.7 * height) {
      points.push_back(tp);
    }
  }
  ASSERT_GT(points.size(), 100u);
  points.push_back({Vec2(1, height / 2), 0.05});
  TrackerOptions options;
  CoarseTracker tracker(options);
  tracker.SetReference(p.ref, points);
  const SE3 truth = p.cur_frame.world_from_left.inverse() * p.ref_frame.world_from_left;
  const SE3 at = SE3::Exp((Vec6() << 0.02, -0.01, 0.05, 0.002, -0.003, 0.001).finished()) * truth;
  const AffineBrightness affine{0.05, -3.0};
  const CoarseTracker::LevelSystem s = tracker.Linearize(*p.cur, 0, at, affine, true);

  const PinholeCamera& cam = p.ref->camera(0);
  const GradientImage& host = p.ref->level(0);
  const Mat3 r_th = at.rotation().matrix();
  const double outlier_cost = HuberCost(options.outlier_threshold, options.huber);
  Eigen::Matrix<double, 8, 8> h = Eigen::Matrix<double, 8, 8>::Zero();
  Eigen::Matrix<double, 8, 1> g = Eigen::Matrix<double, 8, 1>::Zero();
  double cost = 0.0;
  int residuals = 0, inliers = 0, entries = 0;
  for (const TrackPoint& tp : points) {
    for (int k = 0; k < kPatternSize; ++k) {
      const Vec2 q = tp.uv + Vec2(kPattern[k][0], kPattern[k][1]);
      Vec3f host_sample;
      if (!SampleIntensityAndGradient(host, q.x(), q.y(), &host_sample)) continue;
      ++entries;
      PixelResidual res;
      if (!EvaluatePixelResidual(cam, p.cur->level(0), r_th, at.translation(), cam.Ray(q), tp.idepth,
                                 host_sample[0], affine, true, &res, 2.0)) {
        continue;
      }
      ++residuals;
      const double weight = static_cast<float>(GradientWeight(host_sample[1], host_sample[2], options.gradient_weight));
      if (std::abs(res.r) > options.outlier_threshold) {
        cost += weight * outlier_cost;
        continue;
      }
      ++inliers;
      cost += weight * HuberCost(res.r, options.huber);
      Eigen::Matrix<double, 8, 1> j;
      j << res.d_xi.transpose(), res.d_a, res.d_b;
      const double w = weight * HuberWeight(res.r, options.huber);
      h += w * j * j.transpose();
      g += w * res.r * j;
    }
  }
  ASSERT_NE(entries % 4, 0);
  EXPECT_EQ(s.residuals, residuals);
  EXPECT_EQ(s.inliers, inliers);
  EXPECT_GT(residuals - inliers, 0) << "no outliers at this pose";
  EXPECT_NEAR(s.cost, cost, 1e-4 * cost);
  const double g_scale = g.cwiseAbs().maxCoeff(), h_scale = h.cwiseAbs().maxCoeff();
  for (int c = 0; c < 8; ++c) {
    EXPECT_NEAR(s.g(c), g(c), 1e-4 * g_scale) << c;
    for (int r = 0; r < 8; ++r) EXPECT_NEAR(s.h(r, c), h(r, c), 1e-4 * h_scale) << r << "," << c;
  }
}

// Above the finest level each pixel the patterns cover is sampled once (DSO's coarse depth maps):
// at the coarsest level there are no more residuals than pixels, where 8 per point would count
// each pixel several times; the finest level keeps every point's pattern.
TEST(CoarseTracker, CoarseLevelsSampleEachCoveredPixelOnce) {
  const RenderedPair p = Render(SynthScene::kRoad, 10, 11, 4);
  const std::vector<TrackPoint> points = PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000);
  const int coarsest = p.ref->num_levels() - 1;
  const int pixels = p.ref->level(coarsest).width() * p.ref->level(coarsest).height();
  TrackerOptions merged, unmerged;
  merged.coarse_pattern_pixels = unmerged.coarse_pattern_pixels = {8};
  unmerged.merge_coarse_pixels = false;
  CoarseTracker a(merged), b(unmerged);
  a.SetReference(p.ref, points);
  b.SetReference(p.ref, points);
  const auto count = [&](const CoarseTracker& t, int level) {
    return t.Linearize(*p.ref, level, SE3(), AffineBrightness(), false).residuals;
  };
  EXPECT_LE(count(a, coarsest), pixels);
  EXPECT_GT(count(b, coarsest), pixels) << "the test needs overlapping patterns";
  EXPECT_EQ(count(a, 0), count(b, 0));
  // At the reference itself (no motion) every sampled pixel matches exactly.
  EXPECT_NEAR(a.Linearize(*p.ref, coarsest, SE3(), AffineBrightness(), false).cost, 0.0, 1e-6);
}

// coarse_pattern_pixels: each point samples 8, 5 or 1 pixels of its pattern at the levels above the
// finest (unmerged, the counts are exactly in that ratio but for pixels that fall off the image);
// the finest level keeps the whole pattern whatever it says.
TEST(CoarseTracker, CoarseLevelsSampleTheConfiguredPartOfThePattern) {
  const RenderedPair p = Render(SynthScene::kRoad, 10, 11, 4);
  const std::vector<TrackPoint> points = PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000);
  std::map<int, std::vector<int>> counts;  // Pixels per point -> residuals per level.
  for (const int n : {8, 5, 1}) {
    TrackerOptions o;
    o.merge_coarse_pixels = false;
    o.coarse_pattern_pixels = {n};
    CoarseTracker t(o);
    t.SetReference(p.ref, points);
    for (int level = 0; level < p.ref->num_levels(); ++level) {
      counts[n].push_back(t.Linearize(*p.ref, level, SE3(), AffineBrightness(), false).residuals);
    }
  }
  EXPECT_EQ(counts[5][0], counts[8][0]);
  EXPECT_EQ(counts[1][0], counts[8][0]);
  for (int level = 1; level < p.ref->num_levels(); ++level) {
    SCOPED_TRACE(level);
    EXPECT_NEAR(counts[5][level], counts[8][level] * 5.0 / 8.0, 0.03 * counts[8][level]);
    EXPECT_NEAR(counts[1][level], counts[8][level] / 8.0, 0.03 * counts[8][level]);
  }
  // One count per level, the last repeating: {5, 1} is 5 at level 1 and 1 above.
  TrackerOptions o;
  o.merge_coarse_pixels = false;
  o.coarse_pattern_pixels = {5, 1};
  CoarseTracker t(o);
  t.SetReference(p.ref, points);
  EXPECT_EQ(t.Linearize(*p.ref, 1, SE3(), AffineBrightness(), false).residuals, counts[5][1]);
  EXPECT_EQ(t.Linearize(*p.ref, 2, SE3(), AffineBrightness(), false).residuals, counts[1][2]);
  o.coarse_pattern_pixels = {3};
  EXPECT_THROW(o.Check("tracker"), ConfigError);
}

// The default coarse pattern (5 pixels) keeps the whole pattern's convergence basin: from rest it
// finds a road motion of 2.7 m and a room motion of 13 cm, as 8 pixels do. (With the centre alone
// at level 2 and above, measured: the basin ends below 2.7 m on the road and at 11 cm in the room.)
TEST(CoarseTracker, TheDefaultCoarsePatternKeepsTheConvergenceBasin) {
  for (const auto& [scene, cur] : {std::pair<SynthScene, size_t>{SynthScene::kRoad, 13}, {SynthScene::kRoom, 18}}) {
    const RenderedPair p = Render(scene, 10, cur, 4);
    const SE3 truth = p.cur_frame.world_from_left.inverse() * p.ref_frame.world_from_left;
    for (const std::vector<int>& pattern : {std::vector<int>{8}, TrackerOptions().coarse_pattern_pixels}) {
      TrackerOptions o;
      o.coarse_pattern_pixels = pattern;
      CoarseTracker tracker(o);
      tracker.SetReference(p.ref, PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000));
      const TrackResult r = tracker.Track(*p.cur, {SE3()});
      ASSERT_EQ(r.status, TrackResult::Status::kOk) << EnumName(scene) << ": " << r.reason;
      EXPECT_LT((r.cur_from_ref * truth.inverse()).translation().norm(), 0.05 * truth.translation().norm())
          << EnumName(scene) << ", " << pattern.front() << " pixels, moved " << truth.translation().norm() << " m";
    }
  }
}

TEST(CoarseTracker, RecoversRoadMotionFromRest) { ExpectTracks(SynthScene::kRoad, 10, 11, 0.01, 0.05); }
TEST(CoarseTracker, RecoversRoomMotionFromRest) { ExpectTracks(SynthScene::kRoom, 10, 12, 0.005, 0.1); }

// How far (metres) tracking from rest lands from p's true motion with these points and options.
double TrackingErrorFromRest(const RenderedPair& p, const std::vector<TrackPoint>& points, const TrackerOptions& o) {
  CoarseTracker tracker(o);
  tracker.SetReference(p.ref, points);
  const TrackResult r = tracker.Track(*p.cur, {SE3()});
  EXPECT_EQ(r.status, TrackResult::Status::kOk) << r.reason;
  const SE3 truth = p.cur_frame.world_from_left.inverse() * p.ref_frame.world_from_left;
  return (r.cur_from_ref * truth.inverse()).translation().norm();
}

// D3VO's deep-uncertainty weight: a third of the points with depth 15% too far (too little for the
// robust weights to reject) but a large Sigma (as a network's uncertainty marks its mistakes) pull
// the pose off; weighted by alpha^2 / (alpha^2 + Sigma^2) they barely matter.
TEST(CoarseTracker, UncertaintyWeightsDiscountPointsWithWrongDepth) {
  const RenderedPair p = Render(SynthScene::kRoad, 10, 12, 4);
  std::vector<TrackPoint> points = PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000);
  for (size_t i = 0; i < points.size(); ++i) {
    const bool wrong = i % 3 == 0;
    if (wrong) points[i].idepth /= 1.15;
    points[i].uncertainty = wrong ? 0.15f : 0.01f;
  }
  const SE3 truth = p.cur_frame.world_from_left.inverse() * p.ref_frame.world_from_left;
  const auto error = [&](double alpha) {
    TrackerOptions o;
    o.uncertainty_alpha = alpha;
    return TrackingErrorFromRest(p, points, o);
  };
  const double plain = error(0.0), weighted = error(0.05);
  EXPECT_LT(weighted, 0.5 * plain) << "moved " << truth.translation().norm() << " m";
  EXPECT_LT(weighted, 0.02);
}

// With the uncertainty weight the gradient weight stays (tracker.uncertainty_with_gradient_weight):
// points on the strongest edges with depth 15% too far and a Sigma as small as everyone's pull the
// pose off when the uncertainty weight replaces the gradient weight; multiplied by it they matter
// little (a network's depth is least reliable on edges, which its uncertainty does not always say).
TEST(CoarseTracker, UncertaintyWeightKeepsTheGradientWeight) {
  const RenderedPair p = Render(SynthScene::kRoad, 10, 12, 4);
  std::vector<TrackPoint> points = PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000);
  std::vector<double> gradient;
  for (TrackPoint& tp : points) {
    Vec3f sample;
    ASSERT_TRUE(SampleIntensityAndGradient(p.ref->level(0), tp.uv.x(), tp.uv.y(), &sample));
    gradient.push_back(std::hypot(sample[1], sample[2]));
    tp.uncertainty = 0.02f;
  }
  std::vector<double> sorted = gradient;
  std::nth_element(sorted.begin(), sorted.begin() + 2 * sorted.size() / 3, sorted.end());
  const double strong = sorted[2 * sorted.size() / 3];
  for (size_t i = 0; i < points.size(); ++i) {
    if (gradient[i] >= strong) points[i].idepth /= 1.15;
  }
  const SE3 truth = p.cur_frame.world_from_left.inverse() * p.ref_frame.world_from_left;
  const auto error = [&](bool with_gradient) {
    TrackerOptions o;
    o.uncertainty_alpha = 0.05;
    o.uncertainty_with_gradient_weight = with_gradient;
    return TrackingErrorFromRest(p, points, o);
  };
  // Measured: 1.9 cm replaced, 1.5 cm multiplied (the selected pixels all have strong gradients,
  // so the gradient weight varies among them only about fourfold).
  const double replaced = error(false), product = error(true);
  EXPECT_LT(product, 0.85 * replaced) << "moved " << truth.translation().norm() << " m";
  EXPECT_TRUE(TrackerOptions{}.uncertainty_with_gradient_weight);
}

TEST(CoarseTracker, RecoversAPerturbedStartAndPicksTheBestHypothesis) {
  const RenderedPair p = Render(SynthScene::kRoad, 20, 22, 4);
  CoarseTracker tracker(TrackerOptions{});
  tracker.SetReference(p.ref, PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000));
  const SE3 truth = p.cur_frame.world_from_left.inverse() * p.ref_frame.world_from_left;
  Vec6 perturbation;
  perturbation << 0.2, -0.1, 0.3, 0.02, -0.015, 0.01;  // 39 cm and 1.5 degrees off.
  const SE3 bad(SO3::Exp(Vec3(0.3, 0.3, 0.3)), Vec3(3, 2, -4));
  const TrackResult r = tracker.Track(*p.cur, {bad, SE3::Exp(perturbation) * truth});
  ASSERT_EQ(r.status, TrackResult::Status::kOk) << r.reason;
  EXPECT_EQ(r.hypothesis, 1);
  EXPECT_LT((r.cur_from_ref * truth.inverse()).translation().norm(), 0.01);
  // Deterministic: the same bits again.
  const TrackResult again = tracker.Track(*p.cur, {bad, SE3::Exp(perturbation) * truth});
  EXPECT_EQ(again.cur_from_ref.matrix(), r.cur_from_ref.matrix());
}

// Track's order: tracked first; then, preferring near results, one near a start before one far
// from every start whatever their RMSE; then the lower RMSE (without the preference, always).
TEST(CoarseTracker, AResultFarFromEveryStartRanksBelowOneNearAStartWhenPreferred) {
  TrackResult ok_far, ok_near, lost;
  ok_far.status = ok_near.status = TrackResult::Status::kOk;
  lost.status = TrackResult::Status::kLost;
  ok_far.near_start = false, ok_far.rmse = 6.47;  // The zero-motion start slid along the wall ...
  ok_near.near_start = true, ok_near.rmse = 7.04;  // ... below constant velocity's RMSE.
  lost.near_start = true, lost.rmse = 1.0;
  EXPECT_TRUE(TrackResultRanksAbove(ok_near, ok_far, true));
  EXPECT_FALSE(TrackResultRanksAbove(ok_far, ok_near, true));
  EXPECT_TRUE(TrackResultRanksAbove(ok_far, ok_near, false));
  EXPECT_FALSE(TrackResultRanksAbove(ok_near, ok_far, false));
  EXPECT_TRUE(TrackResultRanksAbove(ok_far, lost, true));
  EXPECT_TRUE(TrackResultRanksAbove(ok_far, lost, false));
  TrackResult ok_near_lower = ok_near;
  ok_near_lower.rmse = 7.0;
  EXPECT_TRUE(TrackResultRanksAbove(ok_near_lower, ok_near, true));
  EXPECT_FALSE(TrackResultRanksAbove(ok_near, ok_near, true));
}

// The distance is to the nearest start, camera centres: a start 39 cm off that converges onto the
// truth, 1 cm from the other start, is near (a poor network pose converging onto constant
// velocity's is sound), so it stops the search as without a limit; when the truth is far from
// every start, the result is reported as far.
TEST(CoarseTracker, AResultNearAnyStartIsNearAndOneFarFromAllIsReported) {
  const RenderedPair p = Render(SynthScene::kRoad, 20, 22, 4);
  TrackerOptions given_only;  // The given starts alone (the fallback starts are tested below).
  given_only.fallback_levels = 0, given_only.rotation_search_degrees = 0;
  CoarseTracker tracker(given_only);
  tracker.SetReference(p.ref, PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000));
  const SE3 truth = p.cur_frame.world_from_left.inverse() * p.ref_frame.world_from_left;
  const SE3 far = SE3::Exp((Vec6() << 0.2, -0.1, 0.3, 0.02, -0.015, 0.01).finished()) * truth;
  const SE3 near = SE3::Exp((Vec6() << 0.005, 0.003, -0.006, 0.0005, 0, 0).finished()) * truth;
  const SE3 other = SE3::Exp((Vec6() << -0.25, 0.1, -0.2, -0.01, 0.02, 0).finished()) * truth;
  const TrackResult plain = tracker.Track(*p.cur, {far, near}, AffineBrightness(), 1e9);
  ASSERT_EQ(plain.status, TrackResult::Status::kOk) << plain.reason;
  EXPECT_EQ(plain.hypotheses_tried, 1);
  EXPECT_TRUE(plain.near_start);  // No limit: every result counts as near.
  const TrackResult limited = tracker.Track(*p.cur, {far, near}, AffineBrightness(), 1e9, nullptr, 0.1);
  ASSERT_EQ(limited.status, TrackResult::Status::kOk) << limited.reason;
  EXPECT_EQ(limited.hypotheses_tried, 1);
  EXPECT_EQ(limited.hypothesis, 0);
  EXPECT_TRUE(limited.near_start);
  EXPECT_LT(limited.start_distance, 0.03);
  EXPECT_LT((limited.cur_from_ref * truth.inverse()).translation().norm(), 0.01);
  // Both starts 30-40 cm from the truth: every result far. Reported, and the search stops at the
  // first good-enough one as without the limit; preferring near results it goes on through all,
  // then keeps the lowest RMSE as without the limit.
  const TrackResult first_far = tracker.Track(*p.cur, {far, other}, AffineBrightness(), 1e9, nullptr, 0.1);
  EXPECT_EQ(first_far.hypotheses_tried, 1);
  EXPECT_FALSE(first_far.near_start);
  EXPECT_GT(first_far.start_distance, 0.1);
  const TrackResult all_far = tracker.Track(*p.cur, {far, other}, AffineBrightness(), 1e9, nullptr, 0.1, NearPolicy::kPrefer);
  const TrackResult unlimited = tracker.Track(*p.cur, {far, other}, AffineBrightness(), 0.0);
  EXPECT_EQ(all_far.hypotheses_tried, 2);
  EXPECT_EQ(all_far.hypothesis, unlimited.hypothesis);
  EXPECT_EQ(all_far.cur_from_ref.matrix(), unlimited.cur_from_ref.matrix());
  EXPECT_FALSE(all_far.near_start);
  EXPECT_GT(all_far.start_distance, 0.1);
}

// A fast turn with no velocity known yet: the first two frames of a difficult room (seed 655, a
// drone yawing 3.3 degrees per frame in front of a brick wall), true depth. From rest the pyramid
// aligns the wall onto a neighbouring brick (the whole VO then ended 43% of the path off); the
// rotation search (pitch and yaw around the start, scored at the coarsest level) finds the turn,
// and its start wins. A turn within the basin stops at the given start (good enough).
TEST(CoarseTracker, TheRotationSearchFindsAFastTurnOnABrickWall) {
  SynthOptions o;
  o.scene = SynthScene::kRoom;
  o.variant = SceneVariant::kDifficult;
  o.frames = 2;
  const SyntheticSequence seq(o, 655);
  const std::vector<PinholeCamera> cameras = CameraPyramid(seq.rig().left(), 5);
  const SyntheticFrame f0 = seq.Render(0, false), f1 = seq.Render(1, false);
  const auto ref = std::make_shared<Frame>(0, f0.time, f0.left_grey, cameras);
  const Frame cur(1, f1.time, f1.left_grey, cameras);
  const std::vector<TrackPoint> points = PointsWithTrueDepth(*ref, f0.left_depth, 800);
  const SE3 truth = f1.world_from_left.inverse() * f0.world_from_left;
  const auto error = [&](const TrackResult& r) { return (r.cur_from_ref * truth.inverse()).translation().norm(); };
  TrackerOptions off;
  off.rotation_search_degrees = 0;
  CoarseTracker without(off), with(TrackerOptions{});
  without.SetReference(ref, points);
  with.SetReference(ref, points);
  const TrackResult plain = without.Track(cur, {SE3()});
  const TrackResult searched = with.Track(cur, {SE3()});
  std::cout << "turn of " << RotationAngle(truth.rotation()) * 180 / M_PI << " degrees from rest: " << error(plain)
            << " m off without the search (RMSE " << plain.rmse << "), " << error(searched) << " m with it (RMSE "
            << searched.rmse << ", " << searched.trials.size() << " starts)\n";
  EXPECT_GT(error(plain), 0.1);
  ASSERT_EQ(searched.status, TrackResult::Status::kOk) << searched.reason;
  EXPECT_LT(error(searched), 0.01);
  EXPECT_LT(searched.rmse, plain.rmse);
  EXPECT_EQ(searched.trials.at(searched.hypothesis).kind, StartKind::kRotationSearch);
  EXPECT_STREQ(StartKindName(searched.trials.at(searched.hypothesis).kind), "rotation search");
  // Started at the truth turned by half a degree: the given start is good enough, nothing else runs.
  const SE3 close = SE3(SO3::Exp(Vec3(0.0, 0.5 * M_PI / 180, 0.0)), Vec3::Zero()) * truth;
  const TrackResult direct = with.Track(cur, {close}, AffineBrightness(), 1.5 * searched.rmse);
  ASSERT_EQ(direct.status, TrackResult::Status::kOk) << direct.reason;
  EXPECT_EQ(direct.trials.size(), 1u);
  EXPECT_LT(error(direct), 0.01);
}

// Fine static texture under a large bright square (a moving object): the reference, and the
// current image with the camera still and the square `shift` pixels to the right.
GreyImage TextureUnderASquare(int width, int height, int shift) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> noise(-40.0f, 40.0f);
  GreyImage raw(width, height);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) raw.at(x, y) = 100.0f + noise(rng);
  }
  GreyImage out(width, height);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      float sum = 0.0f;  // A 2x2 box: texture a couple of pixels across.
      for (int dy = 0; dy <= 1; ++dy) {
        for (int dx = 0; dx <= 1; ++dx) sum += raw.at(std::min(x + dx, width - 1), std::min(y + dy, height - 1));
      }
      const bool square = std::abs(x - shift - width / 2) < 70 && std::abs(y - height / 2) < 70;
      out.at(x, y) = sum / 4.0f + (square ? 45.0f : 0.0f);
    }
  }
  return out;
}

// The coarse levels' minimum can be a wrong one where a large moving object dominates the blurred
// image: from the true start (no motion) the pyramid follows the square and the fine texture then
// holds the pose there; the same start over the two finest levels only keeps it (the square's
// residuals are outliers there), at the lower RMSE, and wins. Off, the track ends off.
TEST(CoarseTracker, TheFineLevelsFallbackKeepsAStartTheCoarseLevelsLeave) {
  const int width = 320, height = 240;
  const std::vector<PinholeCamera> cameras = CameraPyramid(PinholeCamera(250, 250, 159.5, 119.5, width, height), 4);
  const auto ref = std::make_shared<Frame>(0, 0.0, TextureUnderASquare(width, height, 0), cameras);
  const Frame cur(1, 0.05, TextureUnderASquare(width, height, 12), cameras);
  std::vector<TrackPoint> points;
  PixelSelectorOptions select;
  select.target_points = 2000;
  for (const SelectedPixel& px : SelectPixels(*ref, select)) points.push_back({px.uv, 1.0 / 3.0});
  const auto error = [](const TrackResult& r) {
    return r.cur_from_ref.translation().norm() + 3.0 * RotationAngle(r.cur_from_ref.rotation());
  };
  TrackerOptions off;
  off.fallback_levels = 0, off.rotation_search_degrees = 0;
  CoarseTracker without(off), with(TrackerOptions{});
  without.SetReference(ref, points);
  with.SetReference(ref, points);
  const TrackResult plain = without.Track(cur, {SE3()});
  const TrackResult fallback = with.Track(cur, {SE3()});
  std::cout << "still camera, moving square: " << error(plain) << " m off over the pyramid (RMSE " << plain.rmse
            << "), " << error(fallback) << " m with the fallback (RMSE " << fallback.rmse << ")\n";
  EXPECT_GT(error(plain), 0.05);
  ASSERT_EQ(fallback.status, TrackResult::Status::kOk) << fallback.reason;
  EXPECT_LT(error(fallback), 0.005);
  EXPECT_LT(fallback.rmse, plain.rmse);
  EXPECT_EQ(fallback.trials.at(fallback.hypothesis).kind, StartKind::kFineLevels);
  EXPECT_EQ(fallback.trials.front().kind, StartKind::kGiven);
}

// NearPolicy::kReport: a far result does not end the search and still wins on RMSE, and the best
// near result comes with it; with a near winner, or none near, there is no alternative.
TEST(CoarseTracker, AFarResultReportsTheBestNearOne) {
  const RenderedPair p = Render(SynthScene::kRoad, 20, 22, 4);
  TrackerOptions given_only;
  given_only.fallback_levels = 0, given_only.rotation_search_degrees = 0;
  CoarseTracker tracker(given_only);
  tracker.SetReference(p.ref, PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000));
  const SE3 truth = p.cur_frame.world_from_left.inverse() * p.ref_frame.world_from_left;
  // The truth 1 m from every start (a far result), and a start near nothing that converges where
  // it begins (a wrong minimum near a start: translated along the view into the road's texture).
  const SE3 off = SE3::Exp((Vec6() << 0.6, 0.0, 0.8, 0, 0, 0).finished()) * truth;
  const SE3 wrong = SE3::Exp((Vec6() << 0.0, 0.0, 0.8, 0, 0, 0).finished()) * truth;
  const TrackResult reported =
      tracker.Track(*p.cur, {off, wrong}, AffineBrightness(), 1e9, nullptr, 0.1, NearPolicy::kReport);
  ASSERT_EQ(reported.status, TrackResult::Status::kOk) << reported.reason;
  EXPECT_EQ(reported.trials.size(), 2u);  // A far good-enough result did not end the search.
  const TrackResult ignored =
      tracker.Track(*p.cur, {off, wrong}, AffineBrightness(), 1e9, nullptr, 0.1, NearPolicy::kIgnore);
  EXPECT_EQ(ignored.trials.size(), 1u);
  // The lowest RMSE wins as without the policy; which one that is and whether a near one exists
  // depends on where each converged: check the report against the trials.
  const TrackResult all = tracker.Track(*p.cur, {off, wrong}, AffineBrightness(), 0.0, nullptr, 0.1);
  EXPECT_EQ(reported.hypothesis, all.hypothesis);
  EXPECT_EQ(reported.cur_from_ref.matrix(), all.cur_from_ref.matrix());
  bool any_near = false;
  for (const HypothesisTrial& t : reported.trials) any_near = any_near || (t.ok && t.start_distance <= 0.1);
  if (!reported.near_start && any_near) {
    ASSERT_NE(reported.near_alternative, nullptr);
    EXPECT_TRUE(reported.near_alternative->near_start);
    EXPECT_LE(reported.near_alternative->start_distance, 0.1);
    EXPECT_GE(reported.near_alternative->rmse, reported.rmse);
  } else {
    EXPECT_EQ(reported.near_alternative, nullptr);
  }
  std::cout << "kept " << reported.hypothesis << " (" << reported.start_distance << " m from a start), near one "
            << (reported.near_alternative ? "reported" : "none") << "\n";
  // Near winner: nothing to report.
  const TrackResult near = tracker.Track(*p.cur, {truth}, AffineBrightness(), 1e9, nullptr, 0.1, NearPolicy::kReport);
  EXPECT_TRUE(near.near_start);
  EXPECT_EQ(near.near_alternative, nullptr);
}

// The deep-pose prior of the front end: Sigma = Sigma_pred + Ad(P) Sigma_last Ad(P)^T for
// cur = P * last, against samples of the composition.
// The online calibration of the predictor's pose information: it learns the per-axis spread of
// errors drawn with a known one, keeps the stated information until it has enough samples, and a
// wild sample moves it only a bounded amount.
TEST(PoseErrorCalibration, LearnsThePredictionsErrorSpread) {
  std::mt19937_64 rng = testing::SeededRng();
  std::normal_distribution<double> n(0, 1);
  Vec6 truth;
  truth << 0.05, 0.02, 0.08, 0.002, 0.004, 0.001;
  PoseErrorCalibration c(100, 20);
  const Mat6 stated = Mat6::Identity() * 7.0;
  for (int i = 0; i < 19; ++i) c.Add(truth.cwiseProduct(Vec6::NullaryExpr([&] { return n(rng); })));
  EXPECT_FALSE(c.ready());
  EXPECT_EQ(c.Information(stated), stated);
  for (int i = 0; i < 2000; ++i) c.Add(truth.cwiseProduct(Vec6::NullaryExpr([&] { return n(rng); })));
  ASSERT_TRUE(c.ready());
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(c.sigma()(k), truth(k), 0.25 * truth(k)) << k;
  const Mat6 info = c.Information(stated);
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(info(k, k), 1.0 / (c.sigma()(k) * c.sigma()(k)), 1e-9 * info(k, k));
  EXPECT_NEAR((info - Mat6(info.diagonal().asDiagonal())).norm(), 0.0, 0.0);
  // A sample 1000 standard deviations off counts as 5: the spread grows by at most sqrt(1 + 24/100).
  const Vec6 before = c.sigma();
  c.Add(1000 * truth);
  for (int k = 0; k < 6; ++k) EXPECT_LT(c.sigma()(k), before(k) * std::sqrt(1.0 + 25.0 / 100.0)) << k;
  c.Add(Vec6::Constant(std::nan("")));  // Not a sample.
  EXPECT_EQ(c.samples(), 2020);
}

// What the image alone says: with a photometric quadratic of minimum x_p and a prior at mu, the
// joint minimum x lies between them; ImageOnlyError recovers x_p's offset from mu.
TEST(PoseErrorCalibration, TheImageOnlyErrorUndoesThePriorsPull) {
  std::mt19937_64 rng = testing::SeededRng();
  std::normal_distribution<double> n(0, 1);
  Mat6 a = Mat6::NullaryExpr([&] { return n(rng); });
  const Mat6 photometric = a * a.transpose() + Mat6::Identity();
  Mat6 b = Mat6::NullaryExpr([&] { return n(rng); });
  const Mat6 prior = 0.5 * (b * b.transpose() + Mat6::Identity());
  const SE3 mu = SE3::Exp((Vec6() << 0.3, -0.1, 1.2, 0.01, 0.02, -0.03).finished());
  const Vec6 image_offset = (Vec6() << 2e-3, -1e-3, 3e-3, 2e-4, -1e-4, 1e-4).finished();
  // Joint minimum in the left tangent at mu: (Hp + Hr)^-1 Hp offset.
  const Vec6 joint = (photometric + prior).ldlt().solve(photometric * image_offset);
  const SE3 x = SE3::Exp(joint) * mu;
  const Vec6 e = PoseErrorCalibration::ImageOnlyError(x, mu, photometric + prior, photometric);
  EXPECT_LT((e - image_offset).norm(), 1e-6 * image_offset.norm() + 1e-9) << e.transpose();
  // Without a prior it is the offset itself.
  EXPECT_LT((PoseErrorCalibration::ImageOnlyError(x, mu, photometric, photometric) - joint).norm(), 1e-12);
}

TEST(CoarseTracker, TheComposedPosePriorPropagatesTheCovariance) {
  const SE3 last(SO3::Exp(Vec3(0.1, -0.2, 0.05)), Vec3(0.3, -0.1, 2.0));
  const SE3 motion(SO3::Exp(Vec3(0.02, 0.17, -0.01)), Vec3(0.1, 0.05, 1.0));
  Vec6 last_sigma, motion_sigma;
  last_sigma << 0.01, 0.02, 0.015, 0.004, 0.002, 0.003;
  motion_sigma << 0.03, 0.01, 0.02, 0.002, 0.005, 0.001;
  const Mat6 last_information = last_sigma.cwiseInverse().cwiseAbs2().asDiagonal();
  const Mat6 motion_information = motion_sigma.cwiseInverse().cwiseAbs2().asDiagonal();
  const TrackPrior prior = ComposePosePrior(last, last_information, motion, motion_information);
  EXPECT_LT((prior.cur_from_ref.matrix() - (motion * last).matrix()).norm(), 1e-12);
  // An exact previous pose leaves the prediction's information as it is.
  EXPECT_LT((ComposePosePrior(last, Mat6::Zero(), motion, motion_information).information - motion_information).norm(),
            1e-6 * motion_information.norm());
  std::mt19937_64 rng = testing::SeededRng();
  std::normal_distribution<double> n(0.0, 1.0);
  const int samples = 40000;
  Mat6 covariance = Mat6::Zero();
  const SE3 mean_inverse = prior.cur_from_ref.inverse();
  for (int i = 0; i < samples; ++i) {
    Vec6 e1, e2;
    for (int k = 0; k < 6; ++k) e1(k) = last_sigma(k) * n(rng), e2(k) = motion_sigma(k) * n(rng);
    const Vec6 e = (SE3::Exp(e2) * motion * SE3::Exp(e1) * last * mean_inverse).Log();
    covariance += e * e.transpose() / samples;
  }
  const Mat6 predicted = prior.information.inverse();
  for (int r = 0; r < 6; ++r) {
    for (int c = 0; c < 6; ++c) {
      const double scale = std::sqrt(predicted(r, r) * predicted(c, c));
      EXPECT_NEAR(covariance(r, c), predicted(r, c), 0.05 * scale) << r << "," << c;
    }
  }
}

// The prior pulls the estimate towards its mean as its weight grows, weight 0 changes nothing, and
// the reported information is the image's plus the prior's.
TEST(CoarseTracker, APosePriorPullsTowardsItsMeanByItsWeight) {
  const RenderedPair p = Render(SynthScene::kRoad, 10, 11, 4);
  const std::vector<TrackPoint> points = PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000);
  const SE3 truth = p.cur_frame.world_from_left.inverse() * p.ref_frame.world_from_left;
  TrackPrior prior;
  prior.cur_from_ref = SE3(SO3(), Vec3(0.05, 0, 0)) * truth;  // 5 cm to the side.
  Vec6 sigma;
  sigma << 0.01, 0.01, 0.01, 0.001, 0.001, 0.001;
  prior.information = sigma.cwiseInverse().cwiseAbs2().asDiagonal();
  const auto track = [&](double weight, const TrackPrior* with) {
    TrackerOptions o;
    o.pose_prior_weight = weight;
    CoarseTracker tracker(o);
    tracker.SetReference(p.ref, points);
    const TrackResult r = tracker.Track(*p.cur, {SE3()}, AffineBrightness(), 0.0, with);
    EXPECT_EQ(r.status, TrackResult::Status::kOk) << r.reason;
    return r;
  };
  const TrackResult none = track(0.0, nullptr), zero = track(0.0, &prior);
  EXPECT_EQ(none.cur_from_ref.matrix(), zero.cur_from_ref.matrix());
  EXPECT_LT((none.cur_from_ref * truth.inverse()).translation().norm(), 0.01);
  const auto off_prior = [&](const TrackResult& r) {
    return (r.cur_from_ref * prior.cur_from_ref.inverse()).translation().norm();
  };
  const TrackResult weak = track(1.0, &prior), strong = track(1000.0, &prior);
  // A prior's own weight stands in for the option (the motion prior's, beside the predicted one's).
  TrackPrior own = prior;
  own.weight = 1.0;
  EXPECT_EQ(track(0.0, &own).cur_from_ref.matrix(), weak.cur_from_ref.matrix());
  own.weight = 0.0;
  EXPECT_EQ(track(1000.0, &own).cur_from_ref.matrix(), none.cur_from_ref.matrix());
  EXPECT_LT(off_prior(weak), off_prior(none));
  EXPECT_LT(off_prior(strong), off_prior(weak));
  EXPECT_LT(off_prior(strong), 0.01);
  // Information: the image's (re-linearized at the estimate) plus the weighted prior's.
  const Mat6 added = weak.information - weak.photometric_information;
  EXPECT_LT((added - prior.information).norm(), 0.05 * prior.information.norm());
  EXPECT_LT((none.information - none.photometric_information).norm(), 1e-9 * none.information.norm());
  const Eigen::SelfAdjointEigenSolver<Mat6> eig(none.photometric_information);
  EXPECT_GT(eig.eigenvalues().minCoeff(), 0.0);
}

// A degenerate view: the same frame pair tracked with points spread over the image and with the
// points of one small patch only. The patch's fit can be good (low RMSE, every residual an inlier)
// while the pose is barely constrained; weakest_sigma says so.
TEST(CoarseTracker, TheWeakestDirectionTellsADegenerateView) {
  const RenderedPair p = Render(SynthScene::kRoom, 10, 11, 4);
  const std::vector<TrackPoint> all = PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000);
  Vec2 centre = Vec2::Zero();
  for (const TrackPoint& t : all) centre += t.uv / static_cast<double>(all.size());
  std::vector<TrackPoint> patch;
  for (const TrackPoint& t : all) {
    if ((t.uv - centre).cwiseAbs().maxCoeff() < 30) patch.push_back(t);
  }
  ASSERT_GE(patch.size(), 30u);
  const auto track = [&](const std::vector<TrackPoint>& points) {
    TrackerOptions o;
    o.min_residuals = 50;
    CoarseTracker tracker(o);
    tracker.SetReference(p.ref, points);
    const SE3 truth = p.cur_frame.world_from_left.inverse() * p.ref_frame.world_from_left;
    return tracker.Track(*p.cur, {truth});
  };
  const TrackResult spread = track(all), local = track(patch);
  std::cout << "weakest sigma: " << spread.weakest_sigma << " m with " << all.size() << " points, "
            << local.weakest_sigma << " m with " << patch.size() << " in one patch\n";
  EXPECT_GT(local.weakest_sigma, 20 * spread.weakest_sigma);
  EXPECT_LT(spread.weakest_sigma, 0.005);
  // Scaling: the information of rotations counted at the depth; a diagonal case by hand.
  Mat6 info = Mat6::Identity() * 1e4;
  info(4, 4) = 1e2;                                          // 0.1 rad sigma about y ...
  EXPECT_NEAR(WeakestDirectionSigma(info, 2.0), 0.2, 1e-9);  // ... is 0.2 m at 2 m.
  EXPECT_TRUE(std::isinf(WeakestDirectionSigma(Mat6::Zero(), 1.0)));
}

TEST(CoarseTracker, ReportsLossOnAnUnrelatedImage) {
  const RenderedPair p = Render(SynthScene::kRoad, 0, 1, 4);
  CoarseTracker tracker(TrackerOptions{});
  tracker.SetReference(p.ref, PointsWithTrueDepth(*p.ref, p.ref_frame.left_depth, 2000));
  GreyImage noise(p.cameras[0].width(), p.cameras[0].height());
  std::mt19937_64 rng = testing::SeededRng();
  std::uniform_real_distribution<float> u(0, 255);
  for (int i = 0; i < noise.width() * noise.height(); ++i) noise.data()[i] = u(rng);
  const Frame unrelated(5, 1.0, noise, p.cameras);
  const TrackResult r = tracker.Track(unrelated, {SE3()});
  EXPECT_NE(r.status, TrackResult::Status::kOk) << r.rmse;
  EXPECT_FALSE(r.reason.empty());
  // A frame of another size is a clear error.
  const std::vector<PinholeCamera> small = CameraPyramid(p.cameras[0].Scaled(256, 128), 4);
  const Frame wrong(6, 1.0, GreyImage(256, 128, 100.0f), small);
  EXPECT_THROW_WITH(tracker.Track(wrong, {SE3()}), DataError, "256x128");
}

}  // namespace
}  // namespace d3vo

namespace d3vo {
namespace {

TEST(CoarseTracker, RecoversAPureExposureChangeExactly) {
  // The same frame rendered with and without the exposure model: identity motion, and the affine
  // brightness (up to 8-bit rounding) with no interpolation involved.
  SynthOptions o;
  o.frames = 12;
  o.width = 512, o.height = 256;
  o.phenomena = Phenomena::Preset("none");
  const SyntheticSequence flat(o, 7);
  o.phenomena.exposure = 1.0;
  const SyntheticSequence exposed(o, 7);
  const std::vector<PinholeCamera> cameras = CameraPyramid(flat.rig().left(), 4);
  const SyntheticFrame a = flat.Render(10, false), b = exposed.Render(10, false);
  auto ref = std::make_shared<Frame>(0, 0.0, a.left_grey, cameras);
  const Frame cur(1, 0.0, b.left_grey, cameras);
  CoarseTracker tracker(TrackerOptions{});
  tracker.SetReference(ref, PointsWithTrueDepth(*ref, a.left_depth, 2000));
  const TrackResult r = tracker.Track(cur, {SE3()});
  ASSERT_EQ(r.status, TrackResult::Status::kOk) << r.reason;
  EXPECT_LT(r.cur_from_ref.translation().norm(), 1e-3);
  EXPECT_NEAR(r.affine.a, std::log(b.exposure.left_gain), 2e-3);
  EXPECT_NEAR(r.affine.b, b.exposure.left_bias, 0.3);
  EXPECT_LT(r.rmse, 1.0);
}

}  // namespace
}  // namespace d3vo

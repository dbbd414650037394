// The windowed bundle adjustment on rendered keyframes with ground-truth depth: it pulls perturbed
// poses back to the truth, keeps them through marginalization, and is deterministic.
#include "vo/window.h"

#include <ceres/ceres.h>

#include <cmath>
#include <iostream>
#include <memory>

#include "tests/test_util.h"
#include "tests/vo/analytic_image.h"
#include "tools/synth/sequence.h"
#include "vo/pixel_selector.h"
#include "vo/system.h"

namespace d3vo {
namespace {

struct Keyframes {
  std::unique_ptr<SyntheticSequence> seq;
  std::vector<std::shared_ptr<Frame>> frames;
  std::vector<SyntheticFrame> rendered;
};

Keyframes RenderKeyframes(const std::vector<size_t>& indices) {
  SynthOptions o;
  o.scene = SynthScene::kRoom;
  o.frames = static_cast<int>(indices.back()) + 1;
  o.width = 320, o.height = 240;
  o.phenomena = Phenomena::Preset("none");
  o.phenomena.exposure = 1.0;
  Keyframes k;
  k.seq = std::make_unique<SyntheticSequence>(o, 5);
  const std::vector<PinholeCamera> cams = CameraPyramid(k.seq->rig().left(), 1);
  for (size_t i : indices) {
    k.rendered.push_back(k.seq->Render(i, false));
    k.frames.push_back(
        std::make_shared<Frame>(static_cast<int>(i), k.rendered.back().time, k.rendered.back().left_grey, cams));
  }
  return k;
}

// Truth relative to the first keyframe: cam_from_world with world = first camera.
SE3 TrueCamFromWorld(const Keyframes& k, size_t i) {
  return k.rendered[i].world_from_left.inverse() * k.rendered[0].world_from_left;
}

void AddPoints(WindowedBundleAdjustment* ba, const Keyframes& k, size_t i, int count) {
  PixelSelectorOptions o;
  o.target_points = count;
  for (const SelectedPixel& s : SelectPixels(*k.frames[i], o)) {
    const float z = k.rendered[i].left_depth.at(static_cast<int>(s.uv.x()), static_cast<int>(s.uv.y()));
    if (z > 0) ba->AddPoint(k.frames[i]->id(), s.uv, 1.0 / z, 1.0 / z, &k.rendered[i].left_depth);
  }
}

double MaxTranslationError(const WindowedBundleAdjustment& ba, const Keyframes& k, const std::vector<size_t>& which) {
  double worst = 0;
  for (const WindowKeyframe& kf : ba.keyframes()) {
    for (size_t i = 0; i < which.size(); ++i) {
      if (k.frames[which[i]]->id() != kf.id) continue;
      const SE3 truth = TrueCamFromWorld(k, which[i]);
      worst = std::max(worst, (kf.cam_from_world.inverse().translation() - truth.inverse().translation()).norm());
    }
  }
  return worst;
}

TEST(WindowedBundleAdjustment, PullsPerturbedPosesToTheTruthAndSurvivesMarginalization) {
  const std::vector<size_t> indices = {0, 2, 4, 6, 8, 10};
  const Keyframes k = RenderKeyframes(indices);
  WindowOptions options;
  options.depth_prior_sigma = 0.02;  // The predictor is the renderer's exact depth.
  options.max_keyframes = 5;
  options.iterations = 30;
  WindowedBundleAdjustment ba(options);
  std::mt19937_64 rng = testing::SeededRng();
  std::normal_distribution<double> n(0, 1);
  std::vector<size_t> all(indices.size());
  for (size_t i = 0; i < indices.size(); ++i) all[i] = i;
  for (size_t i = 0; i < 5; ++i) {
    SE3 start = TrueCamFromWorld(k, i);
    if (i > 0) {
      Vec6 noise;
      noise << 0.015 * n(rng), 0.015 * n(rng), 0.015 * n(rng), 0.003 * n(rng), 0.003 * n(rng), 0.003 * n(rng);
      start = SE3::Exp(noise) * start;
    }
    ba.AddKeyframe(k.frames[i], k.frames[i]->id(), start, 0.0, 0.0);
    AddPoints(&ba, k, i, 300);
  }
  const double before = MaxTranslationError(ba, k, all);
  const WindowSummary s = ba.Optimize();
  EXPECT_LT(s.final_cost, s.initial_cost);
  EXPECT_GT(s.accepted, 0);
  const double after = MaxTranslationError(ba, k, all);
  EXPECT_GT(before, 0.015);
  EXPECT_LT(after, 0.004) << "before " << before;
  // Absolute affine: a_k - a_0 = ln(g_k / g_0).
  for (size_t i = 1; i < 5; ++i) {
    const double expected = std::log(k.rendered[i].exposure.left_gain / k.rendered[0].exposure.left_gain);
    EXPECT_NEAR(ba.keyframes()[i].a - ba.keyframes()[0].a, expected, 0.05) << i;
  }
  // Marginalize the oldest keyframe (the gauge), add the next, optimize: the rest stays right.
  std::vector<WindowPoint> gone;
  const WindowKeyframe removed = ba.MarginalizeOldest(&gone);
  EXPECT_EQ(removed.id, 0);
  EXPECT_GT(gone.size(), 100u);
  // The prior keeps the window where it was: optimizing again moves nothing much.
  const double kept = MaxTranslationError(ba, k, all);
  ba.Optimize();
  EXPECT_LT(MaxTranslationError(ba, k, all), kept + 0.002);
  // The front end would start the new keyframe within a few millimetres; here: the truth, 1 cm off.
  const SE3 start5 = SE3::Exp((Vec6() << 0.01, 0.0, -0.005, 0.001, 0.0, 0.0).finished()) * TrueCamFromWorld(k, 5);
  ba.AddKeyframe(k.frames[5], k.frames[5]->id(), start5, ba.keyframes().back().a, ba.keyframes().back().b);
  AddPoints(&ba, k, 5, 300);
  ba.Optimize();
  EXPECT_EQ(ba.keyframes().size(), 5u);
  EXPECT_LT(MaxTranslationError(ba, k, all), 0.006);
  // A keyframe from the middle of the window can leave too.
  const WindowKeyframe middle = ba.MarginalizeKeyframe(2);
  EXPECT_EQ(ba.keyframes().size(), 4u);
  EXPECT_LT(ba.KeyframeIndex(middle.id), 0);
  ba.Optimize();
  EXPECT_LT(MaxTranslationError(ba, k, all), 0.006);
}

}  // namespace
}  // namespace d3vo

namespace d3vo {
namespace {

// A held keyframe (one whose frame did not track) stays where it was put, while the same
// perturbation of a keyframe that is not held is pulled back to the truth; its hold is part of the
// energy and leaves with it into the marginalization prior.
TEST(WindowedBundleAdjustment, AHeldKeyframeKeepsItsPose) {
  const std::vector<size_t> indices = {0, 2, 4, 6};
  const Keyframes k = RenderKeyframes(indices);
  for (const bool hold : {false, true}) {
    WindowOptions options;
    options.depth_prior_sigma = 0.02;
    options.iterations = 30;
    WindowedBundleAdjustment ba(options);
    const SE3 off = SE3::Exp((Vec6() << 0.02, -0.01, 0.01, 0.002, 0.0, 0.0).finished()) * TrueCamFromWorld(k, 2);
    for (size_t i = 0; i < indices.size(); ++i) {
      ba.AddKeyframe(k.frames[i], k.frames[i]->id(), i == 2 ? off : TrueCamFromWorld(k, i), 0.0, 0.0);
      AddPoints(&ba, k, i, 300);
    }
    const double free_energy = ba.Energy();
    if (hold) {
      ba.HoldKeyframe(k.frames[2]->id(), VoOptions().untracked_hold_weight);
      EXPECT_EQ(ba.keyframes()[2].hold_weight, VoOptions().untracked_hold_weight);
      EXPECT_NEAR(ba.Energy(), free_energy, 1e-9 * free_energy) << "held where it is: no cost yet";
      const Vec8 step = (Vec8() << 1e-3, 0, 0, 0, 0, 0, 0, 0).finished();
      EXPECT_GT(ba.EnergyAfter(2, step), free_energy + 0.4 * VoOptions().untracked_hold_weight * 1e-6);
    }
    ba.Optimize();
    const double moved = (ba.keyframes()[2].cam_from_world * off.inverse()).Log().head<3>().norm();
    const double error = MaxTranslationError(ba, k, {2});
    if (hold) {
      EXPECT_LT(moved, 5e-4) << "against more than 15 mm when not held";
      // Marginalizing it keeps the hold in the prior: the others stay where they are.
      const double before = MaxTranslationError(ba, k, {0, 1, 3});
      ba.MarginalizeKeyframe(2);
      ba.Optimize();
      EXPECT_LT(MaxTranslationError(ba, k, {0, 1, 3}), before + 0.002);
    } else {
      EXPECT_LT(error, 0.004) << "an unheld keyframe is pulled back to the truth";
      EXPECT_GT(moved, 0.015);
    }
  }
}

}  // namespace
}  // namespace d3vo

namespace d3vo {
namespace {

// v^T H v / v^T v for the directions the images cannot see (the same world motion of every
// keyframe, a common a offset), relative to the same for random directions.
double UnobservableCurvature(bool first_estimate_jacobians, bool pose_factors = false) {
  const Keyframes k = RenderKeyframes({0, 2, 4, 6, 8});
  WindowOptions options;
  options.pose_factor_weight = pose_factors ? 1.0 : 0.0;
  options.gauge_weight = 0;  // Nothing fixes the world: the prior must not either.
  options.depth_prior_sigma = 0.02;
  options.first_estimate_jacobians = first_estimate_jacobians;
  WindowedBundleAdjustment ba(options);
  for (size_t i = 0; i < 5; ++i) {
    ba.AddKeyframe(k.frames[i], k.frames[i]->id(), TrueCamFromWorld(k, i), 0.0, 0.0);
    AddPoints(&ba, k, i, 200);
    if (pose_factors && i > 0) {
      PoseFactor f;  // The true relative pose, 2 cm / 0.3 degrees off, held at 1 cm / 0.1 degree.
      f.first_id = k.frames[i - 1]->id(), f.second_id = k.frames[i]->id();
      f.second_from_first = SE3::Exp((Vec6() << 0.02, 0, 0, 0.005, 0, 0).finished()) * TrueCamFromWorld(k, i) *
                            TrueCamFromWorld(k, i - 1).inverse();
      f.information = (Vec6() << 1e4, 1e4, 1e4, 3e5, 3e5, 3e5).finished().asDiagonal();
      ba.AddPoseFactor(f);
    }
  }
  ba.Optimize();
  ba.MarginalizeOldest();
  // The window moves on after the marginalization (as later optimizations would move it).
  std::mt19937_64 rng = testing::SeededRng();
  std::normal_distribution<double> n(0, 1);
  for (int i = 0; i < 4; ++i) {
    EXPECT_TRUE(ba.InPrior(i));
    Vec8 d;
    d << 0.01 * n(rng), 0.01 * n(rng), 0.01 * n(rng), 0.002 * n(rng), 0.002 * n(rng), 0.002 * n(rng), 0.02 * n(rng),
        0.5 * n(rng);
    ba.MoveKeyframe(i, d);
  }
  MatX h;
  VecX g;
  ba.NormalEquations(&h, &g);
  const auto curvature = [&](const VecX& v) { return v.dot(h * v) / v.squaredNorm(); };
  double random = 0;
  for (int r = 0; r < 10; ++r) {
    VecX u = VecX::Zero(h.rows());
    for (int i = 0; i < 32; ++i) u(i) = n(rng);
    random += curvature(u) / 10;
  }
  double worst = 0;
  for (int axis = 0; axis < 7; ++axis) {
    VecX v = VecX::Zero(h.rows());
    for (int i = 0; i < 4; ++i) {
      if (axis < 6) {
        // T_i Exp(xi) = Exp(Ad(T_i) xi) T_i at the point where the Jacobians are evaluated.
        v.segment<6>(8 * i) = ba.LinearizationPoint(i).cam_from_world.Adjoint().col(axis);
      } else {
        v(8 * i + 6) = 1.0;
      }
    }
    worst = std::max(worst, std::abs(curvature(v)) / random);
  }
  return worst;
}

TEST(WindowedBundleAdjustment, FirstEstimateJacobiansKeepTheGaugeUnobservable) {
  const double fej = UnobservableCurvature(true), current = UnobservableCurvature(false);
  std::cout << "unobservable curvature: " << fej << " with first estimates, " << current << " without\n";
  EXPECT_LT(fej, 1e-9);
  EXPECT_GT(current, 1e3 * fej);
  // The pose factors (relative poses: blind to the world's frame) keep it so.
  const double with_factors = UnobservableCurvature(true, true);
  std::cout << "with pose factors: " << with_factors << "\n";
  EXPECT_LT(with_factors, 1e-9);
}

}  // namespace
}  // namespace d3vo

namespace d3vo {
namespace {

// An independent reference for the backend: Ceres, with the window's residuals written out as
// separate cost functions (one per pattern pixel, Huber scaled by its weight / sigma_I^2, depth priors,
// pose factors) and differentiated numerically, must reach the minimum the hand-written
// Levenberg-Marquardt (analytic Jacobians, Schur complement) reaches from the same start.
// Keyframe k's pose as the reference parametrizes it: cam_from_world = Exp(delta) * start.
SE3 Moved(const double* delta, const SE3& start) {
  Vec6 d;
  for (int i = 0; i < 6; ++i) d(i) = delta[i];
  return SE3::Exp(d) * start;
}

// One pattern pixel of one point in one target keyframe: r = I_t(p_t) - (e^a I_h + b).
struct PixelCost {
  const WindowPoint* point;
  int pixel;
  const Frame* target;
  SE3 host_start, target_start;
  double outside = 0;  // The residual of a pixel that leaves the image (the window's outlier cost).
  bool operator()(const double* host_delta, const double* target_delta, const double* host_ab, const double* target_ab,
                  const double* idepth, double* residual) const {
    const SE3 t_th = Moved(target_delta, target_start) * Moved(host_delta, host_start).inverse();
    const AffineBrightness rel =
        AffineBrightness::Relative(host_ab[0], host_ab[1], target_ab[0], target_ab[1]).WithScale();
    PixelResidual res;
    if (!EvaluatePixelResidual(target->camera(0), target->level(0), t_th.rotation().matrix(), t_th.translation(),
                               point->rays[pixel], idepth[0] * point->idepth_ratio[pixel], point->host_intensity[pixel],
                               rel, false, &res, 2.0)) {
      residual[0] = outside;
      return true;
    }
    residual[0] = res.r;
    return true;
  }
};

struct DepthPriorCost {
  double prior, sqrt_weight;
  bool operator()(const double* idepth, double* residual) const {
    residual[0] = sqrt_weight * (idepth[0] - prior);
    return true;
  }
};

// e = Log(T_second T_first^-1 Z^-1), whitened by the factor's information (times its weight).
struct PoseFactorCost {
  SE3 first_start, second_start, measured_inverse;
  Mat6 sqrt_information;
  bool operator()(const double* first_delta, const double* second_delta, double* residual) const {
    const Vec6 e =
        (Moved(second_delta, second_start) * Moved(first_delta, first_start).inverse() * measured_inverse).Log();
    const Vec6 whitened = sqrt_information * e;
    for (int i = 0; i < 6; ++i) residual[i] = whitened(i);
    return true;
  }
};

TEST(CeresReference, ReachesTheMinimumOfTheWindowsOwnOptimizer) {
  const Keyframes kfs = RenderKeyframes({0, 2, 4});
  WindowOptions options;
  options.iterations = 60;
  options.min_relative_decrease = 0;
  options.outlier_threshold = 500, options.outlier_factor = 100, options.outlier_min = 500;  // Every block counts.
  options.pose_factor_weight = 1.0;
  WindowedBundleAdjustment ba(options);
  const int nk = 3;
  std::vector<SE3> truth;
  std::vector<const Frame*> frames;
  for (int i = 0; i < nk; ++i) {
    truth.push_back(TrueCamFromWorld(kfs, i));
    frames.push_back(kfs.frames[i].get());
  }
  const auto cam_of = [&](int i) -> const PinholeCamera& { return kfs.frames[i]->camera(0); };
  // Start a little off the true poses (the first holds the gauge), with the true depth.
  for (int i = 0; i < nk; ++i) {
    const Vec6 off = (Vec6() << 0.01, -0.008, 0.006, 0.002, 0.0015, -0.001).finished() * (i % 2 ? 1.0 : -1.0);
    ba.AddKeyframe(kfs.frames[i], kfs.frames[i]->id(), i == 0 ? truth[0] : SE3::Exp(off) * truth[i], 0.0, 0.0);
  }
  // Points seen well inside every other keyframe (so that no pattern pixel leaves an image while
  // the two optimizers move: the window re-decides which pixels count, the reference cannot).
  for (int i = 0; i < nk; ++i) {
    PixelSelectorOptions o;
    o.target_points = 150;
    for (const SelectedPixel& sp : SelectPixels(*kfs.frames[i], o)) {
      const float z = kfs.rendered[i].left_depth.at(static_cast<int>(sp.uv.x()), static_cast<int>(sp.uv.y()));
      if (!(z > 0)) continue;
      const Vec3 x = cam_of(i).Unproject(sp.uv, z);
      bool inside = true;
      for (int t = 0; t < nk && inside; ++t) {
        Vec2 uv;
        inside = t == i || (cam_of(t).Project(truth[t] * truth[i].inverse() * x, &uv) && cam_of(t).InImage(uv, 12));
      }
      if (inside) ba.AddPoint(kfs.frames[i]->id(), sp.uv, 1.0 / z, 1.0 / z, &kfs.rendered[i].left_depth);
    }
  }
  PoseFactor factor;  // Keyframes 1 and 2, measured 1 cm off, held at 2 cm / 0.3 degrees.
  factor.first_id = kfs.frames[1]->id(), factor.second_id = kfs.frames[2]->id();
  factor.second_from_first = SE3(SO3(), Vec3(0.01, 0, 0)) * truth[2] * truth[1].inverse();
  factor.information = (Vec6() << 2500, 2500, 2500, 4e4, 4e4, 4e4).finished().asDiagonal();
  ba.AddPoseFactor(factor);

  // The reference problem, from the same start.
  const std::vector<WindowKeyframe> start = ba.keyframes();
  const std::vector<WindowPoint> points = ba.points();
  std::vector<std::array<double, 6>> delta(nk, {0, 0, 0, 0, 0, 0});
  std::vector<std::array<double, 2>> ab(nk);
  for (int k = 0; k < nk; ++k) ab[k] = {start[k].a, start[k].b};
  std::vector<double> idepth(points.size());
  for (size_t i = 0; i < points.size(); ++i) idepth[i] = points[i].idepth;
  ceres::Problem problem;
  int pixels = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    const WindowPoint& p = points[i];
    const int h = ba.KeyframeIndex(p.host_id);
    for (int t = 0; t < nk; ++t) {
      if (t == h) continue;
      // The pixels the window uses at the start: those inside the target, in blocks with at least
      // half of the pattern inside.
      const SE3 t_th = start[t].cam_from_world * start[h].cam_from_world.inverse();
      std::vector<int> inside;
      for (int j = 0; j < kPatternSize; ++j) {
        PixelResidual res;
        if (EvaluatePixelResidual(
                frames[t]->camera(0), frames[t]->level(0), t_th.rotation().matrix(), t_th.translation(), p.rays[j],
                p.idepth * p.idepth_ratio[j], p.host_intensity[j],
                AffineBrightness::Relative(start[h].a, start[h].b, start[t].a, start[t].b).WithScale(), false, &res,
                2.0)) {
          inside.push_back(j);
        }
      }
      if (static_cast<int>(inside.size()) < kPatternSize / 2) continue;
      for (int j : inside) {
        auto* cost = new ceres::NumericDiffCostFunction<PixelCost, ceres::CENTRAL, 1, 6, 6, 2, 2, 1>(new PixelCost{
            &points[i], j, frames[t], start[h].cam_from_world, start[t].cam_from_world, options.outlier_threshold});
        problem.AddResidualBlock(cost,
                                 new ceres::ScaledLoss(new ceres::HuberLoss(options.huber),
                                                       p.weight[j] / (options.residual_sigma * options.residual_sigma),
                                                       ceres::TAKE_OWNERSHIP),
                                 delta[h].data(), delta[t].data(), ab[h].data(), ab[t].data(), &idepth[i]);
        ++pixels;
      }
    }
    const double sigma = options.depth_prior_sigma * p.idepth_prior;
    problem.AddResidualBlock(new ceres::NumericDiffCostFunction<DepthPriorCost, ceres::CENTRAL, 1, 1>(
                                 new DepthPriorCost{p.idepth_prior, std::sqrt(options.depth_prior_weight) / sigma}),
                             nullptr, &idepth[i]);
  }
  const double scale = options.pose_factor_weight;
  const Mat6 sqrt_information = (scale * factor.information).llt().matrixU();
  problem.AddResidualBlock(
      new ceres::NumericDiffCostFunction<PoseFactorCost, ceres::CENTRAL, 6, 6, 6>(new PoseFactorCost{
          start[1].cam_from_world, start[2].cam_from_world, factor.second_from_first.inverse(), sqrt_information}),
      nullptr, delta[1].data(), delta[2].data());
  // The gauge: the window holds keyframe 0 with a 1e8 prior, the reference holds it fixed.
  problem.SetParameterBlockConstant(delta[0].data());
  problem.SetParameterBlockConstant(ab[0].data());
  ceres::Solver::Options solver;
  solver.linear_solver_type = ceres::DENSE_SCHUR;
  solver.max_num_iterations = 200;
  solver.function_tolerance = 1e-14, solver.gradient_tolerance = 1e-14, solver.parameter_tolerance = 1e-14;
  ceres::Solver::Summary summary;
  ceres::Solve(solver, &problem, &summary);
  ASSERT_TRUE(summary.IsSolutionUsable()) << summary.BriefReport();

  const double start_energy = ba.Energy();
  EXPECT_NEAR(summary.initial_cost, start_energy, 1e-6 * start_energy) << "the same energy at the start";
  const WindowSummary ws = ba.Optimize();
  EXPECT_GT(ws.accepted, 5);
  const double window_energy = ba.Energy();
  // The same function at the window's optimum too.
  for (int k = 0; k < nk; ++k) {
    const Vec6 x = (ba.keyframes()[k].cam_from_world * start[k].cam_from_world.inverse()).Log();
    for (int i = 0; i < 6; ++i) delta[k][i] = x(i);
    ab[k] = {ba.keyframes()[k].a, ba.keyframes()[k].b};
  }
  for (size_t i = 0; i < points.size(); ++i) {
    ASSERT_EQ(ba.points()[i].state, PointState::kActive);
    idepth[i] = ba.points()[i].idepth;
  }
  double at_window = 0;
  problem.Evaluate(ceres::Problem::EvaluateOptions(), &at_window, nullptr, nullptr, nullptr);
  EXPECT_NEAR(at_window, window_energy, 1e-6 * window_energy);
  // From the start the window gets at least as low as the reference (its analytic Jacobians and
  // Schur steps, against numeric derivatives: here the reference stops higher). With a depth
  // prior of 10% instead of the default 80% the window stops 0.6% above it (next paragraph).
  EXPECT_LT(window_energy, 0.5 * start_energy);
  EXPECT_LE(window_energy, summary.final_cost * (1 + 1e-3));
  // Where the window stops, the reference (numeric derivatives of the bilinear interpolation)
  // still finds a little way down: the analytic Jacobians use the images' central-difference
  // gradients, not the derivative of the interpolant, so near the minimum their steps stop
  // descending. The two minima agree to that accuracy: energy within a few percent, poses within
  // a few millimetres and a tenth of a degree; the inverse depths, loosely held by three nearby
  // keyframes and an 80% prior, within 3% at the median.
  ceres::Solver::Summary polish;
  ceres::Solve(solver, &problem, &polish);
  std::cout << "energy: start " << start_energy << ", window LM " << window_energy << ", Ceres from the start "
            << summary.final_cost << " (" << summary.iterations.size() << " iterations), Ceres from the window's "
            << polish.final_cost << " (" << pixels << " pixel residuals)\n";
  EXPECT_GT(polish.final_cost, 0.9 * window_energy);
  for (int k = 1; k < nk; ++k) {
    const SE3 reference = Moved(delta[k].data(), start[k].cam_from_world);
    const SE3 difference = ba.keyframes()[k].cam_from_world * reference.inverse();
    std::cout << "keyframe " << k << ": the two minima " << difference.translation().norm() * 1000 << " mm, "
              << RotationAngle(difference.rotation()) * 180 / M_PI << " degrees apart\n";
    EXPECT_LT(difference.translation().norm(), 0.004) << "keyframe " << k;
    EXPECT_LT(RotationAngle(difference.rotation()), 0.1 * M_PI / 180) << "keyframe " << k;
    EXPECT_NEAR(ba.keyframes()[k].a, ab[k][0], 0.01) << "keyframe " << k;
  }
  std::vector<double> change;
  for (size_t i = 0; i < points.size(); ++i) change.push_back(std::abs(ba.points()[i].idepth / idepth[i] - 1));
  std::sort(change.begin(), change.end());
  const double median = change[change.size() / 2], p90 = change[change.size() * 9 / 10];
  std::cout << "inverse depths: median change " << median << ", 90th percentile " << p90 << "\n";
  EXPECT_LT(median, 0.05);
  EXPECT_LT(p90, 0.25);
}

}  // namespace
}  // namespace d3vo

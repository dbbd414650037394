// The windowed bundle adjustment on rendered keyframes with ground-truth depth: it pulls perturbed
// poses back to the truth, keeps them through marginalization, and is deterministic.
#include "vo/window.h"

#include <cmath>
#include <iostream>
#include <memory>

#include "tests/test_util.h"
#include "tests/vo/analytic_image.h"
#include "tools/synth/sequence.h"
#include "vo/pixel_selector.h"

namespace d3vo {
namespace {

struct Keyframes {
  std::unique_ptr<SyntheticSequence> seq;
  std::vector<std::shared_ptr<Frame>> frames;
  std::vector<SyntheticFrame> rendered;
};

Keyframes RenderKeyframes(const std::vector<size_t>& indices) {
  SynthOptions o;
  o.scene = "room";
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
  options.depth_prior_sigma = 0.01;  // The predictor is the renderer's exact depth.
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
  // DSO's distance score never picks one of the newest two keyframes.
  EXPECT_LT(ba.ChooseKeyframeToMarginalize(), 3);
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

TEST(WindowedBundleAdjustment, UncertaintyMapsReplaceTheGradientWeight) {
  const PinholeCamera cam(180, 175, 99.5, 74.5, 200, 150);
  const auto frame = std::make_shared<Frame>(0, 0.0, testing::AnalyticImage(200, 150, 0.0), CameraPyramid(cam, 1));
  const GreyImage sigma(200, 150, 0.1f);
  WindowOptions options;
  options.uncertainty_alpha = 0.05;
  WindowedBundleAdjustment ba(options);
  ba.AddKeyframe(frame, 0, SE3(), 0, 0);
  ASSERT_TRUE(ba.AddPoint(0, Vec2(100, 70), 0.25, 0.25, nullptr, &sigma));
  ASSERT_TRUE(ba.AddPoint(0, Vec2(60, 50), 0.25, 0.25));  // No map: the gradient weight.
  for (float w : ba.points()[0].weight) EXPECT_NEAR(w, 0.05 * 0.05 / (0.05 * 0.05 + 0.1 * 0.1), 1e-6);
  WindowOptions plain_options;
  WindowedBundleAdjustment plain(plain_options);  // alpha = 0: the map is ignored.
  plain.AddKeyframe(frame, 0, SE3(), 0, 0);
  ASSERT_TRUE(plain.AddPoint(0, Vec2(100, 70), 0.25, 0.25, nullptr, &sigma));
  ASSERT_TRUE(plain.AddPoint(0, Vec2(60, 50), 0.25, 0.25));
  EXPECT_EQ(plain.points()[1].weight, ba.points()[1].weight);
  EXPECT_NE(plain.points()[0].weight, ba.points()[0].weight);
}

TEST(WindowedBundleAdjustment, GradientMatchesFiniteDifferencesOnASmoothImage) {
  const PinholeCamera cam(180, 175, 99.5, 74.5, 200, 150);
  WindowOptions options;
  options.gauge_weight = 0;
  options.huber = 255;  // Quadratic over these residuals: the energy is smooth.
  options.outlier_threshold = 500;
  WindowedBundleAdjustment ba(options);
  for (int i = 0; i < 3; ++i) {
    auto frame = std::make_shared<Frame>(i, 0.1 * i, testing::AnalyticImage(200, 150, 0.3 * i), CameraPyramid(cam, 1));
    const SE3 pose = SE3::Exp((Vec6() << 0.02 * i, -0.01 * i, 0.03 * i, 0.002 * i, -0.001 * i, 0.001 * i).finished());
    ba.AddKeyframe(frame, i, pose, 0.02 * i, 1.5 * i);
    for (int y = 50; y < 100; y += 12)
      for (int x = 60; x < 140; x += 12) ba.AddPoint(i, Vec2(x, y), 0.25 + 0.001 * x, 0.25);
  }
  const VecX g = ba.Gradient();
  for (int kf = 0; kf < 3; ++kf) {
    for (int p = 0; p < 8; ++p) {
      const double eps = p == 7 ? 1e-3 : 1e-6;
      Vec8 d = Vec8::Zero();
      d(p) = eps;
      const double numeric = (ba.EnergyAfter(kf, d) - ba.EnergyAfter(kf, -d)) / (2 * eps);
      EXPECT_NEAR(g(8 * kf + p), numeric, 0.03 * std::abs(numeric) + 1e-3 * g.head(24).cwiseAbs().maxCoeff())
          << "keyframe " << kf << " parameter " << p;
    }
  }
}

// D3VO's E_pose between keyframes: its gradient against central differences of the energy, its
// block of the normal equations against the energy's curvature, and its weight.
TEST(WindowedBundleAdjustment, PoseFactorsMatchFiniteDifferences) {
  const PinholeCamera cam(180, 175, 99.5, 74.5, 200, 150);
  WindowOptions options;
  options.gauge_weight = 0;
  options.pose_factor_weight = 1.0;
  WindowedBundleAdjustment ba(options);
  std::vector<SE3> poses;
  for (int i = 0; i < 3; ++i) {
    auto frame = std::make_shared<Frame>(i, 0.1 * i, testing::AnalyticImage(200, 150, 0.3 * i), CameraPyramid(cam, 1));
    poses.push_back(SE3::Exp((Vec6() << 0.3 * i, -0.1 * i, 1.0 * i, 0.05 * i, -0.02 * i, 0.01 * i).finished()));
    ba.AddKeyframe(frame, i, poses.back(), 0.0, 0.0);
  }
  Vec6 sigma;
  sigma << 0.05, 0.04, 0.08, 0.01, 0.02, 0.005;
  const Mat6 information = sigma.cwiseInverse().cwiseAbs2().asDiagonal();
  for (int i = 0; i + 1 < 3; ++i) {
    PoseFactor f;
    f.first_id = i, f.second_id = i + 1;
    // The measurement a few centimetres and tenths of a degree from the estimate.
    const Vec6 off = (Vec6() << 0.03, -0.02, 0.05, 0.004, 0.003, -0.006).finished() * (i + 1);
    f.second_from_first = SE3::Exp(off) * poses[i + 1] * poses[i].inverse();
    f.information = information;
    ba.AddPoseFactor(f);
  }
  EXPECT_GT(ba.PoseFactorEnergy(), 0.0);
  EXPECT_NEAR(ba.Energy(), ba.PoseFactorEnergy(), 1e-9 * ba.Energy());  // No points: nothing else.
  MatX h;
  VecX g;
  ba.NormalEquations(&h, &g);
  const double e0 = ba.Energy();
  for (int kf = 0; kf < 3; ++kf) {
    for (int p = 0; p < 6; ++p) {
      const double eps = 1e-6;
      Vec8 d = Vec8::Zero();
      d(p) = eps;
      const double numeric = (ba.EnergyAfter(kf, d) - ba.EnergyAfter(kf, -d)) / (2 * eps);
      EXPECT_NEAR(g(8 * kf + p), numeric, 1e-4 * std::abs(numeric) + 1e-6 * g.cwiseAbs().maxCoeff())
          << "keyframe " << kf << " parameter " << p;
      // Curvature: Gauss-Newton's J^T Lambda J, exact up to terms of the order of the residual.
      const double step = 1e-4;
      d(p) = step;
      const double curvature = (ba.EnergyAfter(kf, d) + ba.EnergyAfter(kf, -d) - 2 * e0) / (step * step);
      EXPECT_NEAR(h(8 * kf + p, 8 * kf + p), curvature, 0.05 * curvature) << "keyframe " << kf << " parameter " << p;
    }
    // a and b are not touched.
    EXPECT_EQ(h.block(8 * kf + 6, 0, 2, h.cols()).cwiseAbs().maxCoeff(), 0.0);
  }
  // The weight scales it; residual_sigma^2 converts it into the photometric energy's units.
  WindowOptions doubled = options;
  doubled.pose_factor_weight = 2.0;
  doubled.residual_sigma = 4.0;
  WindowedBundleAdjustment ba2(doubled);
  for (int i = 0; i < 3; ++i) {
    auto frame = std::make_shared<Frame>(i, 0.1 * i, testing::AnalyticImage(200, 150, 0.3 * i), CameraPyramid(cam, 1));
    ba2.AddKeyframe(frame, i, poses[i], 0.0, 0.0);
  }
  for (const PoseFactor& f : ba.pose_factors()) ba2.AddPoseFactor(f);
  EXPECT_NEAR(ba2.PoseFactorEnergy(), ba.PoseFactorEnergy() * 2.0 * 16.0 / 64.0, 1e-9 * ba.PoseFactorEnergy());
  // A factor needs both keyframes in the window.
  PoseFactor stray;
  stray.first_id = 1, stray.second_id = 9;
  EXPECT_THROW(ba.AddPoseFactor(stray), InternalError);
}

// Marginalizing a keyframe moves its pose factors into the prior: with the first keyframe held by
// the gauge, the second keeps the factor's information.
TEST(WindowedBundleAdjustment, PoseFactorsAreKeptThroughMarginalization) {
  const PinholeCamera cam(180, 175, 99.5, 74.5, 200, 150);
  WindowOptions options;
  options.pose_factor_weight = 1.0;
  options.residual_sigma = 1.0;
  WindowedBundleAdjustment ba(options);
  for (int i = 0; i < 3; ++i) {
    auto frame = std::make_shared<Frame>(i, 0.1 * i, testing::AnalyticImage(200, 150, 0.3 * i), CameraPyramid(cam, 1));
    ba.AddKeyframe(frame, i, SE3(SO3(), Vec3(0, 0, -1.0 * i)), 0.0, 0.0);
  }
  Vec6 sigma;
  sigma << 0.1, 0.1, 0.2, 0.01, 0.01, 0.02;
  PoseFactor f;
  f.first_id = 0, f.second_id = 1;
  f.second_from_first = SE3(SO3(), Vec3(0, 0, -1.0));
  f.information = sigma.cwiseInverse().cwiseAbs2().asDiagonal();
  ba.AddPoseFactor(f);
  MatX before, after;
  VecX g;
  ba.NormalEquations(&before, &g);
  EXPECT_LT((before.block<6, 6>(8, 8) - f.information).norm(), 1e-9 * f.information.norm());
  ba.MarginalizeOldest();
  EXPECT_TRUE(ba.pose_factors().empty());
  ba.NormalEquations(&after, &g);
  // What was keyframe 1 is now keyframe 0: its pose block is the factor's information (less the
  // tiny share the gauge, 1e8, leaves undetermined).
  EXPECT_LT((after.block<6, 6>(0, 0) - f.information).norm(), 1e-3 * f.information.norm());
  EXPECT_LT((after.block<6, 6>(8, 8)).norm(), 1e-9);  // Keyframe 2 had no factor.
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
  options.depth_prior_sigma = 0.01;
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

// The rendered left image warped with the true right depth is the rendered right image, and the
// virtual stereo residuals vanish at the true depth (the term's geometry and signs).
TEST(VirtualStereo, VirtualRightImageFromTheTrueRightDepthIsTheRightImage) {
  SynthOptions o;
  o.scene = "room";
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

// dE/d(inverse depth) of the virtual stereo term (with the photometric and prior terms) against
// central differences of the energy, on a smooth image where the energy is smooth.
TEST(VirtualStereo, PointGradientMatchesFiniteDifferences) {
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
    for (int x = 0; x < 200; ++x) gentle.at(x, y) = static_cast<float>(60 + 0.8 * x + 0.3 * y + 15 * std::sin(0.015 * x));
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

// The degraded ground-truth predictor: each degradation has the size its option asks for, the
// uncertainty is large exactly where the depth is wrong, and the draws depend on (seed, frame) only.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>
#include <vector>

#include "predictors/oracle_predictor.h"

#include "common/config.h"
#include "tests/test_util.h"
#include "tools/odometry_metrics.h"
#include "tools/synth/layout_writer.h"
#include "tools/synth/sequence.h"
#include "vo/system.h"

namespace d3vo {
namespace {
namespace fs = std::filesystem;

struct Rendered {
  testing::TempDir dir;
  std::unique_ptr<SyntheticSequence> sequence;
  std::unique_ptr<SyntheticGroundTruth> gt;
};

std::unique_ptr<Rendered> Render(const std::string& phenomena, int frames, int width = 192, int height = 96) {
  auto r = std::make_unique<Rendered>();
  SynthOptions options;
  options.frames = frames;
  options.width = width;
  options.height = height;
  options.velodyne = false;
  options.phenomena = Phenomena::Preset(phenomena);
  options.phenomena.motion_blur = 0;
  r->sequence = std::make_unique<SyntheticSequence>(options, 3);
  const LayoutWriter writer(*r->sequence, r->dir.path());
  writer.WriteSequenceFiles();
  for (int i = 0; i < frames; ++i) writer.WriteFrame(r->sequence->Render(static_cast<size_t>(i)));
  r->gt = std::make_unique<SyntheticGroundTruth>(
      (fs::path(writer.DatasetFolder()) / SyntheticGroundTruth::kFolder).string());
  return r;
}

std::vector<double> LogRatios(const GreyImage& depth, const GreyImage& truth) {
  std::vector<double> v;
  for (int i = 0; i < truth.width() * truth.height(); ++i) {
    if (truth.data()[i] > 0 && depth.data()[i] > 0) v.push_back(std::log(depth.data()[i] / truth.data()[i]));
  }
  return v;
}

double Median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

double Std(const std::vector<double>& v) {
  double mean = 0, var = 0;
  for (double x : v) mean += x / v.size();
  for (double x : v) var += (x - mean) * (x - mean) / v.size();
  return std::sqrt(var);
}

TEST(Oracle, EachDegradationHasTheSizeAskedFor) {
  const auto r = Render("none", 3);
  const GreyImage truth = r->gt->ReadDepth(1, Side::kLeft);
  PredictorFrame frame;
  frame.index = 1;
  {  // Exact: the ground truth itself, and the right image's.
    OraclePredictor exact(*r->gt, 0.54, OracleOptions::Preset("exact"));
    const KeyframePrediction p = exact.PredictKeyframe(frame);
    EXPECT_EQ(p.depth, truth);
    EXPECT_EQ(p.right_depth, r->gt->ReadDepth(1, Side::kRight));
    EXPECT_EQ(p.baseline, 0.54);
  }
  OracleOptions o;
  o.noise = 0.1;
  std::vector<double> noisy = LogRatios(OraclePredictor(*r->gt, 0.54, o).PredictKeyframe(frame).depth, truth);
  EXPECT_NEAR(Std(noisy), 0.1, 0.01);
  EXPECT_NEAR(Median(noisy), 0.0, 0.01);
  o = OracleOptions();
  o.scale = 1.1;
  EXPECT_NEAR(Median(LogRatios(OraclePredictor(*r->gt, 0.54, o).PredictKeyframe(frame).depth, truth)), std::log(1.1),
              1e-6);
  o = OracleOptions();
  o.bias = 0.2;
  const std::vector<double> biased = LogRatios(OraclePredictor(*r->gt, 0.54, o).PredictKeyframe(frame).depth, truth);
  EXPECT_LE(*std::max_element(biased.begin(), biased.end()), 0.2 + 1e-6);
  EXPECT_GT(Std(biased), 0.02);  // Not a constant.
  {  // The right depth carries the same smooth bias (one image predicts both), unless told otherwise.
    const GreyImage right_truth = r->gt->ReadDepth(1, Side::kRight);
    for (const bool shared : {true, false}) {
      o.right_shares_bias = shared;
      const KeyframePrediction p = OraclePredictor(*r->gt, 0.54, o).PredictKeyframe(frame);
      double largest = 0;
      for (int i = 0; i < truth.width() * truth.height(); ++i) {
        if (!(truth.data()[i] > 0 && right_truth.data()[i] > 0)) continue;
        const double left_error = std::log(static_cast<double>(p.depth.data()[i]) / truth.data()[i]);
        const double right_error = std::log(static_cast<double>(p.right_depth.data()[i]) / right_truth.data()[i]);
        largest = std::max(largest, std::abs(left_error - right_error));
      }
      if (shared) {
        EXPECT_LT(largest, 1e-5);  // The same field at the same pixel.
      } else {
        EXPECT_GT(largest, 0.05);
      }
    }
  }
  o = OracleOptions();
  o.holes = 0.2;
  const GreyImage holed = OraclePredictor(*r->gt, 0.54, o).PredictKeyframe(frame).depth;
  long surface = 0, missing = 0;
  for (int i = 0; i < truth.width() * truth.height(); ++i) {
    surface += truth.data()[i] > 0;
    missing += truth.data()[i] > 0 && holed.data()[i] == 0;
  }
  EXPECT_NEAR(static_cast<double>(missing) / surface, 0.2, 0.08);  // Holes are placed over the whole image.
}

TEST(Oracle, UncertaintyIsLargeWhereTheDepthIsWrongAndDrawsAreSeeded) {
  const auto r = Render("strong", 8);
  OracleOptions o = OracleOptions::Preset("network");
  OraclePredictor oracle(*r->gt, 0.54, o);
  PredictorFrame frame;
  double flagged_error = 0, other_error = 0, flagged_sigma = 0, other_sigma = 0;
  long flagged = 0, other = 0;
  for (size_t f = 0; f < 8; f += 2) {
    frame.index = f;
    const KeyframePrediction p = oracle.PredictKeyframe(frame);
    const GreyImage truth = r->gt->ReadDepth(f, Side::kLeft), flags = r->gt->ReadFlags(f, Side::kLeft);
    ASSERT_FALSE(flags.empty());
    for (int i = 0; i < truth.width() * truth.height(); ++i) {
      if (!(truth.data()[i] > 0) || p.depth.data()[i] == 0) continue;
      const double error = std::abs(std::log(p.depth.data()[i] / truth.data()[i]));
      // The uncertainty is the error's own measure, exactly.
      ASSERT_NEAR(p.uncertainty.data()[i], o.uncertainty_gain * error + o.uncertainty_floor, 1e-5);
      const bool wrong_surface = (static_cast<int>(flags.data()[i]) & (kMirrorFlag | kMovingFlag | kSpecularFlag)) != 0;
      (wrong_surface ? flagged_error : other_error) += error;
      (wrong_surface ? flagged_sigma : other_sigma) += p.uncertainty.data()[i];
      ++(wrong_surface ? flagged : other);
    }
  }
  ASSERT_GT(flagged, 100);
  EXPECT_GT(flagged_error / flagged, 3 * other_error / other);
  EXPECT_GT(flagged_sigma / flagged, 2.5 * other_sigma / other);

  // The same (seed, frame) gives the same maps; another frame or seed other noise.
  frame.index = 3;
  const GreyImage a = oracle.PredictKeyframe(frame).depth;
  EXPECT_EQ(OraclePredictor(*r->gt, 0.54, o).PredictKeyframe(frame).depth, a);
  o.seed = 2;
  EXPECT_FALSE(OraclePredictor(*r->gt, 0.54, o).PredictKeyframe(frame).depth == a);
  frame.index = 9;
  EXPECT_THROW(oracle.PredictKeyframe(frame), DataError);
}

TEST(Oracle, PairPredictionIsTheTruePoseWithTheConfiguredNoise) {
  const auto r = Render("mild", 6);  // With exposure changes.
  PredictorFrame first, second;
  first.index = 2, second.index = 3;
  const SE3 truth = r->gt->poses()[3].world_from_cam.inverse() * r->gt->poses()[2].world_from_cam;
  OraclePredictor exact(*r->gt, 0.54, OracleOptions());
  const PairPrediction p = *exact.PredictPair(first, second);
  EXPECT_LT((p.second_from_first.inverse() * truth).Log().norm(), 1e-9);
  const FrameExposure e2 = r->gt->exposures()[2], e3 = r->gt->exposures()[3];
  // I_3 = a I_2 + b for the same scene radiance s: (g3 s + b3) = a (g2 s + b2) + b.
  for (double s : {10.0, 100.0, 200.0}) {
    EXPECT_NEAR(e3.left_gain * s + e3.left_bias, p.a * (e2.left_gain * s + e2.left_bias) + p.b, 1e-9);
  }
  OracleOptions noisy;
  noisy.pose_translation_noise = 0.05;
  OraclePredictor oracle(*r->gt, 0.54, noisy);
  std::vector<double> errors;
  for (size_t k = 0; k + 1 < 6; ++k) {
    for (size_t j = 0; j < 6; ++j) {
      first.index = k, second.index = j;
      const SE3 t = r->gt->poses()[j].world_from_cam.inverse() * r->gt->poses()[k].world_from_cam;
      const Vec6 e = (oracle.PredictPair(first, second)->second_from_first * t.inverse()).Log();
      errors.insert(errors.end(), {e[0], e[1], e[2]});
      EXPECT_LT(e.tail<3>().norm(), 1e-9);
    }
  }
  EXPECT_NEAR(Std(errors), 0.05, 0.015);
  EXPECT_NEAR(oracle.PredictPair(first, second)->information(0, 0), 1.0 / (0.05 * 0.05), 1e-6);
  // A scale error of the predicted translations (rotation untouched).
  OracleOptions scaled;
  scaled.pose_scale = 1.03;
  first.index = 2, second.index = 3;
  OraclePredictor scaled_oracle(*r->gt, 0.54, scaled);
  const SE3 s = scaled_oracle.PredictPair(first, second)->second_from_first;
  EXPECT_LT((s.translation() - 1.03 * truth.translation()).norm(), 1e-9);
  EXPECT_LT(RotationAngle(s.rotation() * truth.rotation().inverse()), 1e-9);
}

// ---------------------------------------------------------------- D3VO's terms, end to end

// The VO options of a mode as `d3vo vo --mode NAME` applies them (configs/modes/NAME.json).
VoOptions ModeOptions(const std::string& mode) {
  VoOptions vo;
  const Json file = LoadJsonFile(testing::ConfigDir() + "/modes/" + mode + ".json");
  OptionsFromJson(file.at("vo"), &vo, "vo");
  return vo;
}

struct ModeRun {
  TermUsage usage;
  double ate = 0;  // SE3-aligned, metres.
  Trajectory poses;
};

ModeRun RunMode(const Rendered& r, const std::string& mode, const OracleOptions& oracle_options) {
  OraclePredictor oracle(*r.gt, r.sequence->rig().baseline(), oracle_options);
  VisualOdometry vo(r.sequence->rig().left(), ModeOptions(mode), &oracle);
  Trajectory truth;
  const SE3 first_inv = r.sequence->WorldFromLeft(0).inverse();
  for (size_t i = 0; i < r.sequence->NumFrames(); ++i) {
    const SyntheticFrame f = r.sequence->Render(i, false);
    vo.AddFrame(f.left_grey, f.time, i);
    truth.push_back({f.time, first_inv * f.world_from_left});
  }
  vo.Finish();
  ModeRun run;
  run.usage = vo.Usage();
  run.poses = vo.Poses();
  run.ate = EvaluateAte(PairByIndex(run.poses, truth, "vo", "truth"), Alignment::kSE3).translation.rmse;
  return run;
}

double LargestPoseDifference(const Trajectory& a, const Trajectory& b) {
  double largest = 0;
  for (size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
    largest = std::max(largest, (a[i].world_from_cam.translation() - b[i].world_from_cam.translation()).norm());
  }
  return largest;
}

// Each mode's terms act, and only those: virtual stereo on every keyframe and on the points they
// host, the uncertainty weights on the points and the tracked frames, the pose prior on the
// tracked frames and the pose factors between keyframes. And each term makes the trajectory
// better, on a road with a network-like oracle
// (noise, smooth bias, scale error, holes, wrong depth on flagged surfaces, pose noise): a term
// that is switched on but silently does nothing fails here.
TEST(Oracle, EachModesTermsActAndPay) {
  const auto r = Render("mild", 120, 320, 160);
  const OracleOptions oracle = OracleOptions::Preset("network");
  std::map<std::string, ModeRun> runs;
  for (const std::string mode : {"dso", "dd", "dd+du", "dd+dp", "full"}) {
    runs[mode] = RunMode(*r, mode, oracle);
    const TermUsage& u = runs[mode].usage;
    std::cout << mode << ": ATE " << runs[mode].ate << " m; " << u.Summary(ModeOptions(mode)) << "\n";
    const bool dd = mode != "dso", du = mode == "dd+du" || mode == "full", dp = mode == "dd+dp" || mode == "full";
    EXPECT_EQ(u.frames, 120) << mode;
    EXPECT_GE(u.keyframes, 5) << mode;
    EXPECT_EQ(u.virtual_stereo_keyframes, dd ? u.keyframes : 0) << mode;
    EXPECT_EQ(u.virtual_stereo_points > 100, dd) << mode;
    EXPECT_EQ(u.uncertainty_points > 100, du) << mode;
    EXPECT_EQ(u.uncertainty_tracked_frames, du ? u.frames - 1 : 0) << mode;  // All but the first frame.
    EXPECT_EQ(u.pose_prior_frames > u.frames / 2, dp) << mode;
    EXPECT_EQ(u.pose_factor_keyframes > u.keyframes / 2, dp) << mode;
    EXPECT_EQ(u.pose_hypothesis_frames, 0) << mode;
  }
  // Measured: dso 3.68, dd 2.78, dd+du 0.97, dd+dp 1.32, full 0.43 m (120 frames, 320x160; with
  // vo.virtual_stereo_scale=predicted 2.51, 0.88, 1.19, 0.34 m).
  EXPECT_LT(runs["dd"].ate, 0.85 * runs["dso"].ate);
  EXPECT_LT(runs["dd+du"].ate, 0.85 * runs["dd"].ate);
  EXPECT_LT(runs["dd+dp"].ate, 0.85 * runs["dd"].ate);
  EXPECT_LT(runs["full"].ate, 0.85 * runs["dd+du"].ate);
  EXPECT_GT(LargestPoseDifference(runs["dd+dp"].poses, runs["dd"].poses), 1e-3);
}

}  // namespace
}  // namespace d3vo

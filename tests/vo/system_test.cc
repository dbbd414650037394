// The whole VO on rendered sequences with the renderer's exact depth as the predictor.
#include "vo/system.h"

#include <atomic>
#include <chrono>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <thread>

#include "tests/test_util.h"
#include "tools/odometry_metrics.h"
#include "tools/synth/sequence.h"
#include "vo/mapper.h"

namespace d3vo {
namespace {

// The oracle: the renderer's ground-truth depth of the frame just rendered.
class TrueDepth : public Predictor {
 public:
  void Set(size_t index, const GreyImage& depth) { index_ = index, depth_ = depth; }
  KeyframePrediction PredictKeyframe(const PredictorFrame& frame) override {
    EXPECT_EQ(frame.index, index_);
    KeyframePrediction p;
    p.depth = depth_;
    return p;
  }

 private:
  size_t index_ = 0;
  GreyImage depth_;
};

struct RunResult {
  double ate_rmse = 0, length = 0, t_rel_percent = -1;
  int keyframes = 0, lost = 0;
  double ms_per_frame = 0;
};

// Counts the keyframes that reach the observer.
class CountingObserver : public VoObserver {
 public:
  void OnFrame(const FrameStats&, const SE3&) override { ++frames; }
  void OnKeyframeMarginalized(const WindowKeyframe&, const std::vector<WindowPoint>& points) override {
    ++keyframes;
    points_seen += static_cast<int>(points.size());
  }
  std::atomic<int> frames{0}, keyframes{0}, points_seen{0};
};

RunResult RunOn(SynthScene scene, int frames, int width, int height, const std::string& phenomena = "none",
                const std::string& threading = "single", bool wait_for_keyframe = true) {
  SynthOptions o;
  o.scene = scene;
  o.frames = frames;
  o.width = width, o.height = height;
  o.phenomena = Phenomena::Preset(phenomena);
  const SyntheticSequence seq(o, 2);
  TrueDepth predictor;
  VoOptions vo;
  vo.window.depth_prior_sigma = 0.02;  // The predictor is exact.
  vo.threading = *EnumFromName<Threading>(threading);
  vo.wait_for_keyframe = wait_for_keyframe;
  VisualOdometry system(seq.rig().left(), vo, &predictor);
  CountingObserver observer;
  system.AddObserver(&observer);
  RunResult result;
  Trajectory truth;
  const SE3 first_inv = seq.WorldFromLeft(0).inverse();
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < frames; ++i) {
    const SyntheticFrame f = seq.Render(i, false);
    predictor.Set(i, f.left_depth);
    const FrameStats s = system.AddFrame(f.left_grey, f.time, static_cast<size_t>(i));
    result.keyframes += s.keyframe;
    result.lost += s.status == FrameStatus::kLost || s.status == FrameStatus::kDiverged;
    truth.push_back({f.time, first_inv * f.world_from_left});
  }
  result.ms_per_frame =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count() / frames;
  system.Finish();
  EXPECT_EQ(observer.frames, frames);
  EXPECT_EQ(observer.keyframes, result.keyframes) << "every keyframe is marginalized or finished";
  EXPECT_GT(observer.points_seen, 100 * result.keyframes / 2);
  const Trajectory estimate = system.Poses();
  const PosePairs pairs = PairByIndex(estimate, truth, "vo", "truth");
  result.length = DistanceTravelled(pairs.ground_truth).back();
  result.ate_rmse = EvaluateAte(pairs, Alignment::kSE3).translation.rmse;
  const KittiResult kitti = EvaluateKitti(pairs);
  if (kitti.valid()) result.t_rel_percent = kitti.t_rel_percent;
  return result;
}

void Report(const std::string& name, const RunResult& r) {
  std::cout << name << ": ATE(SE3) " << r.ate_rmse << " m over " << r.length << " m (" << 100 * r.ate_rmse / r.length
            << "%), t_rel " << r.t_rel_percent << "%, " << r.keyframes << " keyframes, " << r.lost << " lost, "
            << r.ms_per_frame << " ms/frame (with rendering)\n";
}

// The engine's targets with the true depth as predictor, phenomena off, 500 frames: ATE after
// SE(3) alignment (no scale correction) below 0.5% of the path, KITTI t_rel below 1%.
// Remembers every frame it was given and checks that each request names the frame whose image
// comes with it.
class IndexCheckingDepth : public Predictor {
 public:
  void Add(size_t index, const SyntheticFrame& f) { frames_[index] = {f.left_grey, f.left_depth}; }
  KeyframePrediction PredictKeyframe(const PredictorFrame& frame) override {
    const size_t index = frame.index;
    const GreyImage& image = *frame.grey;
    KeyframePrediction p;
    const auto it = frames_.find(index);
    EXPECT_TRUE(it != frames_.end()) << "asked for frame " << index << ", which was never given";
    if (it == frames_.end()) return p;
    EXPECT_TRUE(it->second.first == image) << "the depth of frame " << index << " asked for with another image";
    requested.push_back(index);
    p.depth = it->second.second;
    return p;
  }
  std::vector<size_t> requested;

 private:
  std::map<size_t, std::pair<GreyImage, GreyImage>> frames_;
};

// A short road drive at 320x160 without phenomena.
SynthOptions ShortRoad(int frames) {
  SynthOptions o;
  o.scene = SynthScene::kRoad;
  o.frames = frames;
  o.width = 320, o.height = 160;
  o.phenomena = Phenomena::Preset("none");
  return o;
}

TEST(VisualOdometry, ThePredictorIsAskedForTheDatasetsFrameIndex) {
  // Frames 5..24 of a drive without frame 11, as `first_frame = 5` and a skipped frame give them.
  const SyntheticSequence seq(ShortRoad(25), 2);
  IndexCheckingDepth predictor;
  VoOptions vo;
  vo.window.depth_prior_sigma = 0.02;
  VisualOdometry system(seq.rig().left(), vo, &predictor);
  for (size_t i = 5; i < 25; ++i) {
    if (i == 11) continue;
    const SyntheticFrame f = seq.Render(i, false);
    predictor.Add(i, f);
    const FrameStats s = system.AddFrame(f.left_grey, f.time, i);
    EXPECT_EQ(s.source_index, i);
  }
  system.Finish();
  ASSERT_GE(predictor.requested.size(), 2u);
  EXPECT_EQ(predictor.requested.front(), 5u);
  EXPECT_GT(predictor.requested.back(), 11u);
}

// A slow predictor (as DepthNet or stereo matching are): the exact depth after a fixed delay; notes
// the threads it is called on.
class SlowTrueDepth : public Predictor {
 public:
  explicit SlowTrueDepth(int delay_ms) : delay_ms_(delay_ms) {}
  void Add(size_t index, const GreyImage& depth) {
    std::lock_guard<std::mutex> lock(mutex_);
    depths_[index] = depth;
  }
  KeyframePrediction PredictKeyframe(const PredictorFrame& frame) override {
    std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms_));
    std::lock_guard<std::mutex> lock(mutex_);
    threads.insert(std::this_thread::get_id());
    KeyframePrediction p;
    p.depth = depths_.at(frame.index);
    return p;
  }
  std::set<std::thread::id> threads;

 private:
  int delay_ms_;
  std::mutex mutex_;
  std::map<size_t, GreyImage> depths_;
};

// Notes the threads the keyframes are marginalized on (the mapper's).
class MapperThreads : public VoObserver {
 public:
  void OnFrame(const FrameStats&, const SE3&) override {}
  void OnKeyframeMarginalized(const WindowKeyframe&, const std::vector<WindowPoint>&) override {
    std::lock_guard<std::mutex> lock(mutex);
    threads.insert(std::this_thread::get_id());
  }
  std::mutex mutex;
  std::set<std::thread::id> threads;
};

// The keyframe prediction is its own stage: its time is reported as ms_predict, not in the
// backend's; with threading "split" it runs on a thread of its own (started when the tracker
// decides the keyframe), not on the mapper's.
TEST(VisualOdometry, TheKeyframePredictionIsAStageOfItsOwn) {
  const SyntheticSequence seq(ShortRoad(16), 2);
  for (const std::string threading : {"single", "split"}) {
    SCOPED_TRACE(threading);
    const int delay_ms = 100;
    SlowTrueDepth predictor(delay_ms);
    VoOptions vo;
    vo.window.depth_prior_sigma = 0.02;
    vo.threading = *EnumFromName<Threading>(threading);
    vo.window.max_keyframes = 3;  // Keyframes are marginalized (on the mapper's thread) during the run.
    MapperThreads mapper;
    double predict = 0, backend = 0;
    int keyframes = 0;
    {
      VisualOdometry system(seq.rig().left(), vo, &predictor);
      system.AddObserver(&mapper);
      for (size_t i = 0; i < 16; ++i) {
        const SyntheticFrame f = seq.Render(i, false);
        predictor.Add(i, f.left_depth);
        const FrameStats s = system.AddFrame(f.left_grey, f.time, i);
        EXPECT_EQ(s.status == FrameStatus::kLost, false) << i;
        keyframes += s.keyframe;
        predict += s.ms_predict, backend += s.ms_backend;
        // Single: the frame's own mapping work, so exactly the keyframes have a prediction.
        if (threading == "single") {
          EXPECT_EQ(s.keyframe, s.ms_predict >= delay_ms) << i;
        }
      }
      system.Finish();
    }
    ASSERT_GE(keyframes, 3);
    // Split: a frame reports what the mapper has finished by then (the last keyframe's work may
    // come after the last frame).
    EXPECT_GE(predict, delay_ms * (keyframes - 1));
    EXPECT_LT(backend, predict) << "the backend's time leaves the prediction out";
    const std::thread::id caller = std::this_thread::get_id();
    ASSERT_EQ(mapper.threads.size(), threading == "single" ? 1u : 2u);  // Split: the mapper's and Finish's.
    for (const std::thread::id& t : predictor.threads) {
      if (threading == "single") {
        EXPECT_EQ(t, caller);
      } else {
        EXPECT_NE(t, caller);
        EXPECT_EQ(mapper.threads.count(t), 0u) << "the prediction ran on the mapping thread";
      }
    }
  }
}

// track_against = window: after a keyframe the tracker's reference is the window's optimized points
// projected into it (with exact depth: the true depth there), not the prediction's pixels.
TEST(VisualOdometry, TheTrackerCanTrackAgainstTheWindowsPoints) {
  const SyntheticSequence seq(ShortRoad(24), 2);
  TrueDepth predictor;
  VoOptions vo;
  vo.window.depth_prior_sigma = 0.02;
  vo.track_against = TrackAgainst::kWindow;
  VisualOdometry system(seq.rig().left(), vo, &predictor);
  GreyImage keyframe_depth;
  bool previous_was_keyframe = false;
  int checked = 0;
  std::vector<double> errors;
  for (size_t i = 0; i < 24; ++i) {
    const SyntheticFrame f = seq.Render(i, false);
    predictor.Set(i, f.left_depth);
    const FrameStats s = system.AddFrame(f.left_grey, f.time, i);
    EXPECT_NE(s.status, FrameStatus::kLost) << i;
    if (previous_was_keyframe && i > 6) {  // The reference adopted in this frame: keyframe i - 1's.
      ++checked;
      for (const TrackPoint& p : system.ReferencePoints()) {
        float z = 0;
        if (SampleBilinear(keyframe_depth, p.uv.x(), p.uv.y(), &z) && z > 0) {
          errors.push_back(std::abs(1.0 / p.idepth - z) / z);
        }
      }
    }
    previous_was_keyframe = s.keyframe;
    if (s.keyframe) keyframe_depth = f.left_depth;
  }
  system.Finish();
  ASSERT_GT(checked, 0);
  ASSERT_GT(errors.size(), 500u);
  std::sort(errors.begin(), errors.end());
  // The optimized points, not the exact prediction: measured 1.9% off at the median and 5.6% at the
  // 80th percentile on this drive (the prediction would be exact).
  EXPECT_GT(errors[errors.size() / 2], 1e-3);
  EXPECT_LT(errors[errors.size() / 2], 0.03);
  EXPECT_LT(errors[errors.size() * 8 / 10], 0.08);
}

// Deep pose in the front end: the predictor's relative pose is tried first; a wrong one loses to the
// constant-velocity hypothesis and tracking goes on.
class TrueDepthAndPose : public Predictor {
 public:
  TrueDepthAndPose(const SyntheticSequence& seq, double error_m) : seq_(seq), error_m_(error_m) {}
  PredictorCapabilities Capabilities() const override {
    PredictorCapabilities c;
    c.pair = true;
    return c;
  }
  KeyframePrediction PredictKeyframe(const PredictorFrame& frame) override {
    KeyframePrediction p;
    p.depth = seq_.Render(frame.index, false).left_depth;
    return p;
  }
  std::optional<PairPrediction> PredictPair(const PredictorFrame& first, const PredictorFrame& second) override {
    PairPrediction p;
    p.second_from_first =
        SE3(SO3(), Vec3(error_m_, 0, 0)) * seq_.WorldFromLeft(second.index).inverse() * seq_.WorldFromLeft(first.index);
    p.information = information;
    p.nominal_information = nominal;
    ++calls;
    return p;
  }
  int calls = 0;
  Mat6 information = Mat6::Identity();
  bool nominal = false;

 private:
  const SyntheticSequence& seq_;
  double error_m_;
};

TEST(VisualOdometry, ThePredictedPoseIsTheFirstMotionHypothesis) {
  const SyntheticSequence seq(ShortRoad(12), 2);
  for (const double error : {0.0, 5.0}) {
    TrueDepthAndPose predictor(seq, error);
    VoOptions vo;
    vo.window.depth_prior_sigma = 0.02;
    vo.pose_hypothesis = true;  // Hypotheses tried in turn until one tracks well enough (the default).
    VisualOdometry system(seq.rig().left(), vo, &predictor);
    int predicted_won = 0, tried = 0, first_tried = 0;
    for (size_t i = 0; i < 12; ++i) {
      const SyntheticFrame f = seq.Render(i, false);
      const FrameStats s = system.AddFrame(f.left_grey, f.time, i);
      if (i == 0) continue;
      EXPECT_EQ(s.status, FrameStatus::kOk) << "error " << error << " frame " << i;
      EXPECT_TRUE(s.trusted) << "error " << error << " frame " << i;
      EXPECT_TRUE(s.pose_predicted);
      predicted_won += s.hypothesis == 0;
      tried += s.hypotheses_tried;
      if (i == 1) first_tried = s.hypotheses_tried;
    }
    system.Finish();
    EXPECT_EQ(predictor.calls, 11);
    if (error == 0.0) {
      // The first tracked frame tries all three and keeps the lowest RMSE: from the true pose and
      // from the keyframe's they converge to the same pose, and either may win by a hair.
      EXPECT_GE(predicted_won, 10) << "the true pose is good enough at once";
      // The first tracked frame has no RMSE to compare with: it tries all 3 and then the fallback
      // starts (each distinct one over the finest levels, the rotation search's candidates).
      const TrackerOptions t = vo.tracker;
      EXPECT_GE(first_tried, 3);
      EXPECT_LE(first_tried, 3 + 3 + t.rotation_search_candidates);
      EXPECT_EQ(tried - first_tried, 10);
    } else {
      EXPECT_EQ(predicted_won, 0) << "a pose 5 m off never wins";
      EXPECT_GE(tried, 22);
    }
  }
}

// The deep-pose prior in tracking: from the second tracked frame on (the first has no previous
// estimate to start from other than the keyframe itself, which counts) every frame has it, and
// with the true relative poses, held tightly (1 mm, 0.01 degrees), the track stays on the truth
// (within the keyframes' own bundle-adjustment error, 1-2 cm here: the image constrains a frame's
// pose far more than a millimetre prior does, so the prior changes little on a textured road).
TEST(VisualOdometry, EveryTrackedFrameGetsThePredictedPosePrior) {
  const SyntheticSequence seq(ShortRoad(12), 2);
  TrueDepthAndPose predictor(seq, 0.0);
  Vec6 sigma;
  sigma << Vec3::Constant(0.001), Vec3::Constant(0.0002);
  predictor.information = sigma.cwiseInverse().cwiseAbs2().asDiagonal();
  VoOptions vo;
  vo.window.depth_prior_sigma = 0.02;
  vo.tracker.pose_prior_weight = 1.0;
  VisualOdometry system(seq.rig().left(), vo, &predictor);
  for (size_t i = 0; i < 12; ++i) {
    const SyntheticFrame f = seq.Render(i, false);
    const FrameStats s = system.AddFrame(f.left_grey, f.time, i);
    if (i == 0) continue;
    EXPECT_EQ(s.status, FrameStatus::kOk) << i;
    EXPECT_TRUE(s.pose_prior) << i;
    EXPECT_FALSE(s.pose_predicted) << "pose_hypothesis is off";
  }
  const Trajectory poses = system.Poses();
  system.Finish();
  EXPECT_EQ(predictor.calls, 11);
  const SE3 first_inv = seq.WorldFromLeft(0).inverse();
  for (size_t i = 0; i < poses.size(); ++i) {
    const SE3 truth = first_inv * seq.WorldFromLeft(i);
    EXPECT_LT((poses[i].world_from_cam.translation() - truth.translation()).norm(), 0.025) << i;
  }
}

// A predictor whose poses are off by independent noise of 3 cm per axis but which states 0.3 mm
// (100x too confident): its tracking prior drags every frame towards the noise. The online
// calibration learns the noise's size from what the images say.
class NoisyPoses : public Predictor {
 public:
  NoisyPoses(const SyntheticSequence& seq, bool nominal) : seq_(seq), rng_(testing::SeededRng()), nominal_(nominal) {}
  PredictorCapabilities Capabilities() const override {
    PredictorCapabilities c;
    c.pair = true;
    return c;
  }
  KeyframePrediction PredictKeyframe(const PredictorFrame& frame) override {
    KeyframePrediction p;
    p.depth = seq_.Render(frame.index, false).left_depth;
    return p;
  }
  std::optional<PairPrediction> PredictPair(const PredictorFrame& first, const PredictorFrame& second) override {
    std::normal_distribution<double> n(0, kNoise);
    PairPrediction p;
    p.second_from_first = SE3(SO3(), Vec3(n(rng_), n(rng_), n(rng_))) * seq_.WorldFromLeft(second.index).inverse() *
                          seq_.WorldFromLeft(first.index);
    Vec6 stated;
    stated << Vec3::Constant(kNoise / 100), Vec3::Constant(1e-5);
    p.information = stated.cwiseInverse().cwiseAbs2().asDiagonal();
    p.nominal_information = nominal_;
    return p;
  }
  static constexpr double kNoise = 0.03;

 private:
  const SyntheticSequence& seq_;
  std::mt19937_64 rng_;
  bool nominal_;
};

// "on" calibrates any prediction, "auto" (the default) only one whose information is nominal (a
// network's fixed guess), "off" none.
TEST(VisualOdometry, TheOnlineCalibrationLearnsHowWrongThePredictedPosesAre) {
  const SyntheticSequence seq(ShortRoad(30), 2);
  struct Case {
    std::string setting;
    bool nominal;
    bool calibrates;
  };
  for (const Case& c : {Case{"on", false, true}, Case{"auto", true, true}, Case{"auto", false, false},
                        Case{"off", true, false}}) {
    SCOPED_TRACE(c.setting + (c.nominal ? ", nominal information" : ", stated information"));
    NoisyPoses predictor(seq, c.nominal);
    VoOptions vo;
    vo.window.depth_prior_sigma = 0.02;
    vo.tracker.pose_prior_weight = 1.0;
    vo.calibrate_pose_information = *EnumFromName<PoseCalibration>(c.setting);
    vo.pose_calibration_min_samples = 8;
    VisualOdometry system(seq.rig().left(), vo, &predictor);
    int calibrated = 0;
    double sigma = 0;
    for (size_t i = 0; i < 30; ++i) {
      const SyntheticFrame f = seq.Render(i, false);
      const FrameStats s = system.AddFrame(f.left_grey, f.time, i);
      if (c.calibrates) {
        EXPECT_EQ(s.status, i == 0 ? FrameStatus::kFirst : FrameStatus::kOk) << i;
      }
      calibrated += s.pose_calibrated;
      if (s.pose_calibrated) sigma = s.calibrated_translation_sigma;
    }
    system.Finish();
    if (!c.calibrates) {
      EXPECT_EQ(calibrated, 0);
      continue;
    }
    EXPECT_GT(calibrated, 15);  // From the ninth sample on.
    // The stated 0.3 mm is replaced by about the true 3 cm: the images, not the over-confident prior
    // that pulled each frame, set it (the pull is undone: 2.5 cm; with the pull left in, 2.1 cm).
    std::cout << "noisy over-confident poses: calibrated translation error " << sigma << " m (true "
              << NoisyPoses::kNoise << ")\n";
    EXPECT_NEAR(sigma, NoisyPoses::kNoise, 0.2 * NoisyPoses::kNoise);
  }
}

// The drift check: predicted poses off by 2 cm per frame, always the same way, with a stated 5 mm
// (4 standard deviations per frame: no single frame looks wrong) disagree with the tracked motion
// by 12 standard deviations over 20 frames (18 were the track not pulled a little towards them by
// the pose prior); exact predictions agree (0.8). The check waits for 20 predicted steps, and is
// off with a nominal (calibrated) information.
TEST(VisualOdometry, ASteadyDisagreementWithThePredictedPosesIsReported) {
  const SyntheticSequence seq(ShortRoad(30), 2);
  struct Run {
    int untrusted_before = 0, untrusted_after = 0, checked = 0;
    double largest = -1;
  };
  const auto run = [&](double bias, bool nominal) {
    TrueDepthAndPose predictor(seq, bias);
    Vec6 sigma;
    sigma << Vec3::Constant(0.005), Vec3::Constant(0.001);
    predictor.information = sigma.cwiseInverse().cwiseAbs2().asDiagonal();
    predictor.nominal = nominal;
    VoOptions vo;
    vo.window.depth_prior_sigma = 0.02;
    vo.tracker.pose_prior_weight = 1.0;
    vo.max_drift_sigmas = 10;
    VisualOdometry system(seq.rig().left(), vo, &predictor);
    Run result;
    for (size_t i = 0; i < 30; ++i) {
      const SyntheticFrame f = seq.Render(i, false);
      const FrameStats s = system.AddFrame(f.left_grey, f.time, i);
      if (i == 0) continue;
      EXPECT_EQ(s.status, FrameStatus::kOk) << i;
      EXPECT_EQ(s.drift_sigmas >= 0, i >= 20 && !nominal) << i << ": " << s.drift_sigmas;
      result.checked += s.drift_sigmas >= 0;
      result.largest = std::max(result.largest, s.drift_sigmas);
      (i < 20 ? result.untrusted_before : result.untrusted_after) += !s.trusted;
      if (!s.trusted && i >= 20) {
        EXPECT_NE(s.reason.find("from the predicted motions composed"), std::string::npos) << s.reason;
      }
    }
    system.Finish();
    return result;
  };
  const Run exact = run(0.0, false), biased = run(0.02, false), nominal = run(0.02, true);
  std::cout << "drift against the predicted poses over 20 frames: exact " << exact.largest
            << " standard deviations at most, 2 cm per frame " << biased.largest << "\n";
  EXPECT_EQ(exact.checked, 10);
  EXPECT_LT(exact.largest, 3.0);
  EXPECT_EQ(exact.untrusted_before + exact.untrusted_after, 0);
  EXPECT_EQ(biased.untrusted_before, 0);
  EXPECT_EQ(biased.untrusted_after, 10);
  EXPECT_GT(biased.largest, 11.0);
  EXPECT_EQ(nominal.checked, 0);
  EXPECT_EQ(nominal.untrusted_before + nominal.untrusted_after, 0);
}

// Free space: a wall 4 m away fills the new keyframe's depth but for a box at 2 m (pixels 40-59
// square). Points of earlier views: one at 2 m that lands on the wall (the box was there: it
// moved), one on the wall, one on the box, one 10% in front of the wall (within the margin). Only
// the first moved; the box's pixels within 24 px of where it landed lose their depth, the wall's
// and the rest of the box's keep it.
TEST(FreeSpace, APointInFrontOfTheSurfaceSeenMovedAndTheObjectNearItLosesItsDepth) {
  const PinholeCamera cam(100, 100, 50, 50, 100, 100);
  GreyImage depth(100, 100);
  for (int y = 0; y < 100; ++y) {
    for (int x = 0; x < 100; ++x) depth.at(x, y) = x >= 40 && x < 60 && y >= 40 && y < 60 ? 2.0f : 4.0f;
  }
  const auto at = [](double u, double v, double z) { return Vec3((u - 50) / 100 * z, (v - 50) / 100 * z, z); };
  const std::vector<Vec3> points = {at(30, 50, 2.0), at(10, 10, 4.0), at(50, 50, 2.0), at(30, 50, 3.6)};
  std::vector<char> moved;
  EXPECT_EQ(MaskMovedObjects(points, cam, 0.15, 24, &depth, &moved), 1);
  EXPECT_EQ(moved, (std::vector<char>{1, 0, 0, 0}));
  EXPECT_EQ(depth.at(45, 50), 0.0f);
  EXPECT_EQ(depth.at(54, 41), 0.0f);
  EXPECT_EQ(depth.at(55, 50), 2.0f);  // The box beyond the radius.
  EXPECT_EQ(depth.at(30, 50), 4.0f);  // The wall where the moved point landed.
  EXPECT_EQ(depth.at(38, 50), 4.0f);
  std::vector<char> none;
  GreyImage unchanged = depth;
  EXPECT_EQ(MaskMovedObjects({at(10, 10, 4.0)}, cam, 0.15, 24, &unchanged, &none), 0);
  EXPECT_TRUE(unchanged == depth);
}

// The view made plain (grey 128) but for a 41x41 patch at the centre: a degenerate view whose
// patch border stays put in the image.
void PlainButTheCentre(GreyImage* image) {
  const int w = image->width(), h = image->height();
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      if (std::abs(x - w / 2) > 20 || std::abs(y - h / 2) > 20) image->at(x, y) = 128.0f;
    }
}

// Degenerate tracking, detected and recovered from: from frame 6 on the images are plain grey
// but for one small patch (a camera facing a plain wall with one poster), so the points constrain
// the pose poorly. Those frames are reported "degenerate" with the reason, take the predicted
// pose, and the trajectory stays on the truth.
TEST(VisualOdometry, DegenerateTrackingIsReportedAndRecoveredFrom) {
  const SyntheticSequence seq(ShortRoad(14), 2);
  struct Run {
    int degenerate = 0;
    double last_error = 0;
  };
  const auto run = [&](bool detect, bool hold = true) {
    TrueDepthAndPose predictor(seq, 0.0);
    Vec6 sigma;
    sigma << Vec3::Constant(0.01), Vec3::Constant(0.001);
    predictor.information = sigma.cwiseInverse().cwiseAbs2().asDiagonal();
    VoOptions vo;
    vo.window.depth_prior_sigma = 0.02;
    vo.window.pose_factor_weight = 1.0;
    if (!detect) vo.degenerate_sigma = 0, vo.max_motion_jump = 0, vo.max_prediction_sigmas = 0;
    if (!hold) vo.untracked_hold_weight = 0;
    VisualOdometry system(seq.rig().left(), vo, &predictor);
    Run result;
    for (size_t i = 0; i < 14; ++i) {
      SyntheticFrame f = seq.Render(i, false);
      if (i >= 6) PlainButTheCentre(&f.left_grey);
      const FrameStats s = system.AddFrame(f.left_grey, f.time, i);
      if (i == 0) continue;
      if (i < 6 || !detect) {
        // Without the check the degenerate frames say "ok" too: the silent failure.
        EXPECT_EQ(s.status, FrameStatus::kOk) << i;
        EXPECT_GT(s.inlier_ratio, 0.9) << i;
      }
      if (i >= 6) {
        EXPECT_GT(s.weakest_sigma, vo.degenerate_sigma) << i;
      }
      if (s.status == FrameStatus::kDegenerate) {
        ++result.degenerate;
        EXPECT_NE(s.reason.find("weakest direction"), std::string::npos) << s.reason;
      }
    }
    const Trajectory poses = system.Poses();
    system.Finish();
    const SE3 truth = seq.WorldFromLeft(0).inverse() * seq.WorldFromLeft(13);
    result.last_error = (poses.back().world_from_cam.translation() - truth.translation()).norm();
    return result;
  };
  const Run with = run(true), unheld = run(true, false), without = run(false);
  std::cout << "degenerate view: last frame " << with.last_error << " m off with the check, " << unheld.last_error
            << " m with it but the degenerate keyframes optimized freely, " << without.last_error << " m without\n";
  EXPECT_EQ(with.degenerate, 8);  // Frames 6..13.
  EXPECT_EQ(unheld.degenerate, 8);
  EXPECT_EQ(without.degenerate, 0);
  EXPECT_GT(without.last_error, 3.0);
  // The predicted poses are exact here: held at them, the degenerate keyframes stay on the truth;
  // optimized freely, their few patch points slide them along the free directions.
  EXPECT_LT(with.last_error, 0.05);
  EXPECT_GT(unheld.last_error, 5 * with.last_error);
}

// The constant-velocity motion prior (vo.motion_prior) on the same view that goes plain but for
// one small patch, with the true depth and no pose prediction, the degenerate check off. The
// patch's border stays put in the image, a strong cue for no motion: without the prior the first
// plain frame jumps metres (a wrong minimum), with it that frame stays within decimetres of the
// truth. Later plain frames pull away from the prior until they are flagged untrusted, and the
// prior then waits for `history` trusted frames (a wrong motion is not carried on): the drive ends
// about half as far off. It applies only where no predicted pose prior does.
TEST(VisualOdometry, TheMotionPriorHoldsAViewThatGoesPlain) {
  const SyntheticSequence seq(ShortRoad(14), 2);
  struct Run {
    double first_plain_error = 0, last_error = 0;
    int with_prior = 0, untrusted = 0;
  };
  const auto run = [&](bool motion_prior) {
    TrueDepth predictor;
    VoOptions vo;
    vo.window.depth_prior_sigma = 0.02;
    vo.degenerate_sigma = 0;
    vo.motion_prior.enabled = motion_prior;
    VisualOdometry system(seq.rig().left(), vo, &predictor);
    Run result;
    const SE3 first_inv = seq.WorldFromLeft(0).inverse();
    for (size_t i = 0; i < 14; ++i) {
      SyntheticFrame f = seq.Render(i, false);
      if (i >= 6) PlainButTheCentre(&f.left_grey);
      predictor.Set(i, f.left_depth);
      const FrameStats s = system.AddFrame(f.left_grey, f.time, i);
      EXPECT_FALSE(s.pose_prior) << i;
      result.with_prior += s.motion_prior;
      result.untrusted += !s.trusted;
      const double error =
          (system.Poses().back().world_from_cam.translation() - (first_inv * seq.WorldFromLeft(i)).translation()).norm();
      if (i == 6) result.first_plain_error = error;
      if (i == 13) result.last_error = error;
    }
    system.Finish();
    return result;
  };
  const Run on = run(true), off = run(false);
  std::cout << "view going plain, no pose prediction: first plain frame " << on.first_plain_error << " m off with the "
            << "motion prior, " << off.first_plain_error << " m without; last frame " << on.last_error << " against "
            << off.last_error << " m (" << on.with_prior << " frames had the prior)\n";
  EXPECT_EQ(off.with_prior, 0);
  // From the third frame on, but where the previous frame is not on the reference or a flagged
  // frame is among the last three.
  EXPECT_GE(on.with_prior, 6);
  EXPECT_GE(on.untrusted, 1);
  EXPECT_LE(on.with_prior + on.untrusted, 13);
  EXPECT_GT(off.first_plain_error, 5.0);
  EXPECT_LT(on.first_plain_error, 0.5);
  EXPECT_LT(on.last_error, 0.7 * off.last_error);
}

TEST(VisualOdometry, RoadOf500FramesMeetsTheAccuracyTargets) {
  const RunResult r = RunOn(SynthScene::kRoad, 500, 320, 160);
  Report("road", r);
  EXPECT_EQ(r.lost, 0);
  EXPECT_LT(r.ate_rmse, 0.005 * r.length);
  ASSERT_GE(r.t_rel_percent, 0.0) << "the drive should be longer than 100 m";
  EXPECT_LT(r.t_rel_percent, 1.0);
}

TEST(VisualOdometry, RoomOf500FramesMeetsTheAccuracyTarget) {
  const RunResult r = RunOn(SynthScene::kRoom, 500, 240, 160);
  Report("room", r);
  EXPECT_EQ(r.lost, 0);
  EXPECT_LT(r.ate_rmse, 0.005 * r.length);
}

// With exposure changes, speculars, mirrors, moving objects, noise: the whole sequence is tracked.
TEST(VisualOdometry, TracksThroughThePhenomena) {
  for (const SynthScene s : {SynthScene::kRoad, SynthScene::kRoom}) {
    const std::string scene = EnumName(s);
    const RunResult r = RunOn(s, 150, 240, 160, "strong");
    Report(scene + " (strong phenomena)", r);
    EXPECT_EQ(r.lost, 0) << scene;
    EXPECT_LT(r.ate_rmse, 0.02 * r.length) << scene;
  }
}

// The mapping in a thread of its own: the same accuracy (the tracker waits for each new
// reference, the optimization overlaps with tracking), every keyframe reaches the observer.
TEST(VisualOdometry, SplitThreadsTrackAsWell) {
  const RunResult single = RunOn(SynthScene::kRoom, 150, 240, 160, "none", "single");
  const RunResult split = RunOn(SynthScene::kRoom, 150, 240, 160, "none", "split");
  const RunResult no_wait = RunOn(SynthScene::kRoom, 150, 240, 160, "none", "split", false);
  Report("room (single thread)", single);
  Report("room (tracking and mapping threads)", split);
  Report("room (tracking and mapping threads, not waiting for keyframes)", no_wait);
  for (const RunResult* r : {&split, &no_wait}) {
    EXPECT_EQ(r->lost, 0);
    EXPECT_LT(r->ate_rmse, 0.005 * r->length);
    EXPECT_LT(r->ate_rmse, 2 * single.ate_rmse + 0.001);
  }
}

// Split, wait_for_keyframe false: a frame that becomes a keyframe does not wait for its prediction
// (the tracker goes on against the previous reference); with the default it does.
TEST(VisualOdometry, WithoutWaitingAKeyframeFrameReturnsBeforeItsPrediction) {
  const SyntheticSequence seq(ShortRoad(20), 2);
  for (const bool wait : {true, false}) {
    SCOPED_TRACE(wait ? "waiting" : "not waiting");
    const int delay_ms = 300;
    SlowTrueDepth predictor(delay_ms);
    VoOptions vo;
    vo.window.depth_prior_sigma = 0.02;
    vo.threading = Threading::kSplit;
    vo.wait_for_keyframe = wait;
    VisualOdometry system(seq.rig().left(), vo, &predictor);
    int checked = 0;
    for (size_t i = 0; i < 20 && checked < 2; ++i) {
      const SyntheticFrame f = seq.Render(i, false);
      predictor.Add(i, f.left_depth);
      const FrameStats s = system.AddFrame(f.left_grey, f.time, i);
      EXPECT_EQ(s.status == FrameStatus::kLost, false) << i;
      if (i == 0 || !s.keyframe) continue;
      ++checked;
      if (wait) {
        EXPECT_GE(s.ms_total, delay_ms) << "keyframe " << i << " did not wait for its reference";
      } else {
        EXPECT_LT(s.ms_total, delay_ms) << "keyframe " << i << " waited for its prediction";
      }
    }
    EXPECT_EQ(checked, 2);
    system.Finish();
  }
}

// A predictor failing in the mapping thread: the error reaches the caller, the poses so far stay.
class FailingDepth : public Predictor {
 public:
  KeyframePrediction PredictKeyframe(const PredictorFrame& frame) override {
    KeyframePrediction p;
    if (frame.index >= 12) {
      p.depth = GreyImage(8, 8, 1.0f);  // The wrong size.
    } else {
      p.depth = GreyImage(frame.grey->width(), frame.grey->height(), 5.0f);
    }
    return p;
  }
};

TEST(VisualOdometry, MappingErrorsReachTheCallerInBothModes) {
  for (const std::string threading : {"single", "split"}) {
    SCOPED_TRACE(threading);
    SynthOptions o;
    o.scene = SynthScene::kRoom;
    o.frames = 40;
    o.width = 240, o.height = 160;
    o.phenomena = Phenomena::Preset("none");
    const SyntheticSequence seq(o, 2);
    FailingDepth predictor;
    VoOptions vo;
    vo.threading = *EnumFromName<Threading>(threading);
    vo.keyframes.max_interval = 4;
    VisualOdometry system(seq.rig().left(), vo, &predictor);
    int added = 0;
    EXPECT_THROW_WITH(
        {
          for (int i = 0; i < o.frames; ++i) {
            system.AddFrame(seq.Render(i, false).left_grey, 0.05 * i, static_cast<size_t>(i));
            ++added;
          }
          system.Finish();
        },
        DataError, "predicted depth");
    EXPECT_GE(added, 12) << threading;
    EXPECT_LE(added, 16) << threading;
  }
}

}  // namespace
}  // namespace d3vo

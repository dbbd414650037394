// The monocular VO system: coarse tracking of every frame against the newest keyframe, DSO's
// keyframe criteria, immature points (candidates with the predictor's depth, refined along the
// epipolar line) activated into the windowed bundle adjustment with marginalization.
//
// Threading: "single" (the default) runs everything in the caller's thread, deterministically.
// "split" moves the mapping (epipolar traces, keyframes: depth prediction, pixel selection,
// activation, bundle adjustment, marginalization) to a thread of its own, as DSO does: the caller
// tracks against the newest keyframe the mapper has published, which may lag a keyframe behind.
#pragma once

#include <chrono>
#include <condition_variable>
#include <deque>
#include <exception>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "common/camera.h"
#include "common/config.h"
#include "common/trajectory.h"
#include "vo/coarse_tracker.h"
#include "vo/immature_point.h"
#include "vo/pixel_selector.h"
#include "vo/predictor.h"
#include "vo/step_check.h"
#include "vo/window.h"

namespace d3vo {

// VoOptions' closed choices (each documented at its field).
enum class Marginalize { kDistance, kOldest };
constexpr std::array<EnumChoice<Marginalize>, 2> EnumChoices(Marginalize) {
  return {{{Marginalize::kDistance, "distance"}, {Marginalize::kOldest, "oldest"}}};
}
enum class Threading { kSingle, kSplit };
constexpr std::array<EnumChoice<Threading>, 2> EnumChoices(Threading) {
  return {{{Threading::kSingle, "single"}, {Threading::kSplit, "split"}}};
}
enum class TrackAgainst { kPrediction, kWindow, kBoth };
constexpr std::array<EnumChoice<TrackAgainst>, 3> EnumChoices(TrackAgainst) {
  return {{{TrackAgainst::kPrediction, "prediction"}, {TrackAgainst::kWindow, "window"}, {TrackAgainst::kBoth, "both"}}};
}
enum class VirtualStereoScale { kLeft, kPredicted };
constexpr std::array<EnumChoice<VirtualStereoScale>, 2> EnumChoices(VirtualStereoScale) {
  return {{{VirtualStereoScale::kLeft, "left"}, {VirtualStereoScale::kPredicted, "predicted"}}};
}
enum class PoseCalibration { kAuto, kOn, kOff };
constexpr std::array<EnumChoice<PoseCalibration>, 3> EnumChoices(PoseCalibration) {
  return {{{PoseCalibration::kAuto, "auto"}, {PoseCalibration::kOn, "on"}, {PoseCalibration::kOff, "off"}}};
}
// A frame's outcome (FrameStats::status): tracked, lost or diverged (TrackResult), tracked but
// not trusted (degenerate: it took the motion prior's pose), or the first frame.
enum class FrameStatus { kOk, kLost, kDiverged, kDegenerate, kFirst };
constexpr std::array<EnumChoice<FrameStatus>, 5> EnumChoices(FrameStatus) {
  return {{{FrameStatus::kOk, "ok"},
           {FrameStatus::kLost, "lost"},
           {FrameStatus::kDiverged, "diverged"},
           {FrameStatus::kDegenerate, "degenerate"},
           {FrameStatus::kFirst, "first"}}};
}

struct KeyframePolicyOptions {
  // DSO's criterion: a new keyframe when global_weight x (the weighted flow and exposure change
  // below) exceeds 1. DSO's weight is 1; 0.5 measured better here with fewer keyframes
  // (docs/results/2026-12-20-vo.md, VO speed: exact depth, road and room, and a network-like oracle).
  double global_weight = 0.5;
  double flow_translation_weight = 0.04;  // x (640 + 480) / (w + h): RMS flow (translation only) share.
  double flow_weight = 0.02;              // x (640 + 480) / (w + h): RMS flow (full motion) share.
  double exposure_weight = 2.0;           // x |a| (relative log gain to the keyframe).
  double residual_growth = 2.0;           // New keyframe when the RMSE exceeds this x the first one.
  int max_interval = 10;                  // Frames between keyframes at most.

  template <class V>
  void VisitFields(V& v) {
    v("global_weight", global_weight);
    v("flow_translation_weight", flow_translation_weight);
    v("flow_weight", flow_weight);
    v("exposure_weight", exposure_weight);
    v("residual_growth", residual_growth);
    v("max_interval", max_interval);
  }
  void Check(const std::string& prefix) const;
};

struct VoOptions {
  int pyramid_levels = 0;         // 0: as many as keep the coarsest level >= 24 pixels high.
  int points_per_keyframe = 400;  // Points each keyframe adds to the bundle adjustment.
  // Immature candidates per keyframe, x points_per_keyframe: traced on the frames tracked against
  // the keyframe; the next keyframe activates points_per_keyframe of those not found outliers.
  double candidates_factor = 2.0;
  // Motion hypotheses are tried in turn until one tracks with an RMSE within this x the previous
  // frame's (as DSO) and the latest first RMSE on a keyframe; 0: all are tried and the best kept.
  double hypothesis_rmse_ratio = 1.5;
  // Which keyframe leaves a full window: distance (DSO's rules: a keyframe with under 5% of its
  // points visible in the newest or a large exposure change, else the highest distance score), or
  // oldest. Measured with the exact depth on 16 drives (docs/results/2026-12-20-vo.md, VO speed): distance has the
  // lower ATE on 15 and t_rel on 7 of the 8 roads, the room's ATE about halved, and with a network-like oracle the
  // lower error too; the frames' steps on the road are noisier (90th percentile of the step error 10-15 mm against 7-13
  // mm per 1 m frame), the keyframes' optimized poses departing further from the tracked ones. With stereo-matched
  // depth oldest is better on the road (t_rel 0.26-0.35% against 0.30-0.55%), distance in the room.
  Marginalize marginalize = Marginalize::kDistance;
  Threading threading = Threading::kSingle;  // single (deterministic) | split (mapping in its own thread).
  // split: a frame that becomes a keyframe waits until the mapper has published it as the new
  // reference (its prediction and points), so the next frame tracks against it. false: DSO's way:
  // the tracker goes on against the previous reference until the new one is published (no frame
  // waits for the keyframe's prediction or the backend; no further keyframe is decided meanwhile,
  // but for a frame that does not track).
  bool wait_for_keyframe = true;
  // What the tracker's reference depth is: "prediction" (the predictor's depth of the newest
  // keyframe's pixels), "window" (DSO's: the window's bundle-adjusted points projected into the
  // newest keyframe, republished after every optimization) or "both" (the window's points, and the
  // prediction where none of them lands).
  TrackAgainst track_against = TrackAgainst::kPrediction;
  // The scale of the virtual stereo term's right depth: "left" (the right-depth map rescaled per
  // keyframe to agree with the left one in the median, RightToLeftDepthScale: the term then adds
  // the right head's shape, not a second, disagreeing scale) or "predicted" (as the network gives
  // it). Measured: docs/trained_model_terms.md.
  VirtualStereoScale virtual_stereo_scale = VirtualStereoScale::kLeft;
  // D3VO's deep pose in the front end: the predictor's relative pose from the previous frame (PoseNet)
  // is the first motion hypothesis, before constant velocity and no motion (false: DSO's).
  bool pose_hypothesis = false;
  // Degenerate tracking: a frame whose image constrains its pose along some direction with a
  // standard deviation above `degenerate_sigma` metres (TrackResult::weakest_sigma; 0: no check),
  // or whose tracked motion is implausible against the motion prior, is reported "degenerate" and
  // takes the prior's pose; then, as after a lost frame, a new keyframe starts from it with new
  // predicted depth. Implausible: further from every motion prior there is than its limit: from
  // the predictor's relative pose, more than `max_prediction_sigmas` of its standard deviations
  // (Mahalanobis, with the prediction's information); from constant velocity, more than
  // `max_motion_jump` x its motion + `min_motion_jump` metres (rotations counted at the reference
  // points' median depth). 0: that prior is not consulted. Constant velocity (known from the
  // third frame) is always among them: a poor pose network alone never marks a frame.
  double degenerate_sigma = 0.02;
  // The motion checks are off by default: on a fresh road drive with a trained model a turn's onset
  // (rotation counted at 15-20 m) looked like a jump, and the recovery from the poor pose network
  // then cascaded (199 of 500 frames). Suggested when used: 10 standard deviations, 0.5.
  double max_prediction_sigmas = 0.0;
  double max_motion_jump = 0.0;
  double min_motion_jump = 0.05;
  // A keyframe made from a frame that did not track (lost or degenerate) keeps the motion prior's
  // pose in the bundle adjustment: held there by a prior of this weight (per squared tangent unit,
  // as the gauge's), so its photometric terms cannot slide it where its image leaves it free.
  // 0: such keyframes are optimized like the others.
  double untracked_hold_weight = 1e10;
  // Calibrates the predictor's relative-pose information online (PoseErrorCalibration): after
  // `pose_calibration_min_samples` frames that tracked well, the Dp priors and factors use the
  // per-axis variance of the prediction's error as the images alone see it (exponentially
  // weighted over `pose_calibration_window` frames) instead of the predictor's stated information.
  // "auto": only predictions whose information is nominal (PairPrediction::nominal_information:
  // the model's PoseNet); "on": every prediction; "off": none.
  PoseCalibration calibrate_pose_information = PoseCalibration::kAuto;
  int pose_calibration_window = 100;
  int pose_calibration_min_samples = 20;
  int max_queued_frames = 8;      // split: tracking waits while this many frames await mapping.
  StepCheckOptions step_check;    // Tracked frames reported untrusted (FrameStats::trusted).
  PixelSelectorOptions selector;  // Pixels of a keyframe (the tracker uses all of them).
  TrackerOptions tracker;
  ImmatureOptions immature;
  WindowOptions window;
  KeyframePolicyOptions keyframes;

  template <class V>
  void VisitFields(V& v) {
    v("pyramid_levels", pyramid_levels);
    v("points_per_keyframe", points_per_keyframe);
    v("candidates_factor", candidates_factor);
    v("hypothesis_rmse_ratio", hypothesis_rmse_ratio);
    v("marginalize", marginalize);
    v("threading", threading);
    v("wait_for_keyframe", wait_for_keyframe);
    v("track_against", track_against);
    v("pose_hypothesis", pose_hypothesis);
    v("virtual_stereo_scale", virtual_stereo_scale);
    v("degenerate_sigma", degenerate_sigma);
    v("untracked_hold_weight", untracked_hold_weight);
    v("calibrate_pose_information", calibrate_pose_information);
    v("pose_calibration_window", pose_calibration_window);
    v("pose_calibration_min_samples", pose_calibration_min_samples);
    v("max_prediction_sigmas", max_prediction_sigmas);
    v("max_motion_jump", max_motion_jump);
    v("min_motion_jump", min_motion_jump);
    v("max_queued_frames", max_queued_frames);
    v("step_check", step_check);
    v("selector", selector);
    v("tracker", tracker);
    v("immature", immature);
    v("window", window);
    v("keyframes", keyframes);
  }
  void Check(const std::string& prefix) const;
};

struct FrameStats {
  size_t index = 0;         // The VO's count: 0 for the first frame it was given.
  size_t source_index = 0;  // The frame's index in its dataset (as given to AddFrame).
  double timestamp = 0.0;
  bool keyframe = false;
  FrameStatus status = FrameStatus::kFirst;
  std::string reason;          // Why the status is not ok or the frame not trusted (empty otherwise).
  // false: tracked (status ok) but with a step the VO does not believe (StepCheck): its pose is
  // kept, and the trajectory from here on may carry its error.
  bool trusted = true;
  double rmse = 0.0;           // Tracking RMSE (grey levels).
  double weakest_sigma = 0.0;  // The image's weakest pose constraint (TrackResult::weakest_sigma, metres).
  double motion_jump = 0.0;    // Distance of the tracked motion from the motion prior (metres; see degenerate_sigma).
  double prediction_sigmas = 0.0;  // ... in the predicted pose's standard deviations (Mahalanobis), when predicted.
  int residuals = 0;
  double inlier_ratio = 0.0;
  int tracker_iterations = 0;
  int hypotheses_tried = 0;
  int hypothesis = -1;           // The motion hypothesis tracking started from (0 = the first).
  bool pose_predicted = false;   // The first hypothesis was the predictor's pose (pose_hypothesis).
  bool pose_prior = false;       // Tracking had the predictor's pose prior (tracker.pose_prior_weight).
  bool pose_factor = false;      // Keyframes: linked to the previous one by a pose factor (window.pose_factor_weight).
  bool pose_calibrated = false;  // The prediction's information came from the online calibration.
  // The calibration's current translation error of the prediction (metres, RMS over the axes; 0
  // until it is ready).
  double calibrated_translation_sigma = 0.0;
  double keyframe_score = 0.0;
  int active_points = 0;                     // In the window after this frame.
  int immature_points = 0;                   // Candidates of the reference keyframe not dropped.
  int traced_good = 0, traced_outliers = 0;  // Epipolar traces of this frame.
  int activated_points = 0;                  // Keyframes: candidates activated into the window.
  // With threading "split", the mapping fields (traces, activation, active points, backend time)
  // describe the latest keyframe the mapper has finished, not necessarily this frame.
  double affine_a = 0.0, affine_b = 0.0;  // Relative to the reference keyframe.
  // ms_predict: keyframes: the predictor's keyframe prediction (depth, ...: the network, the
  // stereo matching), reported apart from the backend; with threading "split" it runs on its own
  // thread from the moment the tracker decides the keyframe, beside the mapper's unfinished work.
  // ms_pose: the predictor's frame-pair prediction (PoseNet) when the mode uses predicted poses,
  // reported apart from ms_tracking (which is the rest of the tracker's time).
  double ms_tracking = 0.0, ms_pose = 0.0, ms_trace = 0.0, ms_predict = 0.0, ms_backend = 0.0, ms_total = 0.0;
};

// How often each of D3VO's terms acted in a run (VisualOdometry::Usage): a term that is on and
// acted on nothing is a configuration that does not do what it says.
struct TermUsage {
  int frames = 0, keyframes = 0;
  int virtual_stereo_keyframes = 0;     // Keyframes given a virtual right image (Dd).
  long virtual_stereo_points = 0;       // Points activated on such keyframes: each has a virtual stereo residual.
  double virtual_stereo_scale_sum = 0;  // Sum over those keyframes of the right depth's rescaling (1: none).
  long uncertainty_points = 0;          // Points activated with weights from the predicted uncertainty (Du).
  int uncertainty_tracked_frames = 0;   // Frames tracked with uncertainty weights on the reference's points.
  int pose_prior_frames = 0;            // Frames tracked with the predicted pose as a prior (Dp).
  int pose_factor_keyframes = 0;        // Keyframes linked to the previous one by a pose factor.
  int pose_hypothesis_frames = 0;       // Frames whose first motion hypothesis was the predicted pose.
  // One line for logs: each term that is on, with its counts.
  std::string Summary(const VoOptions& options) const;
};

// Throws ConfigError naming the term and its option when a term is on that the predictor cannot
// feed (virtual stereo without a right depth, uncertainty weights without an uncertainty, pose
// priors, factors or hypotheses without pair predictions).
void VerifyTermsHaveInputs(const VoOptions& options, const PredictorCapabilities& predictor);

// Receives read-only snapshots after every frame. With threading "split",
// OnKeyframeMarginalized is called from the mapping thread.
class VoObserver {
 public:
  virtual ~VoObserver() = default;
  virtual void OnFrame(const FrameStats& stats, const SE3& world_from_cam) = 0;
  virtual void OnKeyframeMarginalized(const WindowKeyframe& keyframe, const std::vector<WindowPoint>& points) = 0;
};

class VisualOdometry {
 public:
  VisualOdometry(const PinholeCamera& camera, const VoOptions& options, Predictor* predictor);
  ~VisualOdometry();
  VisualOdometry(const VisualOdometry&) = delete;
  VisualOdometry& operator=(const VisualOdometry&) = delete;

  // Processes the next frame (grey, [0, 255], the camera's size). Throws DataError on a wrong size;
  // an error of the mapping thread is rethrown here (or by Poses / Finish).
  // `source_index` is the frame's index in its dataset: what the predictor is asked for (frames may
  // start anywhere and skip). `colour`, when given, is the same image in RGB [0, 1]: what the
  // predictor gets beside the grey one (a network trained on colour must see colour at run time).
  FrameStats AddFrame(const GreyImage& image, double timestamp, size_t source_index, const RgbImage* colour = nullptr);
  // The tracker's current reference points (pixel and inverse depth in the reference keyframe), as
  // last adopted: the prediction's or the window's (track_against).
  const std::vector<TrackPoint>& ReferencePoints() const { return reference_points_; }
  // world_from_cam of every frame so far (world = the first camera), keyframes at their latest
  // estimates and other frames relative to their reference keyframe. Waits for the mapping; after
  // an error of the mapping thread, the poses up to it.
  Trajectory Poses();
  void AddObserver(VoObserver* observer) { observers_.push_back(observer); }
  // Waits for the mapping and marginalizes what is left in the window (observers receive its
  // keyframes).
  void Finish();
  const std::vector<PinholeCamera>& cameras() const { return cameras_; }
  // How often each term acted so far (waits for the mapping).
  TermUsage Usage();

 private:
  struct FrameRecord {
    double timestamp;
    int reference_id;  // Keyframe the pose is relative to.
    SE3 cur_from_ref;
  };
  // Work for the mapper: a tracked frame to trace candidates in, or to make a keyframe of.
  struct MappingJob {
    std::shared_ptr<Frame> frame;
    size_t index = 0;         // The VO's count.
    size_t source_index = 0;  // The dataset's index (for the predictor).
    bool keyframe = false;
    bool tracked = false;
    int reference_id = -1;  // What the tracker tracked against.
    SE3 cur_from_ref;
    AffineBrightness affine;
    // Keyframes: the predictor's motion from the previous keyframe (frame-to-frame predictions
    // composed, covariance propagated), for the window's pose factor.
    std::optional<PoseFactor> pose_factor;
    // Keyframes with threading "split": the prediction, started when the keyframe was decided
    // (invalid: the mapper asks the predictor itself).
    std::shared_future<std::pair<KeyframePrediction, double>> prediction;  // And its milliseconds.
  };
  // What the mapper tells the tracker after a keyframe: the new reference and keyframe poses.
  struct Publication {
    std::shared_ptr<const Frame> frame;
    int reference_id = -1;
    std::vector<TrackPoint> points;
    std::vector<std::pair<int, SE3>> poses;  // Keyframes in the window and newly marginalized ones.
  };
  // What the last mapping job did.
  struct MappingStats {
    int active_points = 0, immature_points = 0, activated_points = 0, traced_good = 0, traced_outliers = 0;
    double ms_trace = 0.0, ms_predict = 0.0, ms_backend = 0.0;
  };

  // Mapper side (the mapping thread with "split").
  void RunJob(const MappingJob& job);
  // Returns how many candidates it activated. `ms_predict`: the keyframe prediction's own time;
  // `ms_waited`: how long the mapper spent on it (the whole call, or waiting for one started
  // early), which the backend's time leaves out.
  int MakeKeyframe(const MappingJob& job, double* ms_predict, double* ms_waited);
  std::pair<KeyframePrediction, double> PredictKeyframe(const Frame& frame, size_t source_index) const;
  // Returns the good and outlier traces.
  std::pair<int, int> TraceCandidates(const MappingJob& job);
  int ActivateCandidates();
  void InheritWindowDepth(const PinholeCamera& camera, const SE3& cam_from_world, int new_id, GreyImage* depth) const;
  SE3 MapperCamFromWorld(int id) const;
  // A new tracking reference (when `reference`) and the window's keyframe poses.
  void Publish(const std::shared_ptr<const Frame>& reference, std::vector<TrackPoint> points,
               std::vector<std::pair<int, SE3>> marginalized);
  void MappingLoop();
  // Tracker side.
  void Submit(MappingJob job);
  void AdoptPublication();
  void WaitForMapping(bool rethrow);
  void WaitForReference(int id);
  void RethrowMappingError();
  SE3 KeyframeCamFromWorld(int id) const;
  double KeyframeScore(const SE3& cur_from_ref, const AffineBrightness& affine) const;

  std::vector<PinholeCamera> cameras_;
  VoOptions options_;
  Predictor* predictor_;
  std::vector<VoObserver*> observers_;

  // Mapper state.
  WindowedBundleAdjustment window_;
  std::vector<std::pair<int, SE3>> final_keyframes_;  // Marginalized keyframes: id, cam_from_world.
  std::vector<ImmaturePoint> candidates_;             // Immature points of the newest keyframe.
  int candidates_host_ = -1;
  // The window's active points projected into its newest keyframe (merged per pixel, nearest wins),
  // with the prediction's `fill` points where none lands (track_against = both).
  std::vector<TrackPoint> WindowReference(const std::vector<TrackPoint>& fill) const;
  GreyImage candidates_depth_;        // The predictor's depth of the newest keyframe.
  GreyImage candidates_uncertainty_;  // Its uncertainty (empty when the predictor gives none).

  // Tracker state.
  CoarseTracker tracker_;
  std::vector<FrameRecord> records_;
  GreyImage last_image_;  // The previous frame (for the predictor's pair prediction).
  RgbImage last_colour_;  // ... in colour, when it was given.
  size_t last_source_index_ = 0;
  double last_timestamp_ = 0;
  std::map<int, SE3> keyframe_poses_;  // As last published.
  std::vector<TrackPoint> reference_points_;
  int reference_id_ = -1;
  double reference_rmse_ = -1;            // First tracking RMSE against the current reference.
  double first_rmse_ = -1;                // The latest such first RMSE (kept across keyframes).
  double last_rmse_ = -1;                 // Tracking RMSE of the previous frame (-1: it did not track).
  AffineBrightness last_affine_;          // The previous frame's brightness relative to ...
  int last_affine_reference_ = -1;        // ... this keyframe (-1: none).
  Mat6 last_information_ = Mat6::Zero();  // The previous frame's pose information (tracking).
  // The predicted motion since the newest keyframe (frame-to-frame predictions composed) and its
  // information (zero: exact); invalid when a frame on the way had no prediction.
  bool chain_valid_ = false;
  SE3 chain_;
  Mat6 chain_information_ = Mat6::Zero();
  PoseErrorCalibration pose_calibration_;  // vo.calibrate_pose_information.
  StepCheck step_check_;                   // vo.step_check.
  bool UsesPredictedPoses() const {
    return options_.pose_hypothesis || options_.tracker.pose_prior_weight > 0 || options_.window.pose_factor_weight > 0;
  }
  bool last_was_keyframe_ = false;  // The previous frame became a keyframe (exact reference).
  int pending_keyframe_ = -1;       // split, wait_for_keyframe false: decided, not yet the reference.
  int frames_since_keyframe_ = 0;

  // Between the two.
  std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<MappingJob> queue_;
  bool busy_ = false, stop_ = false;
  std::unique_ptr<Publication> publication_;
  MappingStats mapping_stats_;
  TermUsage mapper_usage_;            // The mapper's counts (under mutex_).
  TermUsage tracker_usage_;           // The tracker's (the caller's thread).
  bool reference_has_sigma_ = false;  // Some reference point carries a predicted uncertainty.
  std::exception_ptr mapping_error_;
  std::thread mapper_;
};

}  // namespace d3vo

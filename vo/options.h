// The VO's options (VoOptions, nested as the config's "vo" object) and their closed choices.
#pragma once

#include <array>
#include <string>

#include "common/config.h"
#include "vo/coarse_tracker.h"
#include "vo/immature_point.h"
#include "vo/keyframe_policy.h"
#include "vo/photometric.h"
#include "vo/pixel_selector.h"
#include "vo/predictor.h"
#include "vo/step_check.h"
#include "vo/window.h"

namespace d3vo {

// VoOptions' closed choices (each documented at its field; Marginalize in vo/keyframe_policy.h).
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
// The constant-velocity motion model as a Gaussian prior in tracking, for frames that have no
// predicted pose prior (no network pose, as with exact or stereo depth): the previous motion
// repeated, with a standard deviation per axis of what an unmodelled acceleration does over the
// frame interval dt: `acceleration` x dt^2 (metres) + `translation_floor`, `angular_acceleration`
// x dt^2 (radians) + `rotation_floor`, composed with the previous frame's own uncertainty as the
// predicted pose's prior is. Where the image pins the pose down (a textured view: about 1 mm) it
// changes little; along the directions a plain wall leaves free it holds the pose near where the
// camera was going. The motion repeated is the medoid of the last `history` steps (1: the last
// step, as the constant-velocity hypothesis; 3: one wrong step is not carried on), and not until
// that many frames have tracked and been trusted since the latest that did not (a wrong motion
// the prior would carry on is flagged first: not ok, or untrusted by the checks below and
// vo.step_check). The defaults
// (2 m/s^2, 2 rad/s^2) are about the largest the renderer's drives have: the difficult room's drone
// at 20 Hz 0.26 degrees and 7.8 mm off constant velocity at most (0.16 degrees and 2.6 mm in the
// median), the road's car at 10 Hz 3.5 mm in the median. Frames without increasing timestamps
// have no prior. Off by default (`enabled`): on twenty fresh difficult rooms with the exact depth
// it repaired two drives and turned another from 10% of the path into 257% (a wrong motion the
// images then agreed with, frame after frame; docs/results/2026-12-22-motion-prior.md).
struct MotionPriorOptions {
  bool enabled = false;
  double acceleration = 2.0;          // m/s^2.
  double angular_acceleration = 2.0;  // rad/s^2.
  double translation_floor = 0.001;   // m.
  double rotation_floor = 0.0005;     // rad.
  int history = 3;
  double weight = 1.0;  // In the tracker's cost, as tracker.pose_prior_weight for the predicted one.
  // A tracked pose further from the prior's mean than this many of its standard deviations
  // (Mahalanobis over the 6 axes) is reported untrusted, its pose kept; 0: never. Chosen on
  // drives that track well (roads 607-610 with stereo at most 5.5-6.1, the KITTI 01 slice 2.4;
  // difficult rooms 616, 617, 622, 624, 638 with the exact depth 2.8-10.4) and the two that break
  // (rooms 619 and 632: 17-23 where they break).
  double max_sigmas = 12.0;

  template <class V>
  void VisitFields(V& v) {
    v("enabled", enabled);
    v("acceleration", acceleration);
    v("angular_acceleration", angular_acceleration);
    v("translation_floor", translation_floor);
    v("rotation_floor", rotation_floor);
    v("history", history);
    v("weight", weight);
    v("max_sigmas", max_sigmas);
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
  // A tracking result that put the camera further from where every motion hypothesis put it than
  // this x the constant-velocity step + min_motion_jump (camera centres: a turn's onset changes the
  // rotation, not where the camera goes) is reported untrusted ("tracking ended far from every
  // motion hypothesis"; its pose is kept): a minimum far from every start may be a wrong one (a
  // no-motion start sliding metres along a plain wall). 0: off. With the exact depth it flags every
  // one of the difficult rooms 616, 617, 619, 622, 624, 632, 638 (each over 1% of the path; 616 and
  // 638 were silent before); on roads 607-610 8 frames of 607 in `full` with the default model, each
  // after a wrong step, and 2 with stereo, inside one (docs/results/2026-12-21-blind-stretch.md).
  double hypothesis_max_jump = 0.5;
  // A result near a start ranks above every one far from all starts, whatever their RMSE, and a
  // far one does not stop the search (CoarseTracker::Track). Off by default: with the exact depth
  // it turns rooms 617, 622 and 624 from 23.6 / 1.31 / 1.39% of the path into 15.2 / 0.48 / 0.02%
  // (632 3.36 -> 3.55%), but it made the noisy oracle's dd+du on a road nearly twice as far off
  // (0.97 -> 1.74 m) and `full` 0.43 -> 0.54 m: for exact or stereo depth in plain rooms.
  bool prefer_near_hypothesis = false;
  // Narrower: the lowest-RMSE result gives way to the best result near a start only when it is far
  // from every start (hypothesis_max_jump) and its step is much longer than the steps before
  // (near_hypothesis_step_ratio x their median + step_check.min_excess, whatever the RMSE); a far
  // result does not end the search then. Where the true step is far from constant velocity but of
  // the usual length, the far result stays. frames.jsonl: far_result_rejected.
  bool near_hypothesis_on_long_step = true;
  // "Much longer": this x the median of the last 5 steps (+ step_check.min_excess). At 2 (the step
  // check's own ratio) road 607 with stereo locked in a wrong velocity (after three steps of 0.2 m
  // where the car moved 0.8 m, every true step counted as long): 6.5% of the path against 0.58%
  // without the rule; 4: 0.91%, rooms as at 2 but 661 (4.0 -> 5.0%); 8: 0.91%, 661 10.2%.
  double near_hypothesis_step_ratio = 4.0;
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
  // Drift against the predicted poses: a tracked frame whose motion over the last
  // `drift_check_frames` frames is more than `max_drift_sigmas` standard deviations (Mahalanobis,
  // with the information of those frames' predictions composed) from the predicted motions
  // composed is reported untrusted (FrameStats::drift_sigmas). A slide that no frame's own check
  // sees (a few centimetres per frame, always the same way) adds up there. Only with a predictor
  // that states its information (not nominal, so not calibrated: calibrate_pose_information):
  // the check needs errors independent from frame to frame, and a calibrated information gives
  // their size only (a network's steady bias b per frame, calibrated to sigma ~ b, makes the
  // composed error sqrt(frames) sigmas per axis: 8-19 on roads where the VO is right). 0: no check.
  int drift_check_frames = 20;
  double max_drift_sigmas = 10.0;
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
  // Moving objects by free space: at each new keyframe the window's active points and the
  // previous keyframe's depth map (every second pixel) are projected into it; one that lands
  // nearer than (1 - free_space_margin) x the new keyframe's predicted depth there cannot be static
  // (it would hide the surface seen): it moved. Such window points become outliers, and the new
  // keyframe's pixels within `free_space_radius` pixels of one, at its depth within the margin
  // (the object where it is now), get no depth: no tracking reference, no candidate. Needs a depth
  // whose error is well inside the margin: configs/vo_exact_depth.json sets 0.15. 0: off.
  double free_space_margin = 0.0;
  int free_space_radius = 24;
  int max_queued_frames = 8;      // split: tracking waits while this many frames await mapping.
  // The photometric residual (sigma, Huber, gradient and uncertainty weights): one value for the
  // tracker, the window and the epipolar search (ShareModel).
  PhotometricOptions photometric;
  StepCheckOptions step_check;    // Tracked frames reported untrusted (FrameStats::trusted).
  MotionPriorOptions motion_prior;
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
    v("hypothesis_max_jump", hypothesis_max_jump);
    v("prefer_near_hypothesis", prefer_near_hypothesis);
    v("near_hypothesis_on_long_step", near_hypothesis_on_long_step);
    v("near_hypothesis_step_ratio", near_hypothesis_step_ratio);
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
    v("drift_check_frames", drift_check_frames);
    v("max_drift_sigmas", max_drift_sigmas);
    v("free_space_margin", free_space_margin);
    v("free_space_radius", free_space_radius);
    v("max_queued_frames", max_queued_frames);
    v("photometric", photometric);
    v("step_check", step_check);
    v("motion_prior", motion_prior);
    v("selector", selector);
    v("tracker", tracker);
    v("immature", immature);
    v("window", window);
    v("keyframes", keyframes);
  }
  void Check(const std::string& prefix) const;
};

// Copies `photometric` into the tracker's, the window's and the immature points' options (where
// their code reads it). VisualOdometry does it to its own copy.
void ShareModel(VoOptions* options);
// D3VO's uncertainty weights are on (alpha > 0, in tracking or the window).
bool UsesUncertainty(const VoOptions& options);

// Throws ConfigError naming the term and its option when a term is on that the predictor cannot
// feed (virtual stereo without a right depth, uncertainty weights without an uncertainty, pose
// priors, factors or hypotheses without pair predictions).
void VerifyTermsHaveInputs(const VoOptions& options, const PredictorCapabilities& predictor);

}  // namespace d3vo

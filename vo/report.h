// What the VO reports: per frame (FrameStats, frames.jsonl), per run (TermUsage: how often each of
// D3VO's terms acted) and to observers (VoObserver: every frame, every keyframe that leaves).
#pragma once

#include <array>
#include <chrono>
#include <cstddef>
#include <string>
#include <vector>

#include "common/config.h"
#include "common/lie.h"
#include "vo/coarse_tracker.h"
#include "vo/options.h"
#include "vo/window.h"

namespace d3vo {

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

// b - a in milliseconds (the stats' ms_ fields).
inline double Milliseconds(std::chrono::steady_clock::time_point a, std::chrono::steady_clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

struct FrameStats {
  size_t index = 0;         // The VO's count: 0 for the first frame it was given.
  size_t source_index = 0;  // The frame's index in its dataset (as given to AddFrame).
  double timestamp = 0.0;
  bool keyframe = false;
  FrameStatus status = FrameStatus::kFirst;
  std::string reason;          // Why the status is not ok or the frame not trusted (empty otherwise).
  // false: tracked (status ok) but to a pose the VO does not believe (a step StepCheck rejects, a
  // drift from the predicted poses, ...): its pose is kept, and the trajectory from here on may
  // carry its error.
  bool trusted = true;
  double rmse = 0.0;           // Tracking RMSE (grey levels).
  double weakest_sigma = 0.0;  // The image's weakest pose constraint (TrackResult::weakest_sigma, metres).
  double motion_jump = 0.0;    // Distance of the tracked motion from the motion prior (metres; see degenerate_sigma).
  double prediction_sigmas = 0.0;  // ... in the predicted pose's standard deviations (Mahalanobis), when predicted.
  double motion_prior_sigmas = 0.0;  // The tracked pose from the motion prior's mean, in its standard deviations.
  // The tracked motion over the last vo.drift_check_frames frames from the predicted motions
  // composed, in their standard deviations (Mahalanobis); -1 where predictions do not cover them.
  double drift_sigmas = -1.0;
  int residuals = 0;
  double inlier_ratio = 0.0;
  int tracker_iterations = 0;
  int hypotheses_tried = 0;
  int hypothesis = -1;           // The start the kept result came from (its index in trials).
  std::vector<HypothesisTrial> trials;  // Each start tried: kind, converged, RMSE, residuals, distance.
  // The lowest-RMSE result ended far from every start with a step much longer than the last
  // ones, and the best result near a start was kept instead (vo.near_hypothesis_on_long_step).
  bool far_result_rejected = false;
  bool pose_predicted = false;   // The first hypothesis was the predictor's pose (pose_hypothesis).
  bool pose_prior = false;       // Tracking had the predictor's pose prior (tracker.pose_prior_weight).
  bool motion_prior = false;     // Tracking had the constant-velocity prior instead (vo.motion_prior).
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
  long moved_points = 0;                // vo.free_space_margin: points found in front of a new keyframe's surface ...
  long moved_window_points = 0;         // ... of them, window points made outliers.
  // One line for logs: each term that is on, with its counts.
  std::string Summary(const VoOptions& options) const;
};

// Receives read-only snapshots after every frame. With threading "split",
// OnKeyframeMarginalized is called from the mapping thread.
class VoObserver {
 public:
  virtual ~VoObserver() = default;
  virtual void OnFrame(const FrameStats& stats, const SE3& world_from_cam) = 0;
  virtual void OnKeyframeMarginalized(const WindowKeyframe& keyframe, const std::vector<WindowPoint>& points) = 0;
};

}  // namespace d3vo

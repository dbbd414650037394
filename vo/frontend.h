// The tracking half of the VO, in the caller's thread: each frame is tracked against the newest
// keyframe the mapper has published (CoarseTracker) from a list of motion hypotheses (the
// predicted pose, constant velocity, no motion), with D3VO's pose prior when it is on; the result
// is checked (lost, diverged, degenerate, implausible against the motion priors, an untrusted
// step), the keyframe decision is taken (vo/keyframe_policy.h) and the frame goes to the mapper.
// The predicted motion since the newest keyframe is chained here for the window's pose factor.
#pragma once

#include <chrono>
#include <cstddef>
#include <deque>
#include <memory>
#include <string>
#include <map>
#include <optional>
#include <vector>

#include "common/camera.h"
#include "common/image.h"
#include "common/lie.h"
#include "common/trajectory.h"
#include "vo/coarse_tracker.h"
#include "vo/mapper.h"
#include "vo/options.h"
#include "vo/predictor.h"
#include "vo/report.h"
#include "vo/step_check.h"

namespace d3vo {

class Frontend {
 public:
  // `cameras`: the pyramid; the mapper takes the frames' jobs.
  Frontend(const std::vector<PinholeCamera>& cameras, const VoOptions& options, Predictor* predictor,
           Mapper* mapper);

  // VisualOdometry::AddFrame: tracks the frame, submits it to the mapper and fills its stats (the
  // mapping fields with the mapper's work since the previous frame).
  FrameStats AddFrame(const GreyImage& image, double timestamp, size_t source_index, const RgbImage* colour);
  // Adopts what the mapper has published (a new reference, keyframe poses).
  void AdoptPublication();
  // world_from_cam of every frame so far (as last published), and of the latest.
  Trajectory Poses() const;
  SE3 LatestWorldFromCam() const;
  const std::vector<TrackPoint>& reference_points() const { return reference_points_; }
  const TermUsage& usage() const { return usage_; }

 private:
  struct FrameRecord {
    double timestamp;
    int reference_id;  // Keyframe the pose is relative to.
    SE3 cur_from_ref;
  };
  // Where the frame starts from: poses of the reference and of the previous frames.
  struct Motion {
    SE3 ref_cw, last_cw;         // cam_from_world of the reference keyframe and of the previous frame.
    SE3 last_from_ref;           // last_cw * ref_cw^-1.
    SE3 velocity;                // cur_from_last under constant velocity (identity before the third frame).
    bool have_velocity = false;  // From the third frame on.
    bool last_on_reference = false;  // The previous frame's pose is known against the reference (tracked on it, or it).
  };
  // The medoid of the last `steps` frame-to-frame motions (cur_from_last; Displacement as the
  // distance): the motion most like the others. Needs at least two records.
  SE3 MedoidMotion(int steps) const;
  // The predictor's relative pose from the previous frame to this one, with the calibrated
  // information where the calibration applies (`calibrate`) and is ready.
  std::optional<PairPrediction> PredictPair(const GreyImage& image, const RgbImage* colour, double timestamp,
                                            size_t source_index, FrameStats* stats, bool* calibrate);
  // The predicted motion since the newest keyframe, extended by this frame's prediction.
  void ExtendChain(const std::optional<PairPrediction>& pair);
  // The tracked motion over the last vo.drift_check_frames frames (ending at this frame's
  // cam_from_world `cur_cw`) against the same frames' predicted motions composed, in the composed
  // prediction's standard deviations (Mahalanobis); < 0 when the predictions do not cover them.
  double DriftSigmas(const SE3& cur_cw) const;
  void ResetChain();
  // The brightness tracking starts from: where the previous frame ended when it was tracked against
  // the same keyframe, then the predicted a, b on top.
  AffineBrightness StartBrightness(const std::optional<PairPrediction>& pair, const Motion& m) const;
  // Why a tracked frame is degenerate (its weakest constraint, its motion `tracked_motion` from the
  // previous frame against every motion prior there is); empty when it is not. Fills stats'
  // motion_jump and prediction_sigmas.
  std::string DegenerateReason(const TrackResult& r, const SE3& tracked_motion,
                               const std::optional<PairPrediction>& pair, const Motion& m, FrameStats* stats) const;
  // Every frame but the first: tracks it, checks it, decides the keyframe and submits it.
  void TrackFrame(const std::shared_ptr<Frame>& frame, const GreyImage& image, const RgbImage* colour,
                  size_t source_index, std::chrono::steady_clock::time_point start, FrameStats* stats);
  // Decides whether the frame becomes a keyframe, submits it to the mapper and waits for it as the
  // next reference when it must.
  void SubmitTracked(const std::shared_ptr<Frame>& frame, size_t source_index, bool ok, const SE3& cur_from_ref,
                     const AffineBrightness& affine, const SE3& ref_cw, FrameStats* stats);
  // After a job went to the mapper: waits until keyframe `reference` (>= 0) is the reference, then
  // rethrows a mapper error and adopts what the mapper published.
  void AfterSubmit(int reference);
  // The pose factor from the latest keyframe decided to this new one, when the chain holds.
  std::optional<PoseFactor> ChainFactor(bool pending, int id) const;
  void FillMappingStats(FrameStats* stats);
  SE3 KeyframeCamFromWorld(int id) const;
  SE3 RecordCamFromWorld(const FrameRecord& record) const;
  bool UsesPredictedPoses() const {
    return options_.pose_hypothesis || options_.tracker.pose_prior_weight > 0 || options_.window.pose_factor_weight > 0;
  }

  std::vector<PinholeCamera> cameras_;
  VoOptions options_;
  Predictor* predictor_;
  Mapper* mapper_;
  CoarseTracker tracker_;
  std::vector<FrameRecord> records_;
  GreyImage last_image_;  // The previous frame (for the predictor's pair prediction).
  RgbImage last_colour_;  // ... in colour, when it was given.
  size_t last_source_index_ = 0;
  double last_timestamp_ = 0;
  std::map<int, SE3> keyframe_poses_;  // As last published.
  std::vector<TrackPoint> reference_points_;
  int reference_id_ = -1;
  bool reference_has_sigma_ = false;      // Some reference point carries a predicted uncertainty.
  double reference_rmse_ = -1;            // First tracking RMSE against the current reference.
  double first_rmse_ = -1;                // The latest such first RMSE (kept across keyframes).
  double last_rmse_ = -1;                 // Tracking RMSE of the previous frame (-1: it did not track).
  int since_flagged_ = 1 << 30;           // Frames since the latest that did not track or was untrusted.
  AffineBrightness last_affine_;          // The previous frame's brightness relative to ...
  int last_affine_reference_ = -1;        // ... this keyframe (-1: none).
  Mat6 last_information_ = Mat6::Zero();  // The previous frame's pose information (tracking).
  // The predicted motion since the newest keyframe (frame-to-frame predictions composed) and its
  // information (zero: exact); invalid when a frame on the way had no prediction.
  bool chain_valid_ = false;
  SE3 chain_;
  Mat6 chain_information_ = Mat6::Zero();
  // The latest frames' predicted motions from their previous frame (cur_from_last, with the
  // covariance the predictor states), newest last; cleared at a frame without a prediction or
  // with a nominal information (the drift check).
  struct PredictedStep {
    SE3 cur_from_last;
    Mat6 covariance;
  };
  std::deque<PredictedStep> predicted_steps_;
  PoseErrorCalibration pose_calibration_;  // vo.calibrate_pose_information.
  StepCheck step_check_;                   // vo.step_check.
  bool last_was_keyframe_ = false;         // The previous frame became a keyframe (exact reference).
  int pending_keyframe_ = -1;              // split, wait_for_keyframe false: decided, not yet the reference.
  int frames_since_keyframe_ = 0;
  TermUsage usage_;  // The tracker's counts.
};

}  // namespace d3vo

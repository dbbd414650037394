#include "vo/options.h"

#include "common/error.h"

namespace d3vo {

void MotionPriorOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "acceleration", acceleration, 1e-6, 1e6);
  CheckRange(prefix, "angular_acceleration", angular_acceleration, 0.0, 1e6);
  CheckRange(prefix, "translation_floor", translation_floor, 0.0, 1e6);
  CheckRange(prefix, "rotation_floor", rotation_floor, 0.0, 10.0);
  CheckRange(prefix, "history", history, 1, 100);
  CheckRange(prefix, "weight", weight, 0.0, 1e6);
  CheckRange(prefix, "max_sigmas", max_sigmas, 0.0, 1e6);
  CheckOption(angular_acceleration > 0 || rotation_floor > 0, prefix, "angular_acceleration",
              std::to_string(angular_acceleration), "above 0 (or rotation_floor)");
}

void VoOptions::Check(const std::string& prefix) const {
  const auto sub = [&](const char* key) { return prefix.empty() ? std::string(key) : prefix + "." + key; };
  CheckRange(prefix, "pyramid_levels", pyramid_levels, 0, 10);
  CheckRange(prefix, "points_per_keyframe", points_per_keyframe, 1, 100000);
  CheckRange(prefix, "candidates_factor", candidates_factor, 1.0, 100.0);
  CheckRange(prefix, "hypothesis_rmse_ratio", hypothesis_rmse_ratio, 0.0, 100.0);
  CheckRange(prefix, "hypothesis_max_jump", hypothesis_max_jump, 0.0, 100.0);
  CheckRange(prefix, "near_hypothesis_step_ratio", near_hypothesis_step_ratio, 1.0, 1e6);
  CheckRange(prefix, "degenerate_sigma", degenerate_sigma, 0.0, 1e6);
  CheckRange(prefix, "untracked_hold_weight", untracked_hold_weight, 0.0, 1e15);
  CheckRange(prefix, "pose_calibration_window", pose_calibration_window, 1, 1000000);
  CheckRange(prefix, "pose_calibration_min_samples", pose_calibration_min_samples, 1, 1000000);
  CheckRange(prefix, "max_prediction_sigmas", max_prediction_sigmas, 0.0, 1e6);
  CheckRange(prefix, "max_motion_jump", max_motion_jump, 0.0, 1e6);
  CheckRange(prefix, "min_motion_jump", min_motion_jump, 0.0, 1e6);
  CheckRange(prefix, "drift_check_frames", drift_check_frames, 1, 100000);
  CheckRange(prefix, "max_drift_sigmas", max_drift_sigmas, 0.0, 1e6);
  CheckRange(prefix, "free_space_margin", free_space_margin, 0.0, 0.99);
  CheckRange(prefix, "free_space_radius", free_space_radius, 0, 10000);
  CheckRange(prefix, "max_queued_frames", max_queued_frames, 1, 1000);
  photometric.Check(sub("photometric"));
  selector.Check(sub("selector"));
  tracker.Check(sub("tracker"));
  CheckOption(pyramid_levels == 0 || tracker.levels <= pyramid_levels, sub("tracker"), "levels",
              std::to_string(tracker.levels) + " (pyramid_levels " + std::to_string(pyramid_levels) + ")",
              "at most pyramid_levels when both are set");
  immature.Check(sub("immature"));
  window.Check(sub("window"));
  step_check.Check(sub("step_check"));
  motion_prior.Check(sub("motion_prior"));
  keyframes.Check(sub("keyframes"));
}

void ShareModel(VoOptions* o) {
  const PhotometricOptions& m = o->photometric;
  o->tracker.residual_sigma = o->window.residual_sigma = m.residual_sigma;
  o->tracker.huber = o->window.huber = o->immature.huber = m.huber;
  o->tracker.gradient_weight = o->window.gradient_weight = m.gradient_weight;
  o->tracker.uncertainty_alpha = o->tracker.uncertainty_weights ? m.uncertainty_alpha : 0.0;
  o->window.uncertainty_alpha = o->window.uncertainty_weights ? m.uncertainty_alpha : 0.0;
}

bool UsesUncertainty(const VoOptions& o) {
  return o.photometric.uncertainty_alpha > 0 && (o.tracker.uncertainty_weights || o.window.uncertainty_weights);
}

void VerifyTermsHaveInputs(const VoOptions& options, const PredictorCapabilities& predictor) {
  const auto refuse = [&](const std::string& term, const std::string& key, const std::string& off,
                          const std::string& needs, const std::string& why) {
    D3VO_THROW(ConfigError, term << " (" << key << ") needs " << needs << ", which " << predictor.name
                                 << " does not give" << (why.empty() ? "" : ": " + why)
                                 << "; it would act on nothing. Turn it off (--mode dso, or --set " << key << "=" << off
                                 << ") or use a predictor that gives it");
  };
  if (options.window.virtual_stereo_weight > 0 && !predictor.right_depth) {
    refuse("virtual stereo (Dd)", "vo.window.virtual_stereo_weight", "0", "a right-image depth",
           predictor.right_depth_missing);
  }
  if (UsesUncertainty(options) && !predictor.uncertainty) {
    refuse("uncertainty weighting (Du)", "vo.photometric.uncertainty_alpha", "0", "an uncertainty map",
           predictor.uncertainty_missing);
  }
  if (options.tracker.pose_prior_weight > 0 && !predictor.pair) {
    refuse("the pose prior (Dp)", "vo.tracker.pose_prior_weight", "0", "relative-pose predictions", "");
  }
  if (options.window.pose_factor_weight > 0 && !predictor.pair) {
    refuse("the pose factors (Dp)", "vo.window.pose_factor_weight", "0", "relative-pose predictions", "");
  }
  if (options.pose_hypothesis && !predictor.pair) {
    refuse("the predicted pose hypothesis", "vo.pose_hypothesis", "false", "relative-pose predictions", "");
  }
}

}  // namespace d3vo

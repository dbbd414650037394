// A predictor built from a rendered dataset's ground truth (depth, poses, exposures, surface
// flags), degraded the way a trained network is degraded, with an uncertainty map that is large
// exactly where it is wrong: the stand-in to develop and measure the VO's use of the networks
// before a trained model is good enough, and to know what each kind of error costs.
#pragma once

#include <cstdint>
#include <string>

#include "common/dataset.h"
#include "vo/predictor.h"

namespace d3vo {

struct OracleOptions {
  // Depth d_true becomes d_true * scale * exp(noise * n(p) + bias * b(p)) * (1 + flagged_error
  // on flagged pixels), n standard normal per pixel, b a smooth field in [-1, 1].
  double noise = 0.0;            // Per-pixel multiplicative noise (sigma of the log depth).
  double bias = 0.0;             // Amplitude of a smooth spatial bias of the log depth.
  double bias_wavelength = 0.5;  // Its shortest wavelength, as a share of the image width.
  double scale = 1.0;            // Global scale error.
  double holes = 0.0;            // Share of the image without depth, in blobs.
  // Relative depth error on pixels the renderer flags (mirrors: the depth of what they show, so too
  // far; moving objects; highlights), e.g. 0.5.
  double flagged_error = 0.0;
  // Uncertainty Sigma = uncertainty_gain * |log(d_oracle / d_true)| + uncertainty_floor (holes get
  // uncertainty_gain, i.e. "fully uncertain").
  double uncertainty_gain = 1.0;
  double uncertainty_floor = 0.01;
  // The frame-pair prediction: the true relative pose with Gaussian noise (tangent space), and the
  // true affine brightness of the exposures.
  double pose_translation_noise = 0.0;  // Metres (per axis).
  double pose_rotation_noise = 0.0;     // Radians (per axis).
  // Scale error of the predicted translations (a network whose poses, like its depth, are a few
  // percent off the metric scale); 1: none.
  double pose_scale = 1.0;
  // The right depth shares the left depth's smooth bias (a network predicts both from one image,
  // so their errors are alike); its per-pixel noise and holes are drawn on their own. false: all
  // drawn independently (what virtual stereo would gain from an independent second estimate).
  bool right_shares_bias = true;
  uint64_t seed = 1;  // The degradations are a function of (seed, frame index).

  template <class V>
  void VisitFields(V& v) {
    v("noise", noise);
    v("bias", bias);
    v("bias_wavelength", bias_wavelength);
    v("scale", scale);
    v("holes", holes);
    v("flagged_error", flagged_error);
    v("uncertainty_gain", uncertainty_gain);
    v("uncertainty_floor", uncertainty_floor);
    v("pose_translation_noise", pose_translation_noise);
    v("pose_rotation_noise", pose_rotation_noise);
    v("pose_scale", pose_scale);
    v("right_shares_bias", right_shares_bias);
    v("seed", seed);
  }
  void Check(const std::string& prefix) const;
  // "exact" (no degradation), "network" (about what a stereo-trained DepthNet gives: 10% noise,
  // 10% smooth bias, 3% scale, 3% holes, 50% on flagged surfaces, 2 cm / 0.2 degree pose noise).
  static OracleOptions Preset(const std::string& name);
};

class OraclePredictor : public Predictor {
 public:
  // `gt`: the dataset's ground truth; `baseline`: the rig's (the right depth belongs to it).
  OraclePredictor(SyntheticGroundTruth gt, double baseline, const OracleOptions& options);

  // Depth and right depth degraded (independently drawn), their uncertainty. Throws DataError for a
  // frame the ground truth lacks.
  KeyframePrediction PredictKeyframe(const PredictorFrame& frame) override;
  // second_from_first from the true poses with the configured noise; a, b from the exposures; the
  // information is that noise's (floored at 1 mm and 0.01 degree).
  std::optional<PairPrediction> PredictPair(const PredictorFrame& first, const PredictorFrame& second) override;
  // Depth, right depth (where the render has the right image's depth), uncertainty, pairs.
  PredictorCapabilities Capabilities() const override;

  // The degraded depth of one image and its uncertainty (exposed for tests): `stream` separates the
  // random draws of the left (0) and right (1) image.
  void Degrade(const GreyImage& truth, const GreyImage& flags, size_t frame, int stream, GreyImage* depth,
               GreyImage* uncertainty) const;

 private:
  SyntheticGroundTruth gt_;
  double baseline_;
  OracleOptions options_;
};

}  // namespace d3vo

// What the VO asks of a network (paper Section 3.2), as plain types: torch-free, so the engine,
// its tests and its stand-ins (ground truth, stereo matching) build without libtorch. `infer/`
// implements it with a trained model file (infer/torch_predictor.h).
#pragma once

#include <cstddef>
#include <optional>
#include <string>

#include "common/image.h"
#include "common/lie.h"

namespace d3vo {

// One frame as the VO hands it over.
struct PredictorFrame {
  size_t index = 0;                 // The frame's index in its dataset (what AddFrame was given).
  double timestamp = 0;             // Seconds.
  const GreyImage* grey = nullptr;  // Always given: the (rectified, left) image, grey levels [0, 255].
  const RgbImage* rgb = nullptr;    // The same image in colour, [0, 1], when the caller has it.
};

// A keyframe's maps, each at the image's size; an empty map (0 x 0) was not predicted.
struct KeyframePrediction {
  GreyImage depth;        // Metric z-depth of the image (0 = unknown).
  GreyImage right_depth;  // Metric z-depth of the virtual right image, from this image alone.
  double baseline = 0;    // The stereo baseline right_depth belongs to (metres), when it is given.
  // Photometric uncertainty Sigma (the Laplacian scale of the photometric residual; the training
  // loss's units: the SSIM + L1 error of images in [0, 1]). Large where the image cannot be trusted.
  GreyImage uncertainty;
};

// The motion between two frames (first, then second in time) and their brightness relation.
struct PairPrediction {
  SE3 second_from_first;
  double a = 1, b = 0;  // I_second ~ a I_first + b, grey levels [0, 255].
  // Information (inverse covariance) of the pose error in SE3's tangent (Vec6 as SE3::Log orders
  // it); the predictor documents how it is modelled.
  Mat6 information = Mat6::Identity();
  // True when `information` is a fixed guess rather than the prediction's own uncertainty (a
  // network's pose has no covariance): the VO then learns it online (vo.calibrate_pose_information).
  bool nominal_information = false;
};

// What a predictor gives besides the keyframe depth: the VO refuses a term that would get nothing
// from it (VerifyTermsHaveInputs in vo/system.h) instead of running without it.
struct PredictorCapabilities {
  std::string name = "the predictor";  // What it is, for messages ("ground-truth depth", "model m.d3vo").
  bool right_depth = false;            // KeyframePrediction::right_depth (virtual stereo).
  bool uncertainty = false;            // KeyframePrediction::uncertainty (uncertainty weights).
  bool pair = false;                   // PredictPair (pose prior, pose factors, pose hypothesis).
  bool colour = false;                 // Reads PredictorFrame::rgb when given (the networks).
  // Why a capability is missing, where there is more to say than the name ("trained with --loss
  // baseline: no right-depth head").
  std::string right_depth_missing, uncertainty_missing;
};

// With the VO's threading "split" the calls come from several threads and may overlap (keyframe
// predictions on threads of their own, pair predictions on the tracker's): implementations must
// allow that (the ones here keep no state between calls).
class Predictor {
 public:
  virtual ~Predictor() = default;
  // Called once per new keyframe. Throwing stops the VO with the error.
  virtual KeyframePrediction PredictKeyframe(const PredictorFrame& frame) = 0;
  // Called per tracked frame pair where the predictor can (the default cannot: nullopt).
  virtual std::optional<PairPrediction> PredictPair(const PredictorFrame& /*first*/, const PredictorFrame& /*second*/) {
    return std::nullopt;
  }
  // What it gives (the default: keyframe depth only). A predictor that fills right_depth or
  // uncertainty, or answers PredictPair, says so here: the VO refuses the terms it does not declare.
  virtual PredictorCapabilities Capabilities() const { return {}; }
};

}  // namespace d3vo

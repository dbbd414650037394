#include "predictors/stereo_predictor.h"

#include "common/logging.h"

namespace d3vo {

KeyframePrediction StereoPredictor::PredictKeyframe(const PredictorFrame& frame) {
  KeyframePrediction p;
  if (!data_.HasImage(frame.index, Side::kRight)) {
    D3VO_LOG(Debug) << "frame " << frame.index << " has no right image: its keyframe inherits the window's depth";
    return p;
  }
  p.depth = MatchStereo(*frame.grey, data_.ReadGrey(frame.index, Side::kRight), rig_, offset_);
  return p;
}

PredictorCapabilities StereoPredictor::Capabilities() const {
  PredictorCapabilities c;
  c.name = "stereo matching (depth = stereo)";
  return c;
}

}  // namespace d3vo

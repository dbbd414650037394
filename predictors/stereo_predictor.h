// The VO's stereo predictor (`d3vo vo --set depth=stereo`): each keyframe's depth from semi-global
// matching of its right image, with the disparity offset of common/stereo_matching.h.
#pragma once

#include "common/dataset.h"
#include "common/stereo_matching.h"
#include "vo/predictor.h"

namespace d3vo {

// The VO's predictor: each keyframe's depth from matching its right image.
class StereoPredictor : public Predictor {
 public:
  StereoPredictor(const StereoDataset& data, double disparity_offset)
      : data_(data), rig_(data.Rig()), offset_(disparity_offset) {}
  KeyframePrediction PredictKeyframe(const PredictorFrame& frame) override;
  PredictorCapabilities Capabilities() const override;

 private:
  const StereoDataset& data_;
  StereoRig rig_;
  double offset_;
};

}  // namespace d3vo

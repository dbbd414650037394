#include "predictors/ground_truth_predictor.h"

namespace d3vo {

KeyframePrediction GroundTruthPredictor::PredictKeyframe(const PredictorFrame& frame) {
  KeyframePrediction p;
  p.depth = gt_.ReadDepth(frame.index, Side::kLeft);
  return p;
}

PredictorCapabilities GroundTruthPredictor::Capabilities() const {
  PredictorCapabilities c;
  c.name = "ground-truth depth (depth = ground-truth)";
  return c;
}

}  // namespace d3vo

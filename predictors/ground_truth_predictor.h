// The renderer's exact depth as the VO's predictor (`d3vo vo --set depth=ground-truth`): what the
// engine does with perfect depth and nothing else (no right depth, uncertainty or pose).
#pragma once

#include "common/dataset.h"
#include "vo/predictor.h"

namespace d3vo {

class GroundTruthPredictor : public Predictor {
 public:
  explicit GroundTruthPredictor(SyntheticGroundTruth gt) : gt_(std::move(gt)) {}
  KeyframePrediction PredictKeyframe(const PredictorFrame& frame) override;
  PredictorCapabilities Capabilities() const override;

 private:
  SyntheticGroundTruth gt_;
};

}  // namespace d3vo

// The VO's predictor from a trained model file (`d3vo vo --model M`, depth = model): the networks
// through infer/depth_model.h (libtorch, in the library d3vo_model_predictor).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "infer/depth_model.h"
#include "vo/predictor.h"

namespace d3vo {

// The VO's predictor from a model file: keyframe depth, right depth and uncertainty at the image's
// size (focal scaling from the VO's camera), and PoseNet's prediction for frame pairs. The networks
// see the frame's colour image (PredictorFrame::rgb) where the caller gives it, as `d3vo infer`
// and training do; a grey frame as three equal channels (what the networks saw in training when
// the dataset is grey, but not otherwise: a colour-trained model is worse on grey input).
class ModelPredictor : public Predictor {
 public:
  // Runs `model` (which must outlive the predictor) for a camera of focal length camera_fx.
  ModelPredictor(const DepthModel& model, double camera_fx) : model_(model), fx_(camera_fx) {}
  // Opens the model file itself (DepthModel's errors) and owns it: the networks at `input_size`
  // ([width, height]; empty: the training size) in `precision` on `device`.
  static std::unique_ptr<ModelPredictor> Open(const std::string& path, const std::string& device,
                                              const std::vector<int>& input_size, Precision precision,
                                              double camera_fx);
  const DepthModel& model() const { return model_; }
  KeyframePrediction PredictKeyframe(const PredictorFrame& frame) override;
  std::optional<PairPrediction> PredictPair(const PredictorFrame& first, const PredictorFrame& second) override;
  // Right depth and uncertainty as the model's metadata says they were trained (loss_terms).
  PredictorCapabilities Capabilities() const override;
  // The image the networks are given for `frame` (before resizing to the input size).
  static RgbImage NetworkImage(const PredictorFrame& frame);

 private:
  ModelPredictor(std::unique_ptr<DepthModel> owned, double camera_fx);
  std::unique_ptr<DepthModel> owned_;  // Open's; empty when the caller owns the model.
  const DepthModel& model_;
  double fx_;
};

// Makes depth = model available in predictors/registry.h (the libtorch binary calls it once).
void RegisterModelPredictor();

}  // namespace d3vo

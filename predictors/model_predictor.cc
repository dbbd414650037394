#include "predictors/model_predictor.h"

#include "common/error.h"
#include "predictors/registry.h"
#include "infer/torch_runtime.h"

namespace d3vo {

ModelPredictor::ModelPredictor(std::unique_ptr<DepthModel> owned, double camera_fx)
    : owned_(std::move(owned)), model_(*owned_), fx_(camera_fx) {}

void RegisterModelPredictor() {
  RegisterPredictor(DepthSource::kModel, [](const StereoDataset& data, const PredictorSettings& settings) {
    MadePredictor made;
    made.model_path = settings.model;
    made.predictor = ModelPredictor::Open(settings.model, settings.device, settings.model_input_size,
                                          settings.model_precision, data.Rig().left().fx());
    return made;
  });
}

std::unique_ptr<ModelPredictor> ModelPredictor::Open(const std::string& path, const std::string& device,
                                                     const std::vector<int>& input_size, Precision precision,
                                                     double camera_fx) {
  auto model = std::make_unique<DepthModel>(path, device);
  if (!input_size.empty()) model->SetInputSize(input_size[0], input_size[1]);
  model->SetPrecision(precision);
  return std::unique_ptr<ModelPredictor>(new ModelPredictor(std::move(model), camera_fx));
}

RgbImage ModelPredictor::NetworkImage(const PredictorFrame& frame) {
  if (frame.rgb != nullptr) return *frame.rgb;
  D3VO_CHECK_AS(DataError, frame.grey != nullptr, "the predictor was given a frame without an image");
  return GreyToRgb(*frame.grey, 1.0f / 255.0f);
}

PredictorCapabilities ModelPredictor::Capabilities() const {
  PredictorCapabilities c;
  c.name = "the model " + model_.path();
  c.right_depth = model_.TrainedRightDepth();
  c.uncertainty = model_.TrainedUncertainty();
  if (!c.right_depth)
    c.right_depth_missing = "it was trained without the right-depth term (loss_terms.right_depth false)";
  if (!c.uncertainty)
    c.uncertainty_missing = "it was trained without the uncertainty term (loss_terms.uncertainty false)";
  c.pair = true;  // PoseNet is trained by every loss (the temporal warps).
  c.colour = true;
  return c;
}

namespace {
// Out of memory in the networks: a ConfigError naming the size they run at and the option to lower.
template <class Work>
auto WithMemoryNamed(const DepthModel& model, Work work) {
  try {
    return work();
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    double bytes = 0;
    if (!IsOutOfMemory(e, &bytes)) throw;
    D3VO_THROW(ConfigError, "out of memory running the model " << model.path() << " at " << model.input_width()
                                                              << "x" << model.input_height()
                                                              << (bytes > 0 ? " (an allocation of " +
                                                                                  FormatBytes(bytes) + ")"
                                                                            : std::string())
                                                              << ": lower model_input_size, or free memory");
  }
}
}  // namespace

KeyframePrediction ModelPredictor::PredictKeyframe(const PredictorFrame& frame) {
  const RgbImage rgb = NetworkImage(frame);
  DepthMaps maps = WithMemoryNamed(model_, [&] { return std::move(model_.Predict({&rgb}, {fx_}).front()); });
  KeyframePrediction p;
  p.depth = std::move(maps.depth);
  p.right_depth = std::move(maps.right_depth);
  p.baseline = model_.baseline();
  p.uncertainty = std::move(maps.uncertainty);
  return p;
}

std::optional<PairPrediction> ModelPredictor::PredictPair(const PredictorFrame& first, const PredictorFrame& second) {
  const RgbImage a = NetworkImage(first), b = NetworkImage(second);
  return WithMemoryNamed(model_, [&] { return model_.PredictPair(a, b); });
}

}  // namespace d3vo

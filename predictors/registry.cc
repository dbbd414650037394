#include "predictors/registry.h"

#include <map>
#include <mutex>

#include "common/error.h"
#include "predictors/ground_truth_predictor.h"
#include "predictors/stereo_predictor.h"

namespace d3vo {
namespace {

SyntheticGroundTruth RequireGroundTruth(const StereoDataset& data, const char* why) {
  std::optional<SyntheticGroundTruth> gt = OpenSyntheticGroundTruth(data);
  D3VO_CHECK_AS(DataError, gt.has_value(), data.root() << " has no synthetic ground_truth/ folder" << why);
  return std::move(*gt);
}

MadePredictor GroundTruth(const StereoDataset& data, const PredictorSettings&) {
  MadePredictor made;
  made.predictor = std::make_unique<GroundTruthPredictor>(RequireGroundTruth(data, "; use --set depth=stereo"));
  return made;
}

MadePredictor Oracle(const StereoDataset& data, const PredictorSettings& settings) {
  MadePredictor made;
  made.predictor = std::make_unique<OraclePredictor>(RequireGroundTruth(data, ": the oracle is built from it"),
                                                     data.Rig().baseline(), settings.oracle);
  return made;
}

MadePredictor Stereo(const StereoDataset& data, const PredictorSettings& settings) {
  size_t right_images = 0;
  for (size_t i = 0; i < data.NumFrames() && right_images == 0; ++i) right_images += data.HasImage(i, Side::kRight);
  D3VO_CHECK_AS(DataError, right_images > 0,
                data.root() << " has no right images and no synthetic ground truth: the VO has no depth source "
                               "(stereo matching needs the right camera; a trained model comes with `d3vo train`)");
  MadePredictor made;
  const double offset = ChooseDisparityOffset(data, settings.first_frame, settings.stereo, "vo", &made.record);
  made.predictor = std::make_unique<StereoPredictor>(data, offset);
  return made;
}

std::mutex registry_mutex;
std::map<DepthSource, PredictorFactory>& Registry() {
  static std::map<DepthSource, PredictorFactory> registry{
      {DepthSource::kGroundTruth, GroundTruth}, {DepthSource::kOracle, Oracle}, {DepthSource::kStereo, Stereo}};
  return registry;
}

}  // namespace

DepthSource ResolveDepthSource(DepthSource requested, bool model_named, bool network_terms, bool has_ground_truth) {
  if (requested != DepthSource::kAuto) return requested;
  if (model_named || network_terms) return DepthSource::kModel;
  return has_ground_truth ? DepthSource::kGroundTruth : DepthSource::kStereo;
}

void RegisterPredictor(DepthSource source, PredictorFactory factory) {
  D3VO_CHECK(source != DepthSource::kAuto, "auto is not a depth source of its own");
  std::lock_guard<std::mutex> lock(registry_mutex);
  Registry()[source] = std::move(factory);
}

bool PredictorRegistered(DepthSource source) {
  std::lock_guard<std::mutex> lock(registry_mutex);
  return Registry().count(source) > 0;
}

MadePredictor MakePredictor(DepthSource source, const StereoDataset& data, const PredictorSettings& settings) {
  D3VO_CHECK(source != DepthSource::kAuto, "MakePredictor needs a source (ResolveDepthSource turns auto into one)");
  PredictorFactory factory;
  {
    std::lock_guard<std::mutex> lock(registry_mutex);
    const auto it = Registry().find(source);
    if (it != Registry().end()) factory = it->second;
  }
  D3VO_CHECK_AS(NotImplementedError, factory != nullptr,
                "depth = " << EnumName(source) << " is not in this binary (the model runs in the libtorch binary)");
  return factory(data, settings);
}

}  // namespace d3vo

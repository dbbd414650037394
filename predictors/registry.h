// Every depth source of the VO, chosen by one enum (`d3vo vo --set depth=...`) from one registry:
// each source is a predictor file in this folder (vo/predictor.h is the interface) and one entry
// in registry.cc. Adding a source: its file, its enum value and name, its entry.
//
// The trained model's entry needs libtorch: a binary that links d3vo_model_predictor registers it
// (RegisterModelPredictor); the others are always there.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "common/config.h"
#include "common/dataset.h"
#include "common/stereo_matching.h"
#include "infer/precision.h"
#include "predictors/oracle_predictor.h"
#include "vo/predictor.h"

namespace d3vo {

// auto: a model when one is named or a D3VO term needs the network's outputs (ResolveDepthSource).
enum class DepthSource { kAuto, kModel, kGroundTruth, kOracle, kStereo };
constexpr std::array<EnumChoice<DepthSource>, 5> EnumChoices(DepthSource) {
  return {{{DepthSource::kAuto, "auto"},
           {DepthSource::kModel, "model"},
           {DepthSource::kGroundTruth, "ground-truth"},
           {DepthSource::kOracle, "oracle"},
           {DepthSource::kStereo, "stereo"}}};
}

// What the sources need besides the dataset (the `vo` command's options for them).
struct PredictorSettings {
  std::string model;  // Model file for kModel (the caller resolves the default model).
  std::vector<int> model_input_size;
  Precision model_precision = Precision::kFloat;
  std::string device = "cpu";
  OracleOptions oracle;
  StereoMatchingOptions stereo;
  size_t first_frame = 0;  // The run's first frame (the stereo offset is estimated from there on).
};

// A source's predictor with what the run's records say about it.
struct MadePredictor {
  std::unique_ptr<Predictor> predictor;
  std::string model_path;  // kModel: the file; "" otherwise.
  Json record;             // kStereo: the disparity offset used and its estimate; null otherwise.
};

// The source `auto` stands for: kModel when a model is named or `network_terms` (a D3VO term that
// needs the network's outputs is on), else kGroundTruth when the dataset has it, else kStereo.
// Any other source is returned as it is.
DepthSource ResolveDepthSource(DepthSource requested, bool model_named, bool network_terms,
                               bool has_ground_truth);

// The predictor of `source` (not kAuto) for `data` (which must outlive it). Throws DataError when
// the dataset lacks what the source is built from (ground truth, right images), NotImplementedError
// for kModel in a binary without it, and the source's own errors (a model file's).
MadePredictor MakePredictor(DepthSource source, const StereoDataset& data, const PredictorSettings& settings);

// The model source's factory (predictors/model_predictor.cc registers it: RegisterModelPredictor).
using PredictorFactory = std::function<MadePredictor(const StereoDataset&, const PredictorSettings&)>;
void RegisterPredictor(DepthSource source, PredictorFactory factory);
bool PredictorRegistered(DepthSource source);

}  // namespace d3vo

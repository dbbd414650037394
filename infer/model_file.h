// The model file (`d3vo export` writes it, `vo`, `infer` and `eval-depth` read nothing else): one
// torch archive holding DepthNet's and PoseNet's weights and a JSON metadata record (format and
// version, input size, depth range, baseline, normalization, the loss terms trained, steps). Its
// reading and writing, and the archive helpers that checkpoints (train/trainer.cc) share.
#pragma once

#include <torch/serialize/archive.h>

#include <exception>
#include <string>

#include "common/config.h"
#include "infer/networks.h"

namespace d3vo {

constexpr const char* kModelFormat = "d3vo-model";
constexpr int kModelFormatVersion = 1;
// PoseNet's output scales (rotation and translation) of files written before the metadata recorded them.
constexpr double kLegacyPoseOutputScale = 0.01;

struct LoadedModel {
  DepthNet depth_net{nullptr};
  PoseNet pose_net{nullptr};
  Json metadata;  // As ReadModelMetadata returns it.
};

// Reads the model file onto `device` ("cpu" | "cuda"), networks in eval mode. Throws IoError for a
// truncated or foreign file, DataError for an unsupported version or weights that do not fit.
LoadedModel LoadModel(const std::string& path, const std::string& device = "cpu");

// The metadata of a model file (without loading the weights). Throws IoError for a truncated or
// foreign file and DataError for an unsupported format version.
Json ReadModelMetadata(const std::string& model_path);

// Writes `depth_net` and `pose_net` (floating-point weights stored as float16 when `half`: half the
// file; they load into float32 networks) with `metadata` (a JSON object, which gets "format" and
// "format_version" here), atomically. Throws DataError for NaN or infinite weights (naming the
// first) and IoError where the file cannot be written. Returns the metadata as written.
Json WriteModelFile(const std::string& model_path, const DepthNet& depth_net, const PoseNet& pose_net, Json metadata,
                    bool half = false);

// ---------------------------------------------------------------- shared with checkpoints

// The first line of a library exception's message, short: libtorch's carry backtraces and parser
// dumps, which say nothing to a user and hide the file's name.
std::string BriefReason(const std::exception& e);

// The name of the first parameter or buffer of the networks holding a NaN or an infinity,
// "depth_net.*" / "pose_net.*" ("" when all are finite).
std::string FirstNonFiniteWeight(const torch::nn::Module& depth_net, const torch::nn::Module& pose_net);

// `path` (a `what`: "model file", "checkpoint") as an archive on the CPU. Throws IoError naming the
// file when it is missing, truncated or another kind of file.
torch::serialize::InputArchive OpenArchive(const std::string& path, const char* what);

// The string record `key` of `archive`. Throws IoError when it is missing (the file is no d3vo
// `what`), DataError when it cannot be read.
std::string ReadArchiveString(torch::serialize::InputArchive& archive, const char* key, const std::string& path,
                              const char* what);

}  // namespace d3vo

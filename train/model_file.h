// Loading a model file written by `d3vo export` (torch types; the torch-free functions for the
// metadata are in train/trainer.h).
#pragma once

#include <string>

#include "common/config.h"
#include "train/networks.h"

namespace d3vo {

struct LoadedModel {
  DepthNet depth_net{nullptr};
  PoseNet pose_net{nullptr};
  Json metadata;  // As ReadModelMetadata returns it.
};

// Reads the model file onto `device` ("cpu" | "cuda"), networks in eval mode. Throws IoError for a
// truncated or foreign file, DataError for an unsupported version or weights that do not fit.
LoadedModel LoadModel(const std::string& path, const std::string& device = "cpu");

}  // namespace d3vo

// Shared by the learning half's tests (tests/train, tests/infer): a tiny rendered drive and a tiny
// training run, so that tests of the trainer and of the model at run time start from the same data.
#pragma once

#include <cstdint>
#include <string>

#include "tests/test_util.h"
#include "train/train_data.h"
#include "train/train_options.h"

namespace d3vo {

// A tiny rendered road drive (KITTI raw layout, 192x96, no phenomena but exposure) in dir/data.
std::string RenderDrive(const testing::TempDir& dir, int frames, uint64_t seed = 4);

// Training data at 128x64, every 5th frame held out.
TrainDataOptions TinyData();

// Four steps of batch 2 on TinyData.
TrainOptions TinyTraining();

// A model file from one training step of TinyTraining on `drive` (inference needs only its shape),
// with the loss preset `loss` ("": TinyTraining's), as dir/NAME.d3vo.
std::string TinyModel(const testing::TempDir& dir, const std::string& drive, uint64_t seed,
                      const std::string& loss = "", const std::string& name = "model");

}  // namespace d3vo

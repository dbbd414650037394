// The registry of depth sources: auto's resolution, each source's predictor from a rendered drive,
// and the errors for what a dataset or a binary lacks.
#include "predictors/registry.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "common/files.h"
#include "tests/test_util.h"
#include "tools/synth/layout_writer.h"
#include "tools/synth/sequence.h"

namespace d3vo {
namespace {
namespace fs = std::filesystem;

TEST(PredictorRegistry, AutoIsTheModelForNetworkTermsElseTheGroundTruthElseStereo) {
  EXPECT_EQ(ResolveDepthSource(DepthSource::kAuto, true, false, true), DepthSource::kModel);
  EXPECT_EQ(ResolveDepthSource(DepthSource::kAuto, false, true, true), DepthSource::kModel);
  EXPECT_EQ(ResolveDepthSource(DepthSource::kAuto, false, false, true), DepthSource::kGroundTruth);
  EXPECT_EQ(ResolveDepthSource(DepthSource::kAuto, false, false, false), DepthSource::kStereo);
  EXPECT_EQ(ResolveDepthSource(DepthSource::kOracle, true, true, false), DepthSource::kOracle);
  EXPECT_EQ(EnumFromName<DepthSource>("ground-truth"), DepthSource::kGroundTruth);
}

// A tiny rendered road drive in the KITTI odometry layout (ground truth and right images).
std::string RenderDrive(const testing::TempDir& dir) {
  SynthOptions options;
  options.frames = 3;
  options.width = 160;
  options.height = 96;
  options.velodyne = false;
  options.phenomena = Phenomena::Preset("none");
  options.layout = DatasetLayout::kKittiOdometry;
  const SyntheticSequence sequence(options, 2);
  const LayoutWriter writer(sequence, dir.File("data"));
  writer.WriteSequenceFiles();
  for (size_t i = 0; i < sequence.NumFrames(); ++i) writer.WriteFrame(sequence.Render(i, true));
  return writer.DatasetFolder();
}

TEST(PredictorRegistry, EverySourceWithoutLibtorchMakesItsPredictor) {
  testing::TempDir dir;
  const std::unique_ptr<StereoDataset> data = OpenDataset(RenderDrive(dir));
  PredictorSettings settings;
  settings.stereo.estimate_offset = false;
  for (const auto& [source, name] : {std::pair{DepthSource::kGroundTruth, "ground-truth depth"},
                                     std::pair{DepthSource::kOracle, "oracle"},
                                     std::pair{DepthSource::kStereo, "stereo matching"}}) {
    SCOPED_TRACE(EnumName(source));
    EXPECT_TRUE(PredictorRegistered(source));
    const MadePredictor made = MakePredictor(source, *data, settings);
    ASSERT_NE(made.predictor, nullptr);
    EXPECT_NE(made.predictor->Capabilities().name.find(name), std::string::npos) << made.predictor->Capabilities().name;
    PredictorFrame frame;
    frame.index = 1;
    const GreyImage grey = data->ReadGrey(1, Side::kLeft);
    frame.grey = &grey;
    const KeyframePrediction p = made.predictor->PredictKeyframe(frame);
    EXPECT_EQ(p.depth.width(), grey.width());
    EXPECT_EQ(made.model_path, "");
  }
  EXPECT_FALSE(MakePredictor(DepthSource::kStereo, *data, settings).record.is_null());  // The offset used.
}

TEST(PredictorRegistry, WhatADatasetOrTheBinaryLacksIsAnError) {
  testing::TempDir dir;
  const std::string drive = RenderDrive(dir);
  fs::remove_all(fs::path(drive) / SyntheticGroundTruth::kFolder);
  const std::unique_ptr<StereoDataset> data = OpenDataset(drive);
  EXPECT_THROW_WITH(MakePredictor(DepthSource::kGroundTruth, *data, {}), DataError, "no synthetic ground_truth/");
  EXPECT_THROW_WITH(MakePredictor(DepthSource::kOracle, *data, {}), DataError, "the oracle is built from it");
  // This test binary has no libtorch: the model source is not registered here.
  EXPECT_FALSE(PredictorRegistered(DepthSource::kModel));
  EXPECT_THROW_WITH(MakePredictor(DepthSource::kModel, *data, {}), NotImplementedError, "depth = model is not in");
}

}  // namespace
}  // namespace d3vo

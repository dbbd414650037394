// The model at run time (infer/): maps at every input size and their focal scaling, other input
// sizes and bfloat16, the VO's predictor fed as `infer` feeds the networks, and terms a model was not
// trained for refused. Tiny models from tests/train/fixtures.h.
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include "common/dataset.h"
#include "common/error.h"
#include "common/files.h"
#include "infer/depth_model.h"
#include "predictors/model_predictor.h"
#include "tests/test_util.h"
#include "tests/train/fixtures.h"
#include "train/loss.h"
#include "infer/model_file.h"
#include "infer/networks.h"
#include "train/train_data.h"
#include "train/trainer.h"
#include "vo/system.h"

namespace d3vo {
namespace {

// The depth of the network as trained (DisparityToDepth of scale 0) for an input of its size.
GreyImage NetworkDepth(LoadedModel& loaded, const RgbImage& input) {
  at::NoGradGuard no_grad;
  return MapToImage(
      DisparityToDepth(loaded.depth_net->forward(ImagesToTensor({&input}, at::kCPU)).disparity[0], 0.1, 100.0), 0);
}

// max |a - k b| / b over the pixels of two maps of one size.
double LargestRelativeDifference(const GreyImage& a, const GreyImage& b, double k = 1.0) {
  double largest = 0;
  for (int y = 0; y < a.height(); ++y) {
    for (int x = 0; x < a.width(); ++x) {
      const double bx = b.at(x, y);
      largest = std::max(largest, std::abs(a.at(x, y) - k * bx) / bx);
    }
  }
  return largest;
}

// The run-time side of a model file: maps of every input size, the focal scaling, PoseNet's pair,
// and the VO's predictor.
TEST(Inference, MapsHaveTheInputsSizeAndDepthScalesWithTheFocalLength) {
  testing::TempDir dir;
  const std::string drive = RenderDrive(dir, 6);
  const std::string path = TinyModel(dir, drive, 3);
  const DepthModel model(path);
  EXPECT_EQ(model.input_width(), 128);
  EXPECT_EQ(model.input_height(), 64);
  const std::unique_ptr<StereoDataset> data = OpenDataset(drive);
  const double fx = data->Rig().left().fx();
  EXPECT_NEAR(model.training_focal(), fx * 128 / 192, 1e-9);

  const RgbImage frame = data->ReadRgb(2, Side::kLeft);  // 192x96, the training camera.
  const RgbImage small = ResizeRgb(frame, 57, 33), large = ResizeRgb(frame, 300, 150);
  const std::vector<DepthMaps> maps = model.Predict({&frame, &small, &large}, {fx, 0.0, 2 * fx * 300 / 192});
  ASSERT_EQ(maps.size(), 3u);
  const int sizes[3][2] = {{192, 96}, {57, 33}, {300, 150}};
  for (int i = 0; i < 3; ++i) {
    for (const GreyImage* m : {&maps[i].depth, &maps[i].right_depth, &maps[i].uncertainty}) {
      EXPECT_EQ(m->width(), sizes[i][0]) << i;
      EXPECT_EQ(m->height(), sizes[i][1]) << i;
    }
  }
  EXPECT_EQ(maps[0].focal_scale, 1.0);  // The training camera: exactly 1.
  EXPECT_EQ(maps[1].focal_scale, 1.0);  // Unknown fx: no scaling.
  EXPECT_NEAR(maps[2].focal_scale, 2.0, 1e-12);
  // The same image alone, with its depth unscaled, is half the scaled one; a batch gives what single
  // calls give; depth lies in the model's range (times the scale), uncertainty is positive.
  const DepthMaps alone = model.Predict({&large}).front();
  EXPECT_EQ(alone.focal_scale, 1.0);
  double worst = 0;
  for (int y = 0; y < 150; ++y) {
    for (int x = 0; x < 300; ++x) {
      worst = std::max(worst, std::abs(maps[2].depth.at(x, y) - 2.0 * alone.depth.at(x, y)) / alone.depth.at(x, y));
      EXPECT_GE(alone.depth.at(x, y), 0.1 - 1e-4);
      EXPECT_LE(alone.depth.at(x, y), 100.0 + 1e-3);
      EXPECT_GT(alone.uncertainty.at(x, y), 0.0f);
    }
  }
  EXPECT_LT(worst, 1e-4);
  // At the input size the depth is the network's own map, DisparityToDepth of scale 0.
  const RgbImage input = ResizeRgb(frame, 128, 64);
  const DepthMaps direct = model.Predict({&input}).front();
  LoadedModel loaded = LoadModel(path);
  at::NoGradGuard no_grad;
  // Prepared for inference (batch norms folded, oneDNN's layout) it is the same map to float rounding.
  const double largest = LargestRelativeDifference(direct.depth, NetworkDepth(loaded, input));
  EXPECT_LT(largest, 1e-4);
  EXPECT_GT(largest, 0.0);  // Not the same computation.
  // PoseNet prepared likewise gives the pose of the network as trained.
  const RgbImage previous = ResizeRgb(data->ReadRgb(1, Side::kLeft), 128, 64);
  const PoseOutput trained =
      loaded.pose_net->forward(ImagesToTensor({&previous}, at::kCPU), ImagesToTensor({&input}, at::kCPU));
  const PairPrediction prepared = model.PredictPair(data->ReadRgb(1, Side::kLeft), frame);
  EXPECT_NEAR(prepared.a, trained.a.item<double>(), 1e-5);
  EXPECT_NEAR(prepared.second_from_first.translation().x(),
              PoseMatrix(trained.axis_angle, trained.translation)[0][0][3].item<double>(), 1e-6);

  const PairPrediction pair = model.PredictPair(data->ReadRgb(1, Side::kLeft), frame);
  EXPECT_GT(pair.a, 0.0);
  EXPECT_TRUE(pair.second_from_first.translation().allFinite());
  EXPECT_NEAR(pair.information(0, 0), 1.0 / (0.05 * 0.05), 1e-6);

  ModelPredictor predictor(model, fx);
  const GreyImage grey = data->ReadGrey(2, Side::kLeft);
  PredictorFrame f;
  f.index = 2, f.grey = &grey;
  const KeyframePrediction p = predictor.PredictKeyframe(f);
  EXPECT_EQ(p.depth.width(), 192);
  EXPECT_EQ(p.uncertainty.height(), 96);
  EXPECT_NEAR(p.baseline, 0.54, 1e-9);
  PredictorFrame g = f;
  g.index = 3;
  EXPECT_TRUE(predictor.PredictPair(f, g).has_value());

  EXPECT_THROW_WITH(DepthModel(dir.File("missing.d3vo")), IoError, "missing.d3vo");
}

// SetInputSize runs the networks at another size: the network's own map at that size (the training
// camera unscaled, another camera scaled against it at the new size), maps still at the image's
// size; bad sizes are refused.
TEST(Inference, TheNetworksRunAtAnotherInputSize) {
  testing::TempDir dir;
  const std::string drive = RenderDrive(dir, 6);
  const std::string path = TinyModel(dir, drive, 4);
  DepthModel model(path);
  const std::unique_ptr<StereoDataset> data = OpenDataset(drive);
  const double fx = data->Rig().left().fx();
  const RgbImage frame = data->ReadRgb(2, Side::kLeft);  // 192x96, the training camera.
  const DepthMaps native = model.Predict({&frame}, {fx}).front();
  EXPECT_THROW_WITH(model.SetInputSize(100, 64), ConfigError, "100x64");
  EXPECT_THROW_WITH(model.SetInputSize(0, 64), ConfigError, "multiple of 32");
  EXPECT_EQ(model.input_width(), 128);  // Unchanged by a refused size.
  model.SetInputSize(256, 128);
  EXPECT_EQ(model.input_width(), 256);
  EXPECT_EQ(model.input_height(), 128);
  EXPECT_NEAR(model.training_focal(), fx * 256 / 192, 1e-9);  // The training camera at the new size.
  EXPECT_EQ(model.Predict({&frame}, {fx}).front().focal_scale, 1.0);
  const DepthMaps scaled = model.Predict({&frame}, {2 * fx}).front();
  const DepthMaps raw = model.Predict({&frame}).front();
  EXPECT_EQ(scaled.depth.width(), 192);
  EXPECT_EQ(scaled.uncertainty.height(), 96);
  EXPECT_NEAR(scaled.focal_scale, 2.0, 1e-12);
  // At exactly the new input size the unscaled depth is the network's map at that size.
  const RgbImage input = ResizeRgb(frame, 256, 128);
  const DepthMaps direct = model.Predict({&input}).front();
  LoadedModel loaded = LoadModel(path);
  const double largest = LargestRelativeDifference(direct.depth, NetworkDepth(loaded, input));
  const double scale_error = LargestRelativeDifference(scaled.depth, raw.depth, 2.0);
  const double changed = LargestRelativeDifference(raw.depth, native.depth);
  EXPECT_LT(largest, 1e-4);
  EXPECT_LT(scale_error, 1e-4);
  EXPECT_GT(changed, 1e-3);  // Another input size, another map.
  const PairPrediction pair = model.PredictPair(data->ReadRgb(1, Side::kLeft), frame);
  EXPECT_TRUE(pair.second_from_first.translation().allFinite());
}

TEST(Inference, TheModelRunsInBfloat16WhereTheCpuHasIt) {
  testing::TempDir dir;
  const std::string drive = RenderDrive(dir, 6);
  const std::string path = TinyModel(dir, drive, 4);
  DepthModel model(path);
  const std::unique_ptr<StereoDataset> data = OpenDataset(drive);
  const RgbImage frame = data->ReadRgb(2, Side::kLeft);
  const DepthMaps exact = model.Predict({&frame}).front();
  EXPECT_EQ(model.precision(), Precision::kFloat);
  std::string why;
  if (!Bfloat16InferenceOffered(&why)) {
    EXPECT_THROW_WITH(model.SetPrecision(Precision::kBf16), ConfigError, "bfloat16");
    GTEST_SKIP() << "no bfloat16 kernels on this CPU: " << why;
  }
  model.SetPrecision(Precision::kBf16);
  EXPECT_EQ(model.precision(), Precision::kBf16);
  const DepthMaps low = model.Predict({&frame}).front();
  EXPECT_EQ(low.depth.width(), exact.depth.width());
  const double depth = LargestRelativeDifference(low.depth, exact.depth);
  const double right = LargestRelativeDifference(low.right_depth, exact.right_depth);
  EXPECT_LT(depth, 0.01);
  EXPECT_LT(right, 0.01);
  EXPECT_GT(depth, 0.0);  // bfloat16 did run (float would give the same bits).
  model.SetPrecision(Precision::kFloat);
  EXPECT_EQ(LargestRelativeDifference(model.Predict({&frame}).front().depth, exact.depth), 0.0);
}

// Records, per frame, the network input the model predictor builds from what the VO hands it.
class RecordingPredictor : public Predictor {
 public:
  RecordingPredictor(const DepthModel& model, double fx) : model_(model), inner_(model, fx) {}
  KeyframePrediction PredictKeyframe(const PredictorFrame& frame) override {
    keyframe_inputs[frame.index] = model_.InputTensor(ModelPredictor::NetworkImage(frame));
    return inner_.PredictKeyframe(frame);
  }
  std::optional<PairPrediction> PredictPair(const PredictorFrame& first, const PredictorFrame& second) override {
    pair_inputs[first.index] = model_.InputTensor(ModelPredictor::NetworkImage(first));
    pair_inputs[second.index] = model_.InputTensor(ModelPredictor::NetworkImage(second));
    return inner_.PredictPair(first, second);
  }
  PredictorCapabilities Capabilities() const override { return inner_.Capabilities(); }
  std::map<size_t, std::vector<float>> keyframe_inputs, pair_inputs;

 private:
  const DepthModel& model_;
  ModelPredictor inner_;
};

// At run time the networks get what `d3vo infer` gives them for the same image (the dataset's
// colour image, as in training), for the keyframes' depth and PoseNet's pairs alike; the grey
// image copied into three channels is another input.
TEST(Inference, TheVoFeedsTheNetworksTheImagesInferFeedsThem) {
  testing::TempDir dir;
  const std::string drive = RenderDrive(dir, 6);
  const DepthModel model(TinyModel(dir, drive, 5));
  const std::unique_ptr<StereoDataset> data = OpenDataset(drive);
  RecordingPredictor predictor(model, data->Rig().left().fx());
  VoOptions options;
  options.tracker.pose_prior_weight = 1.0;  // Asks for PoseNet's pairs.
  VisualOdometry vo(data->Rig().left(), options, &predictor);
  for (size_t i = 0; i < data->NumFrames(); ++i) {
    const RgbImage colour = data->ReadRgb(i, Side::kLeft);  // As `d3vo vo` reads a frame for a model.
    vo.AddFrame(data->ReadGrey(i, Side::kLeft), data->Timestamp(i), i, &colour);
  }
  vo.Finish();
  ASSERT_FALSE(predictor.keyframe_inputs.empty());
  ASSERT_EQ(predictor.pair_inputs.size(), data->NumFrames());
  for (const auto* inputs : {&predictor.keyframe_inputs, &predictor.pair_inputs}) {
    for (const auto& [index, tensor] : *inputs) {
      const RgbImage infer = data->ReadRgb(index, Side::kLeft);  // What `d3vo infer DRIVE` predicts from.
      EXPECT_TRUE(tensor == model.InputTensor(infer)) << "frame " << index;
      const RgbImage grey = GreyToRgb(data->ReadGrey(index, Side::kLeft), 1.0f / 255.0f);
      EXPECT_FALSE(tensor == model.InputTensor(grey)) << "frame " << index << ": the render is in colour";
    }
  }
}

// A term the predictor cannot feed is refused when the VO starts: a model trained without the
// right-depth and uncertainty heads has no virtual stereo and no uncertainty weights.
TEST(Inference, TermsAModelWasNotTrainedForAreRefused) {
  testing::TempDir dir;
  const std::string drive = RenderDrive(dir, 6);
  const DepthModel model(TinyModel(dir, drive, 6, "baseline", "baseline"));
  const DepthModel full(TinyModel(dir, drive, 6));
  const std::unique_ptr<StereoDataset> data = OpenDataset(drive);
  ModelPredictor predictor(model, data->Rig().left().fx()), full_predictor(full, data->Rig().left().fx());
  EXPECT_FALSE(predictor.Capabilities().right_depth);
  EXPECT_FALSE(predictor.Capabilities().uncertainty);
  EXPECT_TRUE(predictor.Capabilities().pair);
  EXPECT_TRUE(full_predictor.Capabilities().right_depth);
  EXPECT_TRUE(full_predictor.Capabilities().uncertainty);
  VoOptions dd;
  dd.window.virtual_stereo_weight = 1.0;
  EXPECT_THROW_WITH(VisualOdometry(data->Rig().left(), dd, &predictor), ConfigError,
                    "virtual stereo (Dd) (vo.window.virtual_stereo_weight) needs a right-image depth, which the model");
  EXPECT_THROW_WITH(VisualOdometry(data->Rig().left(), dd, &predictor), ConfigError, "right-depth term");
  VoOptions du;
  du.photometric.uncertainty_alpha = 0.1;
  EXPECT_THROW_WITH(VisualOdometry(data->Rig().left(), du, &predictor), ConfigError, "uncertainty term");
  VoOptions dp;
  dp.window.pose_factor_weight = 1.0;
  dp.tracker.pose_prior_weight = 1.0;
  EXPECT_NO_THROW(VisualOdometry(data->Rig().left(), dp, &predictor));  // PoseNet is always trained.
  dd.photometric.uncertainty_alpha = 0.1;
  EXPECT_NO_THROW(VisualOdometry(data->Rig().left(), dd, &full_predictor));
}

}  // namespace
}  // namespace d3vo

// The trainer (train/trainer.h): resume equals an uninterrupted run, export and the model file's
// bad-file errors, fine-tuning from a model. Small images and few steps.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/serialize.h>
#include <torch/serialize/archive.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <string>

#include "common/dataset.h"
#include "common/error.h"
#include "common/files.h"
#include "infer/model_file.h"
#include "infer/networks.h"
#include "tests/test_util.h"
#include "tests/train/fixtures.h"
#include "train/loss.h"
#include "train/train_data.h"
#include "train/trainer.h"

namespace d3vo {
namespace {
namespace fs = std::filesystem;

// ---------------------------------------------------------------- trainer: resume, export

std::map<std::string, at::Tensor> CheckpointTensors(const std::string& path) {
  torch::serialize::InputArchive archive, depth;
  archive.load_from(path);
  archive.read("depth_net", depth);
  DepthNet net;
  net->load(depth);
  std::map<std::string, at::Tensor> tensors;
  for (const auto& p : net->named_parameters()) tensors[p.key()] = p.value().clone();
  for (const auto& b : net->named_buffers()) tensors[b.key()] = b.value().clone();
  return tensors;
}

TEST(Training, AResumedRunEndsWithTheWeightsOfAnUninterruptedOne) {
  testing::TempDir dir;
  const std::string drive = RenderDrive(dir, 12);
  TrainRun straight;
  straight.data = drive, straight.out = dir.File("straight"), straight.seed = 5;
  CreateDirectories(straight.out);
  const TrainSummary a = RunTraining(TinyTraining(), straight);
  EXPECT_EQ(a.steps, 4);
  EXPECT_EQ(ReadTextLines(straight.out + "/train.jsonl").size(), 4u);
  EXPECT_TRUE(a.last_validation.contains("depth")) << a.last_validation.dump();  // Synthetic ground truth.

  TrainRun split;
  split.data = drive, split.out = dir.File("split"), split.seed = 5;
  CreateDirectories(split.out);
  split.stop_at_step = 2;
  EXPECT_EQ(RunTraining(TinyTraining(), split).steps, 2);
  EXPECT_EQ(ReadCheckpointInfo(split.out + "/checkpoint.pt").step, 2);
  const auto elapsed = [&](size_t line) {
    return Json::parse(ReadTextLines(split.out + "/train.jsonl").at(line).text)["elapsed_s"].get<double>();
  };
  const double before_resume = elapsed(1);
  split.stop_at_step = 0;
  split.resume = true;
  EXPECT_EQ(RunTraining(TinyTraining(), split).steps, 4);
  EXPECT_EQ(ReadTextLines(split.out + "/train.jsonl").size(), 4u);
  // The training time counts on across the resume.
  EXPECT_EQ(elapsed(1), before_resume);
  EXPECT_GT(elapsed(2), before_resume);

  const auto wa = CheckpointTensors(straight.out + "/checkpoint.pt");
  const auto wb = CheckpointTensors(split.out + "/checkpoint.pt");
  ASSERT_EQ(wa.size(), wb.size());
  for (const auto& [name, tensor] : wa) {
    EXPECT_TRUE(at::equal(tensor, wb.at(name))) << name << " differs after resuming";
  }

  // Export: one file, its metadata, the weights back; bad files are clear errors.
  const std::string model = dir.File("model.d3vo");
  const Json metadata = ExportModel(straight.out, model);
  EXPECT_EQ(metadata["format"], kModelFormat);
  EXPECT_EQ(metadata["input_size"], Json::array({128, 64}));
  EXPECT_NEAR(metadata["baseline"].get<double>(), 0.54, 1e-9);
  EXPECT_EQ(metadata["loss_terms"]["uncertainty"], true);
  EXPECT_EQ(metadata["trained_steps"], 4);
  EXPECT_EQ(ReadModelMetadata(model), metadata);
  const LoadedModel loaded = LoadModel(model);
  for (const auto& p : loaded.depth_net->named_parameters()) {
    EXPECT_TRUE(at::equal(p.value(), wa.at(p.key()))) << p.key();
  }
  EXPECT_EQ(metadata["weights"], "float32");
  {  // Half precision: about half the file, each weight its float16 rounding, loaded as float32.
    const std::string half = dir.File("half.d3vo");
    ExportOptions as_half;
    as_half.weights = "float16";
    as_half.about = Json{{"data", "a tiny render"}};
    const Json half_metadata = ExportModel(straight.out, half, as_half);
    EXPECT_EQ(half_metadata["weights"], "float16");
    EXPECT_EQ(ReadModelMetadata(half)["about"]["data"], "a tiny render");
    EXPECT_LT(fs::file_size(half), 0.55 * fs::file_size(model));
    LoadedModel from_half = LoadModel(half);
    DepthNet float_net = loaded.depth_net;
    for (const auto& p : from_half.depth_net->named_parameters()) {
      EXPECT_EQ(p.value().scalar_type(), at::kFloat) << p.key();
      EXPECT_TRUE(at::equal(p.value(), wa.at(p.key()).to(at::kHalf).to(at::kFloat))) << p.key();
      EXPECT_FALSE(at::equal(p.value(), wa.at(p.key())) && p.value().numel() > 1000) << p.key() << " was not rounded";
    }
    at::NoGradGuard no_grad;
    const at::Tensor image = at::rand({1, 3, 64, 128});
    const at::Tensor a = float_net->forward(image).disparity[0];
    const at::Tensor b = from_half.depth_net->forward(image).disparity[0];
    EXPECT_LT((a - b).abs().max().item<double>(), 1e-2);
    as_half.weights = "int8";
    EXPECT_THROW_WITH(ExportModel(straight.out, dir.File("x.d3vo"), as_half), ConfigError, "int8");
    as_half.weights = "float16";
    as_half.about = Json::array({1, 2});
    EXPECT_THROW_WITH(ExportModel(straight.out, dir.File("x.d3vo"), as_half), ConfigError, "JSON object");
  }
  const std::string bytes = ReadTextFile(model);
  WriteFileAtomically(dir.File("truncated.d3vo"), bytes.substr(0, bytes.size() / 2));
  EXPECT_THROW_WITH(ReadModelMetadata(dir.File("truncated.d3vo")), IoError, "truncated.d3vo");
  EXPECT_THROW_WITH(LoadModel(dir.File("truncated.d3vo")), IoError, "truncated.d3vo");
  EXPECT_THROW_WITH(ReadModelMetadata(dir.Write("foreign.d3vo", "P6 not a model")), IoError, "foreign.d3vo");
  EXPECT_THROW_WITH(ReadModelMetadata(straight.out + "/checkpoint.pt"), IoError, "not a d3vo model");
  EXPECT_THROW_WITH(ReadModelMetadata(dir.File("missing.d3vo")), IoError, "missing.d3vo");
  {  // A future format version.
    torch::serialize::OutputArchive archive;
    Json future = metadata;
    future["format_version"] = 99;
    archive.write("metadata", c10::IValue(future.dump()));
    archive.save_to(dir.File("future.d3vo"));
  }
  EXPECT_THROW_WITH(ReadModelMetadata(dir.File("future.d3vo")), DataError, "version 99");
  // PoseNet's output scales are recorded; a file written before they were (no record) loads with
  // the 0.01 both had then, a nonsensical one is refused.
  EXPECT_EQ(metadata["pose_output_scale"], (Json{{"rotation", 0.01}, {"translation", 0.01}}));
  const auto rewrite = [&](const std::string& name, const std::function<void(Json&)>& edit) {
    torch::serialize::OutputArchive archive, depth, pose;
    loaded.depth_net->save(depth);
    loaded.pose_net->save(pose);
    archive.write("depth_net", depth);
    archive.write("pose_net", pose);
    Json changed = metadata;
    edit(changed);
    archive.write("metadata", c10::IValue(changed.dump()));
    archive.save_to(dir.File(name));
    return dir.File(name);
  };
  LoadedModel scaled = LoadModel(rewrite("scaled.d3vo", [](Json& m) { m["pose_output_scale"]["translation"] = 1.0; }));
  EXPECT_EQ(scaled.pose_net->translation_scale(), 1.0);
  LoadedModel legacy = LoadModel(rewrite("legacy.d3vo", [](Json& m) { m.erase("pose_output_scale"); }));
  EXPECT_EQ(legacy.pose_net->rotation_scale(), 0.01);
  EXPECT_EQ(legacy.pose_net->translation_scale(), 0.01);
  {
    at::NoGradGuard no_grad;
    const at::Tensor first = at::rand({1, 3, 64, 128}), second = at::rand({1, 3, 64, 128});
    const PoseOutput now = scaled.pose_net->forward(first, second), then = legacy.pose_net->forward(first, second);
    EXPECT_TRUE(at::allclose(now.translation * 0.01, then.translation, 1e-5, 1e-9));
    EXPECT_TRUE(at::allclose(now.axis_angle, then.axis_angle, 1e-5, 1e-9));
  }
  EXPECT_THROW_WITH(LoadModel(rewrite("negative.d3vo", [](Json& m) { m["pose_output_scale"]["translation"] = -1; })),
                    DataError, "pose_output_scale.translation");
  // Openable but damaged (the archive's checksums agree): named errors, never a library's text.
  {  // A number JSON cannot hold, as a hand edit would leave it.
    torch::serialize::OutputArchive archive;
    archive.write("metadata", c10::IValue(std::string(R"({"format": "d3vo-model", "baseline": 1e999})")));
    archive.save_to(dir.File("huge.d3vo"));
  }
  EXPECT_THROW_WITH(ReadModelMetadata(dir.File("huge.d3vo")), DataError, "huge.d3vo: the model's metadata record");
  {  // A record under another name.
    torch::serialize::OutputArchive archive, depth;
    loaded.depth_net->save(depth);
    archive.write("depth_nett", depth);
    archive.write("metadata", c10::IValue(metadata.dump()));
    archive.save_to(dir.File("renamed.d3vo"));
  }
  EXPECT_THROW_WITH(LoadModel(dir.File("renamed.d3vo")), DataError, "renamed.d3vo: the weights do not fit");
  {  // NaN weights: a model refuses to load, a checkpoint to be exported; both name the tensor.
    at::NoGradGuard no_grad;
    const auto named = loaded.depth_net->named_parameters();
    const std::string key = named.begin()->key();
    at::Tensor weight = named.begin()->value();
    const at::Tensor kept = weight.clone();
    weight.view(-1)[3].fill_(std::nan(""));
    EXPECT_THROW_WITH(LoadModel(rewrite("nan.d3vo", [](Json&) {})), DataError, "NaN or infinite weights (depth_net." + key);
    torch::serialize::InputArchive from;
    from.load_from(straight.out + "/checkpoint.pt");
    c10::IValue info, step;
    from.read("info", info);
    from.read("step", step);
    torch::serialize::OutputArchive checkpoint, depth, pose;
    loaded.depth_net->save(depth);
    loaded.pose_net->save(pose);
    checkpoint.write("depth_net", depth);
    checkpoint.write("pose_net", pose);
    checkpoint.write("format", c10::IValue(std::string(kCheckpointFormat)));
    checkpoint.write("step", step);
    checkpoint.write("info", info);
    checkpoint.save_to(dir.File("nan.pt"));
    weight.copy_(kept);
    EXPECT_THROW_WITH(ExportModel(dir.File("nan.pt"), dir.File("from_nan.d3vo")), DataError, "NaN or infinite weights");
    EXPECT_FALSE(fs::exists(dir.File("from_nan.d3vo")));
  }
  EXPECT_THROW_WITH(ExportModel(dir.File("foreign.d3vo"), dir.File("x.d3vo")), IoError, "foreign.d3vo");
}

// Fine-tuning: train.init starts from a model file's weights (both networks); a model whose depth
// range or PoseNet scales differ from the run's is refused, and so is init with encoder weights.
TEST(Training, InitStartsFromTheWeightsOfAModel) {
  testing::TempDir dir;
  const std::string drive = RenderDrive(dir, 6);
  const std::string model = TinyModel(dir, drive, 3);
  const LoadedModel start = LoadModel(model);
  TrainOptions options = TinyTraining();
  options.init = model;
  options.learning_rate = 1e-9;  // One step that changes the weights by about 1e-9.
  const auto run_in = [&](const std::string& name, const TrainOptions& o) {
    TrainRun run;
    run.data = drive, run.out = dir.File(name), run.seed = 8, run.stop_at_step = 1;
    CreateDirectories(run.out);
    RunTraining(o, run);
    return CheckpointTensors(run.out + "/checkpoint.pt");
  };
  const auto tuned = run_in("tuned", options);
  TrainOptions fresh_options = options;
  fresh_options.init.clear();
  const auto fresh = run_in("fresh", fresh_options);
  double tuned_gap = 0, fresh_gap = 0;
  for (const auto& p : start.depth_net->named_parameters()) {
    tuned_gap = std::max(tuned_gap, (tuned.at(p.key()) - p.value()).abs().max().item<double>());
    fresh_gap = std::max(fresh_gap, (fresh.at(p.key()) - p.value()).abs().max().item<double>());
  }
  EXPECT_LT(tuned_gap, 1e-6);
  EXPECT_GT(fresh_gap, 1e-2);  // Another initialization: the check can tell.
  EXPECT_EQ(ExportModel(dir.File("tuned"), dir.File("tuned.d3vo"))["initialized_from"], model);
  TrainOptions other_range = options;
  other_range.loss.max_depth = 50;
  EXPECT_THROW_WITH(run_in("range", other_range), ConfigError, "train.loss.min_depth / max_depth");
  TrainOptions other_scale = options;
  other_scale.posenet.translation_scale *= 2;
  EXPECT_THROW_WITH(run_in("scale", other_scale), ConfigError, "PoseNet output scales");
  TrainOptions both = options;
  both.encoder_weights = dir.File("resnet18.pt");
  EXPECT_THROW_WITH(run_in("both", both), ConfigError, "choose one");
}

}  // namespace
}  // namespace d3vo

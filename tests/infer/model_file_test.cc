// The model file (infer/model_file.h) on its own: what WriteModelFile writes, LoadModel and
// ReadModelMetadata read back (float32 exactly, float16 to half precision); NaN weights are never
// written. Export from a checkpoint and the bad-file errors: tests/train/trainer_test.cc.
#include "infer/model_file.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "common/error.h"
#include "tests/test_util.h"

namespace d3vo {
namespace {

// Every parameter and buffer of `a` equals `b`'s within `tolerance` (relative to its largest value).
void ExpectSameWeights(const torch::nn::Module& a, const torch::nn::Module& b, double tolerance) {
  const auto pa = a.named_parameters(), pb = b.named_parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (const auto& p : pa) {
    const at::Tensor& other = pb[p.key()];
    const double scale = std::max(p.value().abs().max().item<double>(), 1e-12);
    EXPECT_LE((p.value() - other).abs().max().item<double>(), tolerance * scale) << p.key();
  }
  const auto ba = a.named_buffers(), bb = b.named_buffers();
  ASSERT_EQ(ba.size(), bb.size());
  for (const auto& p : ba) {
    if (!p.value().is_floating_point()) continue;
    const double scale = std::max(p.value().abs().max().item<double>(), 1e-12);
    EXPECT_LE((p.value() - bb[p.key()]).abs().max().item<double>(), tolerance * scale) << p.key();
  }
}

TEST(ModelFile, WhatIsWrittenLoadsBack) {
  const testing::TempDir dir;
  at::manual_seed(5);
  DepthNet depth;
  PoseNet pose(0.02, 0.05);
  {  // Batch-norm statistics that are not the defaults, so that buffers are compared too.
    at::NoGradGuard no_grad;
    for (auto& b : depth->named_buffers()) {
      if (b.value().is_floating_point()) b.value().uniform_(0.5, 1.5);
    }
  }
  const Json metadata{{"input_size", {64, 32}},
                      {"pose_output_scale", {{"rotation", 0.02}, {"translation", 0.05}}},
                      {"format", "something else"}};
  const std::string path = dir.File("m.d3vo");
  const Json written = WriteModelFile(path, depth, pose, metadata);
  EXPECT_EQ(written["format"], kModelFormat);  // Set here, whatever the caller passed.
  EXPECT_EQ(written["format_version"], kModelFormatVersion);
  EXPECT_EQ(written.begin().key(), "format");
  EXPECT_EQ(written["input_size"], metadata["input_size"]);
  EXPECT_EQ(ReadModelMetadata(path), written);
  const LoadedModel loaded = LoadModel(path);
  EXPECT_EQ(loaded.metadata, written);
  EXPECT_EQ(loaded.pose_net->rotation_scale(), 0.02);
  EXPECT_EQ(loaded.pose_net->translation_scale(), 0.05);
  EXPECT_FALSE(loaded.depth_net->is_training());
  ExpectSameWeights(*depth, *loaded.depth_net, 0.0);
  ExpectSameWeights(*pose, *loaded.pose_net, 0.0);

  // Half precision: about half the file; the weights to float16's 11 significant bits.
  const std::string half = dir.File("h.d3vo");
  WriteModelFile(half, depth, pose, metadata, /*half=*/true);
  EXPECT_LT(std::filesystem::file_size(half), 0.55 * std::filesystem::file_size(path));
  const LoadedModel from_half = LoadModel(half);
  ExpectSameWeights(*depth, *from_half.depth_net, 1e-3);
  ExpectSameWeights(*pose, *from_half.pose_net, 1e-3);
  EXPECT_EQ(from_half.depth_net->parameters()[0].scalar_type(), at::kFloat);

  // A NaN weight is never written (the file that was there stays).
  {
    at::NoGradGuard no_grad;
    pose->parameters()[3].view(-1)[0] = std::nan("");
  }
  EXPECT_THROW_WITH(WriteModelFile(path, depth, pose, metadata), DataError, "NaN or infinite weights (pose_net.");
  EXPECT_EQ(ReadModelMetadata(path), written);
}

}  // namespace
}  // namespace d3vo

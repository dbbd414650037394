// The networks (infer/networks.h): shapes and ranges, every inference mode against the network as
// trained, two threads at once, bfloat16, the torchvision ResNet-18 import, the arithmetic count.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/serialize.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "common/error.h"
#include "common/files.h"
#include "infer/depth_model.h"
#include "infer/networks.h"
#include "infer/torch_runtime.h"
#include "tests/test_util.h"

namespace d3vo {
namespace {
namespace fs = std::filesystem;

TEST(Networks, ConvolutionArithmeticIsCountedAsTwiceTheMultiplyAdds) {
  at::NoGradGuard no_grad;
  // 8 -> 4 channels, 3x3, stride 2, padding 1 on 16x20: output 8x10; 4 * 8 * 9 * 80 multiply-adds
  // per image, batch 2; a second, 1x1 convolution adds 2 * 4 * 4 * 80; other operators do not count.
  const at::Tensor x = at::rand({2, 8, 16, 20}), w = at::rand({4, 8, 3, 3}), b = at::rand({4});
  const at::Tensor w2 = at::rand({4, 4, 1, 1});
  const double gflop = d3vo::ConvolutionGflop([&] {
    const at::Tensor y = at::conv2d(x, w, b, /*stride=*/2, /*padding=*/1);
    (void)at::relu(at::conv2d(y, w2) + 1.0).sum();
  });
  EXPECT_NEAR(gflop * 1e9, 2.0 * 2 * (4 * 8 * 9 * 80 + 4 * 4 * 80), 1e-6);
  EXPECT_EQ(d3vo::ConvolutionGflop([] {}), 0.0);
  EXPECT_GT(d3vo::MeasureMatmulGflops(128, 2), 0.0);
}

TEST(Networks, OutputShapesAndRanges) {
  at::manual_seed(1);
  DepthNet depth;
  PoseNet pose;
  const at::Tensor image = at::rand({2, 3, 64, 96});
  const DepthOutput out = depth->forward(image);
  ASSERT_EQ(out.disparity.size(), 4u);
  for (int s = 0; s < 4; ++s) {
    for (const at::Tensor& t : {out.disparity[s], out.right_disparity[s], out.uncertainty[s]}) {
      EXPECT_EQ(t.sizes(), (std::vector<int64_t>{2, 1, 64 >> s, 96 >> s})) << s;
    }
    EXPECT_GT(out.disparity[s].min().item<double>(), 0.0);
    EXPECT_LT(out.disparity[s].max().item<double>(), 1.0);
    EXPECT_GE(out.uncertainty[s].min().item<double>(), DepthNetImpl::kUncertaintyFloor);
  }
  const at::Tensor depth_m = DisparityToDepth(out.disparity[0], 0.1, 100);
  EXPECT_GE(depth_m.min().item<double>(), 0.1);
  EXPECT_LE(depth_m.max().item<double>(), 100.0);
  const PoseOutput p = pose->forward(image, image.flip({3}));
  EXPECT_EQ(p.axis_angle.sizes(), (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(p.translation.sizes(), (std::vector<int64_t>{2, 3}));
  EXPECT_GT(p.a.min().item<double>(), 0.0);
  EXPECT_LT(p.b.abs().max().item<double>(), 1.0);
  // Small outputs at the start: near identity, a near 1.
  EXPECT_LT(p.axis_angle.abs().max().item<double>(), 0.05);
  EXPECT_NEAR(p.a.mean().item<double>(), 1.0, 0.3);
  EXPECT_THROW(depth->forward(at::rand({1, 3, 50, 96})), DataError);
  // torchvision's names for the encoder.
  const auto params = depth->encoder()->named_parameters();
  for (const char* name : {"conv1.weight", "bn1.bias", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight",
                           "layer2.0.downsample.1.weight", "layer4.1.bn2.weight"}) {
    EXPECT_TRUE(params.contains(name)) << name;
  }
  EXPECT_TRUE(depth->encoder()->named_buffers().contains("layer3.1.bn1.running_var"));
}

TEST(Networks, EveryInferenceModeGivesTheOutputsOfTheNetworkAsTrained) {
  // The same weights (same seed; batch-norm statistics from a few training-mode passes) as trained
  // in eval mode, and prepared for inference in each mode: folded, channels-last, oneDNN (each
  // network as one oneDNN graph; Winograd convolutions where this machine has them) and oneDNN with
  // direct convolutions only, on two input shapes one after the other.
  const auto make = [] {
    at::manual_seed(5);
    auto nets = std::make_pair(DepthNet(), PoseNet());
    at::manual_seed(6);
    for (int i = 0; i < 3; ++i) nets.first->forward(at::rand({2, 3, 64, 96}));
    nets.first->eval();
    nets.second->eval();
    return nets;
  };
  at::NoGradGuard no_grad;
  at::manual_seed(7);
  const std::vector<std::pair<at::Tensor, at::Tensor>> inputs = {{at::rand({1, 3, 64, 128}), at::rand({1, 3, 64, 128})},
                                                                 {at::rand({2, 3, 96, 64}), at::rand({2, 3, 96, 64})}};
  auto reference = make();
  for (const InferenceMode mode :
       {InferenceMode::kFolded, InferenceMode::kChannelsLast, InferenceMode::kOneDnnDirect, InferenceMode::kOneDnn}) {
    SCOPED_TRACE(static_cast<int>(mode));
    auto prepared = make();
    prepared.first->PrepareForInference(mode);
    prepared.second->PrepareForInference(mode);
    for (const auto& [first, second] : inputs) {
      const DepthOutput want = reference.first->forward(first, 1), got = prepared.first->forward(first, 1);
      EXPECT_LT((got.disparity[0] - want.disparity[0]).abs().max().item<double>(), 1e-5);
      EXPECT_LT((got.uncertainty[0] - want.uncertainty[0]).abs().max().item<double>(), 1e-5);
      EXPECT_GT((want.disparity[0].max() - want.disparity[0].min()).item<double>(), 1e-3);  // Not a constant map.
      const PoseOutput pw = reference.second->forward(first, second), pg = prepared.second->forward(first, second);
      EXPECT_LT((pg.axis_angle - pw.axis_angle).abs().max().item<double>(), 1e-6);
      EXPECT_LT((pg.translation - pw.translation).abs().max().item<double>(), 1e-6);
      EXPECT_LT((pg.a - pw.a).abs().max().item<double>(), 1e-5);
      EXPECT_LT((pg.b - pw.b).abs().max().item<double>(), 1e-5);
      EXPECT_GT(pw.translation.abs().max().item<double>(), 1e-5);  // Not trivially zero.
    }
  }
}

TEST(Networks, DepthNetAndPoseNetRunConcurrentlyFromTwoThreads) {
  // The VO's split threading runs DepthNet (mapping thread) while PoseNet runs (tracking thread):
  // every result the same as when each runs alone, bit for bit (oneDNN's shared scratchpad, which
  // both would otherwise use, made this crash or give other values).
  at::manual_seed(5);
  DepthNet depth;
  PoseNet pose;
  depth->PrepareForInference(InferenceMode::kOneDnn);
  pose->PrepareForInference(InferenceMode::kOneDnn);
  torch::NoGradGuard no_grad;
  at::manual_seed(7);
  const at::Tensor image = at::rand({1, 3, 128, 256}), other = at::rand({1, 3, 128, 256});
  const at::Tensor want_depth = depth->forward(image, 1).disparity[0];
  const at::Tensor want_pose = pose->forward(image, other).translation;
  int depth_mismatches = 0, pose_mismatches = 0;
  std::thread mapping([&] {
    for (int i = 0; i < 15; ++i) depth_mismatches += !depth->forward(image, 1).disparity[0].equal(want_depth);
  });
  std::thread tracking([&] {
    for (int i = 0; i < 60; ++i) pose_mismatches += !pose->forward(image, other).translation.equal(want_pose);
  });
  mapping.join();
  tracking.join();
  EXPECT_EQ(depth_mismatches, 0);
  EXPECT_EQ(pose_mismatches, 0);
}

TEST(Networks, Bfloat16InferenceStaysCloseToTheNetworkAsTrained) {
  // DepthNet's graph in bfloat16 (8 significant bits, float accumulation) against the float network:
  // each map within 0.5% per pixel and 0.1% on average (measured with these weights: 0.07% and
  // 0.013%; a trained model's depth: docs/results/2026-12-20-inference.md), on CPUs that have the kernels; elsewhere a clear error.
  std::string why;
  if (!Bfloat16InferenceOffered(&why)) {
    DepthNet net;
    net->eval();
    EXPECT_THROW(net->PrepareForInference(InferenceMode::kOneDnnBf16), ConfigError);
    GTEST_SKIP() << "no bfloat16 kernels on this CPU: " << why;
  }
  at::manual_seed(5);
  DepthNet reference, prepared;
  at::manual_seed(6);
  for (int i = 0; i < 3; ++i) reference->forward(at::rand({2, 3, 64, 96}));
  torch::NoGradGuard no_grad;
  for (const auto& p : reference->named_parameters()) prepared->named_parameters()[p.key()].copy_(p.value());
  for (const auto& b : reference->named_buffers()) prepared->named_buffers()[b.key()].copy_(b.value());
  reference->eval();
  prepared->PrepareForInference(InferenceMode::kOneDnnBf16);
  at::manual_seed(7);
  for (const at::Tensor& image : {at::rand({1, 3, 64, 128}), at::rand({2, 3, 96, 64})}) {
    const DepthOutput want = reference->forward(image, 1), got = prepared->forward(image, 1);
    for (const auto& [g, w] :
         {std::pair{got.disparity[0], want.disparity[0]}, std::pair{got.right_disparity[0], want.right_disparity[0]},
          std::pair{got.uncertainty[0], want.uncertainty[0]}}) {
      const at::Tensor relative = (g - w).abs() / w.abs();
      EXPECT_LT(relative.max().item<double>(), 0.005);
      EXPECT_LT(relative.mean().item<double>(), 0.001);
    }
    EXPECT_GT((want.disparity[0].max() - want.disparity[0].min()).item<double>(), 1e-3);
  }
  // PoseNet's chain in bfloat16: each output within 1% of the largest value of its kind (measured
  // with these weights: 0.17% at most, for b).
  at::manual_seed(8);
  PoseNet pose_reference, pose_prepared;
  for (const auto& p : pose_reference->named_parameters()) pose_prepared->named_parameters()[p.key()].copy_(p.value());
  pose_reference->eval();
  pose_prepared->PrepareForInference(InferenceMode::kOneDnnBf16);
  const at::Tensor first = at::rand({2, 3, 64, 128}), second = at::rand({2, 3, 64, 128});
  const PoseOutput want = pose_reference->forward(first, second), got = pose_prepared->forward(first, second);
  for (const auto& [g, w] : {std::pair{got.axis_angle, want.axis_angle}, std::pair{got.translation, want.translation},
                             std::pair{got.a, want.a}, std::pair{got.b, want.b}}) {
    const double scale = w.abs().max().item<double>();
    EXPECT_GT(scale, 1e-6);
    EXPECT_LT((g - w).abs().max().item<double>(), 0.01 * scale);
  }
}

std::string SystemPythonWithTorchvision() {
  if (std::system("/usr/bin/python3 -c 'import torchvision' > /dev/null 2>&1") == 0) return "/usr/bin/python3";
  return "";
}

TEST(Networks, ImportsATorchvisionResNet18AndGivesTheSameFeatures) {
  const std::string python = SystemPythonWithTorchvision();
  if (python.empty()) {
    if (testing::InCi())
      FAIL() << "CI=true but /usr/bin/python3 has no torchvision (apt-get install python3-torchvision)";
    GTEST_SKIP() << "no python3-torchvision: apt-get install python3-torchvision";
  }
  testing::TempDir dir;
  const std::string script = std::string(D3VO_SOURCE_DIR) + "/scripts/export_torchvision_resnet18.py";
  const std::string command =
      python + " " + script + " --seed 3 --out " + dir.File("r18.pt") + " --features " + dir.File("features.pt");
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  DepthNet depth;
  EXPECT_EQ(ImportTorchvisionResNet18(dir.File("r18.pt"), depth->encoder()), 120);  // 60 parameters + 60 buffers.
  std::ifstream in(dir.File("features.pt"), std::ios::binary);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const c10::Dict<c10::IValue, c10::IValue> reference = torch::pickle_load(bytes).toGenericDict();
  depth->encoder()->eval();
  at::NoGradGuard no_grad;
  const std::vector<at::Tensor> features = depth->encoder()->forward(reference.at("input").toTensor());
  for (int i = 0; i < 5; ++i) {
    const at::Tensor expected = reference.at("f" + std::to_string(i)).toTensor();
    ASSERT_EQ(features[i].sizes(), expected.sizes()) << i;
    const double scale = expected.abs().max().item<double>();
    EXPECT_LT((features[i] - expected).abs().max().item<double>(), 1e-4 * scale) << "feature " << i;
  }
}

TEST(Networks, ImportRejectsFilesThatAreNotAResNet18) {
  testing::TempDir dir;
  DepthNet depth;
  const std::string text = dir.Write("weights.pt", "not a pickle");
  EXPECT_THROW_WITH(ImportTorchvisionResNet18(text, depth->encoder()), IoError, "weights.pt");
  c10::Dict<std::string, at::Tensor> partial;
  partial.insert("conv1.weight", at::zeros({64, 3, 7, 7}));
  const std::vector<char> bytes = torch::pickle_save(c10::IValue(partial));
  WriteFileAtomically(dir.File("partial.pt"), std::string(bytes.begin(), bytes.end()));
  EXPECT_THROW_WITH(ImportTorchvisionResNet18(dir.File("partial.pt"), depth->encoder()), DataError, "bn1");
  partial.insert_or_assign("conv1.weight", at::zeros({64, 3, 5, 5}));
  const std::vector<char> wrong = torch::pickle_save(c10::IValue(partial));
  WriteFileAtomically(dir.File("wrong.pt"), std::string(wrong.begin(), wrong.end()));
  EXPECT_THROW_WITH(ImportTorchvisionResNet18(dir.File("wrong.pt"), depth->encoder()), DataError, "shape");
}

}  // namespace
}  // namespace d3vo

// The loss terms (train/loss.h, photometric_error.h, warp.h) against direct computations and known
// answers, on constructed images and on tiny rendered samples; twenty Adam steps lower it.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/optim/adam.h>

#include <cmath>
#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "common/error.h"
#include "infer/networks.h"
#include "tests/test_util.h"
#include "tests/train/fixtures.h"
#include "train/loss.h"
#include "train/train_data.h"

namespace d3vo {
namespace {
namespace fs = std::filesystem;

at::Tensor Rand(std::vector<int64_t> shape, uint64_t seed) {
  at::manual_seed(seed);
  return at::rand(shape, at::kDouble);
}

// A smooth image with a closed form: f(x + dx, y) is exact, so warps can be checked without
// interpolation hiding an error.
double Texture(double x, double y, int c) {
  return 0.5 + 0.2 * std::sin(0.21 * x + 0.5 * c) * std::cos(0.17 * y) + 0.15 * std::sin(0.05 * x + 0.11 * y + c);
}
at::Tensor TextureImage(int64_t h, int64_t w, double dx) {
  at::Tensor t = at::zeros({1, 3, h, w}, at::kDouble);
  auto a = t.accessor<double, 4>();
  for (int c = 0; c < 3; ++c)
    for (int64_t y = 0; y < h; ++y)
      for (int64_t x = 0; x < w; ++x) a[0][c][y][x] = Texture(static_cast<double>(x) + dx, static_cast<double>(y), c);
  return t;
}

at::Tensor Intrinsics(double f, double cx, double cy, int64_t batch = 1) {
  at::Tensor k = at::zeros({batch, 3, 3}, at::kDouble);
  for (int64_t b = 0; b < batch; ++b) {
    k[b][0][0] = f, k[b][1][1] = f, k[b][0][2] = cx, k[b][1][2] = cy, k[b][2][2] = 1;
  }
  return k;
}


// ---------------------------------------------------------------- photometric error

TEST(Loss, SsimAndPhotometricErrorMatchADirectPerPixelComputation) {
  const at::Tensor x = Rand({1, 2, 6, 7}, 1), y = Rand({1, 2, 6, 7}, 2);
  const at::Tensor ssim = SsimDissimilarity(x, y);
  const at::Tensor photo = PhotometricError(x, y, 0.85);
  const auto reflect = [](int i, int n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); };
  auto xa = x.accessor<double, 4>(), ya = y.accessor<double, 4>();
  for (int py = 0; py < 6; ++py) {
    for (int px = 0; px < 7; ++px) {
      double mean_photo = 0;
      for (int c = 0; c < 2; ++c) {
        double mx = 0, my = 0, sxx = 0, syy = 0, sxy = 0;
        for (int dy = -1; dy <= 1; ++dy) {
          for (int dx = -1; dx <= 1; ++dx) {
            const double a = xa[0][c][reflect(py + dy, 6)][reflect(px + dx, 7)];
            const double b = ya[0][c][reflect(py + dy, 6)][reflect(px + dx, 7)];
            mx += a / 9, my += b / 9, sxx += a * a / 9, syy += b * b / 9, sxy += a * b / 9;
          }
        }
        const double vx = sxx - mx * mx, vy = syy - my * my, cxy = sxy - mx * my;
        const double c1 = 1e-4, c2 = 9e-4;
        const double s = (2 * mx * my + c1) * (2 * cxy + c2) / ((mx * mx + my * my + c1) * (vx + vy + c2));
        const double expected = std::clamp((1 - s) / 2, 0.0, 1.0);
        EXPECT_NEAR(ssim[0][c][py][px].item<double>(), expected, 1e-12);
        mean_photo += (0.85 * expected + 0.15 * std::abs(xa[0][c][py][px] - ya[0][c][py][px])) / 2;
      }
      EXPECT_NEAR(photo[0][0][py][px].item<double>(), mean_photo, 1e-12);
    }
  }
  EXPECT_NEAR(PhotometricError(x, x, 0.85).abs().max().item<double>(), 0.0, 1e-12);
}

TEST(Loss, SharedTargetStatisticsGiveTheSameErrors) {
  // Also the smallest images reflection allows (2 pixels: both neighbours are the same one).
  for (const auto& [h, w] : std::vector<std::pair<int64_t, int64_t>>{{9, 11}, {2, 5}, {4, 2}, {2, 2}}) {
    SCOPED_TRACE(std::to_string(w) + "x" + std::to_string(h));
    const at::Tensor x = Rand({6, 3, h, w}, 8).to(at::kFloat), y = Rand({2, 3, h, w}, 9).to(at::kFloat);
    const at::Tensor shared = PhotometricErrors(x, TargetStatistics(y), 0.85);
    const at::Tensor plain = PhotometricError(x, y.repeat({3, 1, 1, 1}), 0.85);
    ASSERT_EQ(shared.sizes(), plain.sizes());
    EXPECT_LT((shared - plain).abs().max().item<double>(), 1e-6);
    // The fused version: the same values and the same gradient as autograd through the plain one.
    const at::Tensor xg = x.clone().requires_grad_(true), xf = x.clone().requires_grad_(true);
    const at::Tensor weights = Rand({6, 1, h, w}, 10).to(at::kFloat);
    const at::Tensor plain_loss = (PhotometricError(xg, y.repeat({3, 1, 1, 1}), 0.85) * weights).sum();
    const at::Tensor fused = FusedPhotometricErrors(xf, TargetStatistics(y), 0.85);
    EXPECT_LT((fused - plain).abs().max().item<double>(), 1e-6);
    plain_loss.backward();
    (fused * weights).sum().backward();
    EXPECT_LT((xf.grad() - xg.grad()).abs().max().item<double>(), 1e-5 * xg.grad().abs().max().item<double>());
  }
}

// ---------------------------------------------------------------- warping

TEST(Loss, WarpingWithTheIdentityPoseReturnsTheSource) {
  const at::Tensor source = Rand({2, 3, 16, 24}, 3);
  const at::Tensor depth = Rand({2, 1, 16, 24}, 4) * 10 + 1;
  const at::Tensor identity = at::eye(4, at::kDouble).unsqueeze(0).repeat({2, 1, 1});
  const at::Tensor warped = WarpSource(source, depth, Intrinsics(20, 11.5, 7.5, 2), identity);
  EXPECT_LT((warped - source).abs().max().item<double>(), 1e-9);
}

TEST(Loss, StereoWarpOfAFrontoParallelPlaneWithItsTrueDepthMatches) {
  // A plane at z = 8 m, f = 100 px, baseline 0.5 m: disparity 6.25 px; the right camera sees the
  // left image shifted: a point at left pixel u is at u - d in the right image, R(v) = L(v + d).
  const double f = 100, baseline = 0.5, z = 8, d = f * baseline / z;
  const int64_t h = 32, w = 64;
  const at::Tensor left = TextureImage(h, w, 0), right = TextureImage(h, w, d);
  const at::Tensor depth = at::full({1, 1, h, w}, z, at::kDouble);
  const at::Tensor baseline_t = at::full({1}, baseline, at::kDouble);
  const at::Tensor k = Intrinsics(f, 31.5, 15.5);
  const at::Tensor warped = WarpSource(right, depth, k, StereoTransform(baseline_t, +1.0));
  // Away from the left border (where the right camera does not see), the error is interpolation only.
  const at::Tensor inner = (warped - left).narrow(3, 10, w - 12).abs();
  EXPECT_LT(inner.mean().item<double>(), 2e-3);
  // The wrong depth does not match.
  const at::Tensor wrong = WarpSource(right, depth * 2, k, StereoTransform(baseline_t, +1.0));
  EXPECT_GT((wrong - left).narrow(3, 10, w - 12).abs().mean().item<double>(), 0.02);
  // And the right image synthesized from the left one (left_from_right) matches the right image.
  const at::Tensor synthesized = WarpSource(left, depth, k, StereoTransform(baseline_t, -1.0));
  EXPECT_LT((synthesized - right).narrow(3, 2, w - 12).abs().mean().item<double>(), 2e-3);
}

TEST(Loss, EveryScaleAtItsOwnResolutionMatchesWithTheTrueDepth) {
  // A textured fronto-parallel plane at z = 8 m seen by the target, by the right camera (0.5 m to
  // the right) and by two cameras that moved along x and z: the sources are rendered in closed
  // form, so with the true depth each scale's error is resampling only, at the full resolution
  // and at each scale's own (area-averaged images, intrinsics scaled), and the wrong depth is not.
  const double f = 60, cx = 63.5, cy = 31.5, z = 8;
  const int64_t h = 64, w = 128;
  const auto texture = [](double x, double y, int c) {
    return 0.5 + 0.2 * std::sin(0.3 * x + 0.5 * c) * std::cos(0.2 * y) + 0.15 * std::sin(0.1 * x + 0.13 * y + c);
  };
  // The source camera at (tx, 0, tz) in the target's frame, same orientation.
  const auto render = [&](double tx, double tz) {
    at::Tensor t = at::zeros({1, 3, h, w}, at::kDouble);
    auto a = t.accessor<double, 4>();
    for (int c = 0; c < 3; ++c)
      for (int64_t v = 0; v < h; ++v)
        for (int64_t u = 0; u < w; ++u) {
          const double x = (u - cx) / f * (z - tz) + tx, y = (v - cy) / f * (z - tz);
          a[0][c][v][u] = texture(f * x / z + cx, f * y / z + cy, c);
        }
    return t;
  };
  const auto moved = [](double tx, double tz) {
    at::Tensor m = at::eye(4, at::kDouble).unsqueeze(0);
    m[0][0][3] = -tx, m[0][2][3] = -tz;
    return m;
  };
  LossBatch batch;
  batch.target = render(0, 0);
  batch.prev = render(-0.2, -0.6);
  batch.next = render(0.15, 0.8);
  batch.stereo = render(0.5, 0);
  batch.intrinsics = Intrinsics(f, cx, cy);
  batch.baseline = at::full({1}, 0.5, at::kDouble);
  SourceMotion motion;
  motion.prev_from_target = moved(-0.2, -0.6);
  motion.next_from_target = moved(0.15, 0.8);
  LossOptions options = LossOptions::Preset("baseline");
  options.automask = false;
  options.smoothness = 0;
  options.scales = 3;
  options.overexposed = 2;
  const auto reprojection = [&](double depth_factor, bool full_resolution) {
    DepthOutput depth;
    const double d = z * depth_factor;
    const double disparity = (1 / d - 1 / options.max_depth) / (1 / options.min_depth - 1 / options.max_depth);
    for (int s = 0; s < options.scales; ++s) {
      depth.disparity.push_back(at::full({1, 1, h >> s, w >> s}, disparity, at::kDouble));
    }
    options.full_resolution_scales = full_resolution;
    return ComputeLoss(options, batch, depth, motion).reprojection;
  };
  for (const bool full_resolution : {true, false}) {
    SCOPED_TRACE(full_resolution ? "full resolution" : "own resolution");
    const double right = reprojection(1.0, full_resolution), wrong = reprojection(1.5, full_resolution);
    EXPECT_LT(right, 2e-3);
    EXPECT_GT(wrong, 1e-2);
  }
  // With one scale both ways are the same computation.
  options.scales = 1;
  EXPECT_DOUBLE_EQ(reprojection(1.1, true), reprojection(1.1, false));
}

TEST(Loss, FusedWarpGivesTheValuesAndGradientsOfTheTensorOperations) {
  // Two targets, three sources each; motions large enough that some samples leave the image (border
  // clipping) and one point behind the source camera (the depth clamp).
  const int64_t b = 2, k = 3, h = 13, w = 19;
  const at::Tensor sources = Rand({k * b, 3, h, w}, 21).to(at::kFloat);
  const at::Tensor depth0 = (Rand({b, 1, h, w}, 22) * 6 + 0.5).to(at::kFloat);
  at::Tensor intrinsics = Intrinsics(15, 9.2, 6.1, b).to(at::kFloat);
  intrinsics[1][0][0] = 17;  // Per-sample intrinsics.
  const at::Tensor axis_angle = (Rand({k * b, 3}, 23) - 0.5) * 0.3;
  const at::Tensor translation = (Rand({k * b, 3}, 24) - 0.5) * 1.5;
  const at::Tensor transforms0 = PoseMatrix(axis_angle, translation).to(at::kFloat);
  const at::Tensor gain0 = (Rand({k * b}, 25) * 0.4 + 0.8).to(at::kFloat);
  const at::Tensor bias0 = (Rand({k * b}, 26) * 0.2 - 0.1).to(at::kFloat);
  const at::Tensor weights = Rand({k * b, 3, h, w}, 27).to(at::kFloat);
  struct Result {
    at::Tensor value, depth, transforms, gain, bias;
  };
  const auto run = [&](bool fused) {
    const at::Tensor depth = depth0.clone().requires_grad_(true), transforms = transforms0.clone().requires_grad_(true),
                     gain = gain0.clone().requires_grad_(true), bias = bias0.clone().requires_grad_(true);
    at::Tensor value;
    if (fused) {
      value = WarpSources(sources, depth, intrinsics, transforms, gain, bias);
    } else {
      value = WarpSource(sources, depth.repeat({k, 1, 1, 1}), intrinsics.repeat({k, 1, 1}), transforms) *
                  gain.view({-1, 1, 1, 1}) +
              bias.view({-1, 1, 1, 1});
    }
    (value * weights).sum().backward();
    return Result{value.detach(), depth.grad(), transforms.grad(), gain.grad(), bias.grad()};
  };
  const Result fused = run(true), plain = run(false);
  const auto relative = [](const at::Tensor& a, const at::Tensor& b) {
    return ((a - b).abs().max() / b.abs().max().clamp_min(1e-12)).item<double>();
  };
  EXPECT_LT((fused.value - plain.value).abs().max().item<double>(), 1e-5);
  EXPECT_LT(relative(fused.depth, plain.depth), 1e-4);
  EXPECT_LT(relative(fused.transforms.narrow(1, 0, 3), plain.transforms.narrow(1, 0, 3)), 1e-4);
  EXPECT_LT(relative(fused.gain, plain.gain), 1e-5);
  EXPECT_LT(relative(fused.bias, plain.bias), 1e-5);
  // The motions are large enough to matter: a good part of the samples leave the image.
  EXPECT_GT(plain.depth.abs().gt(0).to(at::kFloat).mean().item<double>(), 0.3);
}

TEST(Loss, PoseMatrixIsRodriguesAndInvertRigidInverts) {
  const at::Tensor aa = at::tensor({0.1, -0.2, 0.3}, at::kDouble).view({1, 3});
  const at::Tensor t = at::tensor({1.0, 2.0, -0.5}, at::kDouble).view({1, 3});
  const at::Tensor m = PoseMatrix(aa, t);
  const at::Tensor r = m[0].narrow(0, 0, 3).narrow(1, 0, 3);
  EXPECT_LT((r.matmul(r.t()) - at::eye(3, at::kDouble)).abs().max().item<double>(), 1e-12);
  EXPECT_NEAR(at::det(r).item<double>(), 1.0, 1e-12);
  // The rotation axis is fixed and the angle is |aa|.
  EXPECT_LT((r.matmul(aa[0]) - aa[0]).abs().max().item<double>(), 1e-12);
  EXPECT_NEAR(std::acos((at::trace(r).item<double>() - 1) / 2), std::sqrt(0.14), 1e-9);
  EXPECT_LT((InvertRigid(m).bmm(m) - at::eye(4, at::kDouble)).abs().max().item<double>(), 1e-12);
}

// ---------------------------------------------------------------- brightness, uncertainty

TEST(Loss, AffineBrightnessIsRecoveredWhenTheTargetIsAnAffineCopy) {
  const at::Tensor source = TextureImage(24, 32, 0).to(at::kFloat);
  const at::Tensor target = 0.8 * source + 0.1;
  at::Tensor a = at::ones({1}, at::kFloat).requires_grad_(true);
  at::Tensor b = at::zeros({1}, at::kFloat).requires_grad_(true);
  torch::optim::Adam adam({a, b}, torch::optim::AdamOptions(0.01));
  for (int i = 0; i < 600; ++i) {
    adam.zero_grad();
    const at::Tensor loss = PhotometricError(source * a + b, target, 0.85).mean();
    loss.backward();
    adam.step();
  }
  EXPECT_NEAR(a.item<double>(), 0.8, 0.01);
  EXPECT_NEAR(b.item<double>(), 0.1, 0.01);
}

TEST(Loss, UncertaintyLossGradientMatchesFiniteDifferences) {
  const at::Tensor error = Rand({1, 1, 3, 4}, 5) * 0.5;
  at::Tensor sigma = (Rand({1, 1, 3, 4}, 6) * 0.8 + 0.1).requires_grad_(true);
  const at::Tensor mask = (Rand({1, 1, 3, 4}, 7) > 0.3).to(at::kDouble);
  UncertaintyLoss(error, sigma, mask).backward();
  const at::Tensor grad = sigma.grad().clone();
  const double h = 1e-6;
  at::NoGradGuard no_grad;
  for (int64_t i = 0; i < 12; ++i) {
    at::Tensor plus = sigma.detach().clone(), minus = sigma.detach().clone();
    plus.view({-1})[i] += h;
    minus.view({-1})[i] -= h;
    const double numeric =
        (UncertaintyLoss(error, plus, mask).item<double>() - UncertaintyLoss(error, minus, mask).item<double>()) /
        (2 * h);
    EXPECT_NEAR(grad.view({-1})[i].item<double>(), numeric, 1e-6) << i;
  }
  // The minimum over sigma is at sigma = error: (1/sigma - error/sigma^2) = 0.
  const at::Tensor at_error = error.clamp_min(1e-3);
  EXPECT_LT(UncertaintyLoss(error, at_error).item<double>(), UncertaintyLoss(error, at_error * 1.1).item<double>());
  EXPECT_LT(UncertaintyLoss(error, at_error).item<double>(), UncertaintyLoss(error, at_error * 0.9).item<double>());
}


TEST(Loss, SecondOrderSmoothnessIsZeroOnPlanesAndMatchesADirectComputation) {
  const int64_t h = 6, w = 9;
  // A receding wall: inverse depth affine in the pixel coordinates.
  at::Tensor plane = at::zeros({1, 1, h, w}, at::kDouble);
  auto p = plane.accessor<double, 4>();
  for (int64_t y = 0; y < h; ++y)
    for (int64_t x = 0; x < w; ++x) p[0][0][y][x] = 0.2 + 0.03 * static_cast<double>(x) + 0.01 * static_cast<double>(y);
  const at::Tensor flat_image = at::full({1, 3, h, w}, 0.5, at::kDouble);
  EXPECT_NEAR(EdgeAwareSmoothness2(plane, flat_image).item<double>(), 0.0, 1e-12);
  EXPECT_GT(EdgeAwareSmoothness(plane, flat_image).item<double>(), 0.05);  // First order penalizes it.

  // Any disparity and image against the formula, pixel by pixel.
  const at::Tensor d = Rand({1, 1, h, w}, 21) + 0.1, image = Rand({1, 3, h, w}, 22);
  auto da = d.accessor<double, 4>();
  auto ia = image.accessor<double, 4>();
  const double mean = d.mean().item<double>();
  auto grad = [&](int64_t y0, int64_t x0, int64_t y1, int64_t x1) {
    double g = 0;
    for (int c = 0; c < 3; ++c) g += std::abs(ia[0][c][y0][x0] - ia[0][c][y1][x1]) / 3;
    return g;
  };
  double sx = 0, sy = 0;
  for (int64_t y = 0; y < h; ++y)
    for (int64_t x = 1; x + 1 < w; ++x) {
      const double dxx = std::abs(da[0][0][y][x - 1] - 2 * da[0][0][y][x] + da[0][0][y][x + 1]) / mean;
      sx += dxx * std::exp(-(grad(y, x - 1, y, x) + grad(y, x, y, x + 1)) / 2);
    }
  for (int64_t y = 1; y + 1 < h; ++y)
    for (int64_t x = 0; x < w; ++x) {
      const double dyy = std::abs(da[0][0][y - 1][x] - 2 * da[0][0][y][x] + da[0][0][y + 1][x]) / mean;
      sy += dyy * std::exp(-(grad(y - 1, x, y, x) + grad(y, x, y + 1, x)) / 2);
    }
  const double expected = sx / static_cast<double>(h * (w - 2)) + sy / static_cast<double>((h - 2) * w);
  EXPECT_NEAR(EdgeAwareSmoothness2(d, image).item<double>(), expected, 1e-6);
}


LossBatch RenderedBatch(const TrainingSet& set, int size) {
  std::vector<at::Tensor> target, prev, next, stereo, k, baseline;
  const auto tensor = [](const RgbImage& image) {
    return at::from_blob(const_cast<float*>(image.data()), {image.height(), image.width(), 3}, at::kFloat)
        .permute({2, 0, 1})
        .clone();
  };
  for (int i = 0; i < size; ++i) {
    const TrainingSample s = set.Load(set.train_items()[static_cast<size_t>(i)], std::nullopt);
    target.push_back(tensor(s.target)), prev.push_back(tensor(s.prev)), next.push_back(tensor(s.next));
    stereo.push_back(tensor(s.stereo));
    k.push_back(Intrinsics(s.intrinsics[0], s.intrinsics[2], s.intrinsics[3])[0].to(at::kFloat));
    k.back()[1][1] = s.intrinsics[1];
    baseline.push_back(at::full({1}, s.baseline, at::kFloat));
  }
  return LossBatch{at::stack(target), at::stack(prev), at::stack(next),
                   at::stack(stereo), at::stack(k),    at::cat(baseline)};
}

// PoseNet on the three pairs of a batch, as the trainer runs it.
SourceMotion Motion(PoseNet& pose, const LossBatch& batch) {
  return MotionFromPoseNet(pose->forward(batch.prev, batch.target), pose->forward(batch.target, batch.next),
                           pose->forward(batch.target, batch.stereo));
}

// A rendered batch of two samples of a 5-frame drive and freshly initialized (seeded) networks.
struct TinyBatchAndNets {
  explicit TinyBatchAndNets(uint64_t seed) : set(RenderDrive(dir, 5), TinyData()), batch(RenderedBatch(set, 2)) {
    at::manual_seed(seed);
    depth = DepthNet();
    pose = PoseNet();
  }
  testing::TempDir dir;
  TrainingSet set;
  LossBatch batch;
  DepthNet depth{nullptr};
  PoseNet pose{nullptr};
};

TEST(Loss, ARenderedDrivesTemporalWarpFitsBestWithTheTrueMotion) {
  // The temporal warp's geometry against the renderer's: frame t+1 warped into frame t with t's
  // exact depth and the true motion, its translation scaled by k. The error is lowest at k = 1
  // (a PoseNet trained through this warp learns the renderer's metric steps).
  testing::TempDir dir;
  const std::string drive = RenderDrive(dir, 10, 5);
  const std::unique_ptr<StereoDataset> data = OpenDataset(drive);
  const std::optional<SyntheticGroundTruth> gt = OpenSyntheticGroundTruth(*data);
  ASSERT_TRUE(gt.has_value());
  const PinholeCamera cam = data->Rig().left();
  at::Tensor k = Intrinsics(cam.fx(), cam.cx(), cam.cy()).to(at::kFloat);
  k[0][1][1] = cam.fy();
  const double scales[] = {0.8, 0.9, 1.0, 1.1, 1.25};
  std::vector<double> error(5, 0.0);
  for (size_t t = 2; t + 1 < 9; ++t) {
    const RgbImage target_rgb = data->ReadRgb(t, Side::kLeft), next_rgb = data->ReadRgb(t + 1, Side::kLeft);
    const at::Tensor target = ImagesToTensor({&target_rgb}, at::kCPU), next = ImagesToTensor({&next_rgb}, at::kCPU);
    const GreyImage depth_image = gt->ReadDepth(t, Side::kLeft);
    at::Tensor depth = at::from_blob(const_cast<float*>(depth_image.data()),
                                     {1, 1, depth_image.height(), depth_image.width()}, at::kFloat)
                           .clone();
    const at::Tensor valid = (depth > 0).to(at::kFloat);
    depth = at::where(depth > 0, depth, at::full_like(depth, 100.0f));
    const SE3 next_from_target = gt->poses()[t + 1].world_from_cam.inverse() * gt->poses()[t].world_from_cam;
    for (int i = 0; i < 5; ++i) {
      SE3 scaled = next_from_target;
      scaled.translation() *= scales[i];
      const Mat4 m = scaled.matrix();
      at::Tensor transform = at::zeros({1, 4, 4}, at::kFloat);
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) transform[0][r][c] = static_cast<float>(m(r, c));
      const at::Tensor warped = WarpSource(next, depth, k, transform);
      const at::Tensor e = PhotometricError(warped, target, 0.85) * valid;
      // Away from the borders, where the forward motion brings in what the next frame does not see.
      const int64_t h = e.size(2), w = e.size(3);
      error[i] += e.narrow(2, h / 8, h * 3 / 4).narrow(3, w / 8, w * 3 / 4).mean().item<double>();
    }
  }
  EXPECT_LT(error[2], error[1]) << error[1] << " " << error[2] << " " << error[3];
  EXPECT_LT(error[2], error[3]) << error[1] << " " << error[2] << " " << error[3];
  EXPECT_LT(error[2], error[0]);
  EXPECT_LT(error[2], error[4]);
}

TEST(Loss, TheFusedLossHasTheValueAndGradientsOfThePlainOne) {
  // The whole D3VO loss on a rendered batch through the networks: the hand-written kernels (fused
  // warp, fused SSIM) against the tensor operations, value and every parameter's gradient.
  TinyBatchAndNets t(3);
  const LossBatch& batch = t.batch;
  DepthNet& depth = t.depth;
  PoseNet& pose = t.pose;
  const auto run = [&](bool fused, double* total) {
    LossOptions options = LossOptions::Preset("full");
    options.fused_warp = options.shared_target_statistics = fused;
    depth->zero_grad();
    pose->zero_grad();
    const LossTerms terms = ComputeLoss(options, batch, depth->forward(batch.target), Motion(pose, batch));
    terms.total.backward();
    *total = terms.total.item<double>();
    std::vector<at::Tensor> grads;
    for (const auto& p : depth->parameters()) grads.push_back(p.grad().flatten().clone());
    for (const auto& p : pose->parameters()) grads.push_back(p.grad().flatten().clone());
    return at::cat(grads);
  };
  double fused_total = 0, plain_total = 0;
  const at::Tensor fused = run(true, &fused_total), plain = run(false, &plain_total);
  // Float rounding of a total made of cancelling terms, summed in other orders (the hand-written
  // kernels, and ATen's / oneDNN's paths, which depend on the CPU's vector width): measured 1.2e-4
  // of the total on an AVX-512 machine, under 7e-5 on others.
  EXPECT_NEAR(fused_total, plain_total, 2.5e-4 * std::abs(plain_total));
  const double relative = ((fused - plain).norm() / plain.norm()).item<double>();
  EXPECT_LT(relative, 1e-3);
  // PoseNet's gradient alone (the transforms' and a, b's backward), which is much smaller.
  const int64_t pose_size = [&] {
    int64_t n = 0;
    for (const auto& p : pose->parameters()) n += p.numel();
    return n;
  }();
  const at::Tensor fused_pose = fused.narrow(0, fused.numel() - pose_size, pose_size);
  const at::Tensor plain_pose = plain.narrow(0, plain.numel() - pose_size, pose_size);
  EXPECT_GT(plain_pose.norm().item<double>(), 0.0);
  EXPECT_LT(((fused_pose - plain_pose).norm() / plain_pose.norm()).item<double>(), 1e-3);
}

TEST(Loss, ThePerSourcePoseTermTrainsPoseNetAndLeavesTheDepthsGradientAlone) {
  // pose_loss "per_source": the minimum's warps use the motion detached and each temporal source's
  // own error (depth detached) trains PoseNet. The depth's gradient is then the one of "min", the
  // total is "min"'s plus the pose term, PoseNet's gradient differs; fused and plain paths agree.
  TinyBatchAndNets t(4);
  const LossBatch& batch = t.batch;
  DepthNet& depth = t.depth;
  PoseNet& pose = t.pose;
  const int64_t depth_size = [&] {
    int64_t n = 0;
    for (const auto& p : depth->parameters()) n += p.numel();
    return n;
  }();
  const auto run = [&](const std::string& pose_loss, bool fused, LossTerms* terms) {
    LossOptions options = LossOptions::Preset("full");
    options.pose_loss = *EnumFromName<PoseLoss>(pose_loss);
    options.fused_warp = options.shared_target_statistics = fused;
    depth->zero_grad();
    pose->zero_grad();
    *terms = ComputeLoss(options, batch, depth->forward(batch.target), Motion(pose, batch));
    terms->total.backward();
    std::vector<at::Tensor> grads;
    for (const auto& p : depth->parameters()) grads.push_back(p.grad().flatten().clone());
    for (const auto& p : pose->parameters()) grads.push_back(p.grad().flatten().clone());
    return at::cat(grads);
  };
  LossTerms min_terms, per_source, per_source_plain;
  const at::Tensor g_min = run("min", true, &min_terms);
  const at::Tensor g_per = run("per_source", true, &per_source);
  const at::Tensor g_plain = run("per_source", false, &per_source_plain);
  EXPECT_EQ(min_terms.pose, 0.0);
  EXPECT_GT(per_source.pose, 0.0);
  EXPECT_NEAR(per_source.total.item<double>(), min_terms.total.item<double>() + per_source.pose,
              1e-5 * std::abs(min_terms.total.item<double>()));
  EXPECT_NEAR(per_source.reprojection, min_terms.reprojection, 1e-7);
  const at::Tensor depth_min = g_min.narrow(0, 0, depth_size), depth_per = g_per.narrow(0, 0, depth_size);
  EXPECT_LT(((depth_per - depth_min).norm() / depth_min.norm()).item<double>(), 1e-5);
  const int64_t pose_size = g_min.numel() - depth_size;
  const at::Tensor pose_min = g_min.narrow(0, depth_size, pose_size), pose_per = g_per.narrow(0, depth_size, pose_size);
  EXPECT_GT(((pose_per - pose_min).norm() / pose_min.norm()).item<double>(), 0.05);
  // Float rounding, and the auto-mask's comparison flipping on a few pixels with it (measured 1.1e-4
  // of the term with the tests run in parallel).
  EXPECT_NEAR(per_source_plain.pose, per_source.pose, 1e-3 * per_source.pose);
  EXPECT_LT(((g_plain - g_per).norm() / g_per.norm()).item<double>(), 1e-3);
}

TEST(Loss, EachPresetChangesExactlyTheTermsItNames) {
  const Json baseline = OptionsToJson(LossOptions::Preset("baseline"));
  const std::map<std::string, std::set<std::string>> named = {
      {"ab", {"affine"}}, {"uncer", {"uncertainty"}}, {"full", {"affine", "uncertainty", "right_depth"}}};
  for (const auto& [preset, keys] : named) {
    const Json p = OptionsToJson(LossOptions::Preset(preset));
    for (const auto& [key, value] : baseline.items()) {
      EXPECT_EQ(p[key] != value, keys.count(key) > 0) << preset << ": " << key;
    }
  }
  EXPECT_THROW(LossOptions::Preset("mono"), ConfigError);
  // On a real batch: the terms that are off contribute nothing.
  TinyBatchAndNets t(2);
  const LossBatch& batch = t.batch;
  DepthNet& depth = t.depth;
  PoseNet& pose = t.pose;
  at::NoGradGuard no_grad;
  const DepthOutput d = depth->forward(batch.target);
  const SourceMotion m = Motion(pose, batch);
  const LossTerms base = ComputeLoss(LossOptions::Preset("baseline"), batch, d, m);
  EXPECT_EQ(base.ab, 0.0);
  EXPECT_EQ(base.right, 0.0);
  EXPECT_NEAR(base.photometric, base.reprojection, 1e-7);  // No uncertainty weighting.
  const LossTerms ab = ComputeLoss(LossOptions::Preset("ab"), batch, d, m);
  EXPECT_GT(ab.ab, 0.0);
  EXPECT_EQ(ab.right, 0.0);
  EXPECT_NE(ab.reprojection, base.reprojection);  // The sources are brightness-mapped.
  const LossTerms uncer = ComputeLoss(LossOptions::Preset("uncer"), batch, d, m);
  EXPECT_NEAR(uncer.reprojection, base.reprojection, 1e-7);
  EXPECT_NE(uncer.photometric, uncer.reprojection);
  EXPECT_EQ(uncer.ab, 0.0);
  const LossTerms full = ComputeLoss(LossOptions::Preset("full"), batch, d, m);
  EXPECT_GT(full.right, 0.0);
  EXPECT_GT(full.ab, 0.0);
  EXPECT_GT(base.smoothness, 0.0);
  LossOptions no_smooth = LossOptions::Preset("baseline");
  no_smooth.smoothness = 0;
  EXPECT_EQ(ComputeLoss(no_smooth, batch, d, m).smoothness, 0.0);
  // beta L_ab inside the scales' regularizer (the supplementary's L_total) against beside it: the
  // mean over the 4 scales of lambda / 2^s, lambda x 1.875 / 4.
  LossOptions total = LossOptions::Preset("ab"), inside = total;
  total.ab_placement = AbPlacement::kTotal;
  inside.ab_placement = AbPlacement::kRegularizer;
  const double ab_total = ComputeLoss(total, batch, d, m).ab, ab_inside = ComputeLoss(inside, batch, d, m).ab;
  double l_ab = 0;
  for (size_t k = 0; k < 3; ++k) l_ab += ((m.raw_a[k] - 1).pow(2) + m.raw_b[k].pow(2)).mean().item<double>();
  EXPECT_NEAR(ab_total, 1e-2 * l_ab, 1e-9 + 1e-6 * ab_total);
  EXPECT_NEAR(ab_inside, 1e-2 * inside.smoothness * 1.875 / 4 * l_ab, 1e-12 + 1e-6 * ab_inside);
}

TEST(Training, TwentyStepsOnATinyBatchLowerTheLoss) {
  TinyBatchAndNets t(3);
  const LossBatch& batch = t.batch;
  DepthNet& depth = t.depth;
  PoseNet& pose = t.pose;
  std::vector<at::Tensor> params = depth->parameters();
  for (const at::Tensor& p : pose->parameters()) params.push_back(p);
  torch::optim::Adam adam(params, torch::optim::AdamOptions(1e-3));
  const LossOptions options = LossOptions::Preset("full");
  std::vector<double> losses;
  for (int step = 0; step < 20; ++step) {
    const DepthOutput d = depth->forward(batch.target);
    const SourceMotion m = Motion(pose, batch);
    const LossTerms t = ComputeLoss(options, batch, d, m);
    adam.zero_grad();
    t.total.backward();
    adam.step();
    losses.push_back(t.total.item<double>());
    ASSERT_TRUE(std::isfinite(losses.back()));
  }
  const double first = (losses[0] + losses[1]) / 2, last = (losses[18] + losses[19]) / 2;
  EXPECT_LT(last, first - 0.05) << "loss " << first << " -> " << last;
}

}  // namespace
}  // namespace d3vo

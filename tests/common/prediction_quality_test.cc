// The measurements of what the VO's deep terms are fed, on constructed maps and poses with known
// answers.
#include "common/prediction_quality.h"

#include <gtest/gtest.h>

#include <cmath>

#include "common/dataset.h"
#include "common/error.h"
#include "tests/test_util.h"

namespace d3vo {
namespace {

// Each pixel's depth error grows with its sigma: the bins show it, the rank correlation is 1; the
// depth ranges and the surface flags split the pixels; out-of-range truth and masked pixels are not
// counted.
TEST(UncertaintyCalibration, BinsTheDepthErrorBySigmaAndSplitsByRangeAndSurface) {
  const int w = 40, h = 10;
  GreyImage truth(w, h), predicted(w, h), sigma(w, h), flags(w, h, 0.0f);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      truth.at(x, y) = y < 5 ? 5.0f : 30.0f;
      const double s = 0.001 * std::pow(1.25, x);  // 0.001 .. 6 over the columns: every bin.
      sigma.at(x, y) = static_cast<float>(s);
      predicted.at(x, y) = static_cast<float>(truth.at(x, y) * (1.0 + s));  // abs_rel = sigma.
      if (x % 4 == 0) flags.at(x, y) = kMirrorFlag;
    }
  }
  truth.at(0, 0) = 200.0f;  // Beyond max_depth.
  GreyImage mask(w, h, 1.0f);
  mask.at(1, 0) = 0.0f;
  UncertaintyCalibration c(1);
  c.Add(predicted, truth, sigma, flags, 1e-3, 80.0, 1.0, &mask);
  EXPECT_EQ(c.pixels(), w * h - 2);
  EXPECT_GT(c.RankCorrelation(), 0.99);  // (Not 1: the clamp at max_depth ties the largest errors.)
  const Json j = c.ToJson();
  ASSERT_EQ(j["bins"].size(), UncertaintyCalibration::Edges().size() + 1);
  double last = -1;
  for (const Json& b : j["bins"]) {
    const double rel = b["abs_rel"].get<double>();
    EXPECT_GT(rel, last);  // Grows from bin to bin.
    last = rel;
    // abs_rel is sigma here (clamping aside: the prediction stays under max_depth only below 1.67).
    if (b["mean_sigma"].get<double>() < 1.0) {
      EXPECT_NEAR(rel, b["mean_sigma"].get<double>(), 1e-5);
    }
  }
  ASSERT_EQ(j["by_depth_range"].size(), 2u);  // 0-10 m and 20-40 m.
  EXPECT_EQ(j["by_depth_range"][0]["range_m"][0], 0.0);
  EXPECT_EQ(j["by_depth_range"][1]["range_m"][0], 20.0);
  long mirror = 0, plain = 0;
  for (const Json& s : j["by_surface"]) {
    long n = 0;
    for (const Json& b : s["bins"]) n += b["pixels"].get<long>();
    if (s["surface"] == "mirror") mirror = n;
    if (s["surface"] == "plain") plain = n;
  }
  EXPECT_EQ(mirror, w / 4 * h - 1);         // Pixel (0, 0) is out of range.
  EXPECT_EQ(plain, w * h - w / 4 * h - 1);  // Pixel (1, 0) is masked.
  // A sigma that says nothing about the error: no rank correlation to speak of.
  UncertaintyCalibration unrelated(1);
  GreyImage shuffled(w, h);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) shuffled.at(x, y) = sigma.at((x * 17 + y * 7) % w, (y * 3) % h);
  }
  unrelated.Add(predicted, truth, shuffled, GreyImage(), 1e-3, 80.0);
  EXPECT_LT(std::abs(unrelated.RankCorrelation()), 0.3);
  EXPECT_THROW(c.Add(predicted, truth, GreyImage(3, 3), flags, 1e-3, 80.0), DataError);
}

TEST(PoseQuality, TranslationScaleRotationAndBrightnessErrors) {
  PoseQuality q;
  for (int i = 0; i < 10; ++i) {
    const SE3 truth(SO3::Exp(Vec3(0, 0.01 * i, 0)), Vec3(0.1 * i, 0, 1.0));
    SE3 predicted = truth;
    predicted.translation() *= 1.1;  // 10% too long.
    q.Add(predicted, truth, 1.05, 2.0, 1.0, 0.0);
  }
  const Json j = q.ToJson();
  EXPECT_EQ(j["pairs"], 10);
  EXPECT_NEAR(j["scale_ratio_median"].get<double>(), 1.1, 1e-9);
  EXPECT_NEAR(j["direction_error_median_deg"].get<double>(), 0.0, 1e-5);
  EXPECT_NEAR(j["rotation_rmse_deg"].get<double>(), 0.0, 1e-9);
  double sq = 0;
  for (int i = 0; i < 10; ++i) sq += 0.01 * (0.01 * i * i + 1.0);
  EXPECT_NEAR(j["translation_rmse_m"].get<double>(), std::sqrt(sq / 10), 1e-9);
  EXPECT_NEAR(j["a_rmse"].get<double>(), 0.05, 1e-12);
  EXPECT_NEAR(j["b_rmse"].get<double>(), 2.0, 1e-12);
  EXPECT_NEAR(j["a_rmse_identity"].get<double>(), 0.0, 1e-12);
  PoseQuality turned;
  turned.Add(SE3(SO3::Exp(Vec3(0, 0, 0.02)), Vec3(0, 0, 1)), SE3(SO3(), Vec3(0, 0, 1)), 1, 0, 1.2, 5);
  EXPECT_NEAR(turned.ToJson()["rotation_rmse_deg"].get<double>(), 0.02 * 180 / M_PI, 1e-9);
  EXPECT_NEAR(turned.ToJson()["a_rmse_identity"].get<double>(), 0.2, 1e-12);
  EXPECT_NEAR(turned.ToJson()["b_rmse_identity"].get<double>(), 5.0, 1e-12);
}

}  // namespace
}  // namespace d3vo

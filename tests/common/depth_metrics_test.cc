// The depth metrics on examples computed by hand.
#include "common/depth_metrics.h"

#include <gtest/gtest.h>

#include <cmath>

#include "tests/test_util.h"

namespace d3vo {
namespace {

GreyImage Row(std::vector<float> values) {
  GreyImage image(static_cast<int>(values.size()), 1);
  for (size_t i = 0; i < values.size(); ++i) image.at(static_cast<int>(i), 0) = values[i];
  return image;
}

TEST(DepthMetrics, AHandComputedExample) {
  // Valid truth: 2, 4, 10 (0 is "none", 100 is beyond the 80 m cap); predictions 1, 4, 12.
  const GreyImage truth = Row({2, 4, 10, 0, 100});
  const GreyImage predicted = Row({1, 4, 12, 5, 5});
  const DepthMetrics m = ComputeDepthMetrics(predicted, truth);
  EXPECT_EQ(m.pixels, 3);
  EXPECT_NEAR(m.abs_rel, (0.5 + 0 + 0.2) / 3, 1e-12);
  EXPECT_NEAR(m.sq_rel, (1.0 / 2 + 0 + 4.0 / 10) / 3, 1e-12);
  EXPECT_NEAR(m.rmse, std::sqrt((1.0 + 0 + 4.0) / 3), 1e-12);
  const double l0 = std::log(2.0), l2 = std::log(10.0) - std::log(12.0);
  EXPECT_NEAR(m.rmse_log, std::sqrt((l0 * l0 + l2 * l2) / 3), 1e-9);
  // max(gt/p, p/gt) = 2, 1, 1.2: below 1.25, 1.5625 and 1.953125 only the last two.
  EXPECT_NEAR(m.a1, 2.0 / 3, 1e-12);
  EXPECT_NEAR(m.a2, 2.0 / 3, 1e-12);
  EXPECT_NEAR(m.a3, 2.0 / 3, 1e-12);

  // A mask leaves pixel 0 out; a scale multiplies the prediction first.
  const GreyImage mask = Row({0, 1, 1, 1, 1});
  EXPECT_NEAR(ComputeDepthMetrics(predicted, truth, 1e-3, 80, 1.0, &mask).abs_rel, 0.1, 1e-12);
  const GreyImage doubled = Row({2, 8, 24, 10, 10});
  EXPECT_NEAR(ComputeDepthMetrics(doubled, truth, 1e-3, 80, 0.5).abs_rel, m.abs_rel, 1e-12);
  // Predictions are clamped to the depth range: 0 counts as 1e-3, 1000 as 80.
  const DepthMetrics clamped = ComputeDepthMetrics(Row({0, 1000}), Row({1, 40}));
  EXPECT_NEAR(clamped.abs_rel, ((1 - 1e-3) / 1 + (80.0 - 40) / 40) / 2, 1e-9);
  // No valid pixel; a size mismatch is an error.
  EXPECT_EQ(ComputeDepthMetrics(predicted, Row({0, 0, 0, 0, 0})).pixels, 0);
  EXPECT_THROW(ComputeDepthMetrics(Row({1, 2}), truth), DataError);
}

TEST(DepthMetrics, TheMeanIsPerImageAndMedianScalingUndoesAScale) {
  DepthMetrics a, b, empty;
  a.abs_rel = 0.1, a.rmse = 1, a.a1 = 1, a.pixels = 10;
  b.abs_rel = 0.3, b.rmse = 3, b.a1 = 0, b.pixels = 1000;  // Weighted per image, not per pixel.
  const DepthMetrics mean = MeanDepthMetrics({a, empty, b});
  EXPECT_NEAR(mean.abs_rel, 0.2, 1e-12);
  EXPECT_NEAR(mean.rmse, 2.0, 1e-12);
  EXPECT_NEAR(mean.a1, 0.5, 1e-12);
  EXPECT_EQ(mean.pixels, 1010);

  // A prediction that is the truth times 0.25: median scaling finds 4 and the errors vanish.
  GreyImage truth(40, 30), predicted(40, 30);
  for (int y = 0; y < 30; ++y) {
    for (int x = 0; x < 40; ++x) {
      truth.at(x, y) = (x + y) % 7 == 0 ? 0.0f : 2.0f + 0.5f * x + 0.25f * y;
      predicted.at(x, y) = 0.25f * truth.at(x, y) + ((x + y) % 7 == 0 ? 3.0f : 0.0f);
    }
  }
  const double scale = MedianScale(predicted, truth);
  EXPECT_NEAR(scale, 4.0, 1e-6);
  const DepthMetrics scaled = ComputeDepthMetrics(predicted, truth, 1e-3, 80, scale);
  EXPECT_LT(scaled.abs_rel, 1e-6);
  EXPECT_EQ(scaled.a1, 1.0);
  EXPECT_GT(ComputeDepthMetrics(predicted, truth).abs_rel, 0.74);  // Metric: 75% off.
  EXPECT_EQ(MedianScale(predicted, GreyImage(40, 30, 0.0f)), 0.0);
}

}  // namespace
}  // namespace d3vo

#include "common/depth_metrics.h"

#include <algorithm>
#include <cmath>

#include "common/error.h"

namespace d3vo {

Json DepthMetrics::ToJson() const {
  return Json{{"abs_rel", abs_rel}, {"sq_rel", sq_rel}, {"rmse", rmse}, {"rmse_log", rmse_log},
              {"a1", a1},           {"a2", a2},         {"a3", a3},     {"pixels", pixels}};
}

namespace {
void CheckSizes(const GreyImage& predicted, const GreyImage& truth, const GreyImage* mask) {
  D3VO_CHECK_AS(DataError, predicted.width() == truth.width() && predicted.height() == truth.height(),
                "predicted depth is " << predicted.width() << "x" << predicted.height() << ", ground truth "
                                      << truth.width() << "x" << truth.height());
  D3VO_CHECK_AS(DataError, !mask || (mask->width() == truth.width() && mask->height() == truth.height()),
                "the evaluation mask's size differs from the ground truth's");
}
bool Valid(float gt, double min_depth, double max_depth, const GreyImage* mask, size_t i) {
  return gt > min_depth && gt < max_depth && std::isfinite(gt) && (!mask || mask->data()[i] != 0);
}
}  // namespace

DepthMetrics ComputeDepthMetrics(const GreyImage& predicted, const GreyImage& truth, double min_depth, double max_depth,
                                 double scale, const GreyImage* mask) {
  CheckSizes(predicted, truth, mask);
  DepthMetrics m;
  const size_t n = static_cast<size_t>(truth.width()) * truth.height();
  double abs_rel = 0, sq_rel = 0, se = 0, sle = 0, a1 = 0, a2 = 0, a3 = 0;
  for (size_t i = 0; i < n; ++i) {
    const double gt = truth.data()[i];
    if (!Valid(truth.data()[i], min_depth, max_depth, mask, i)) continue;
    double p = predicted.data()[i] * scale;
    if (!std::isfinite(p)) p = max_depth;
    p = std::clamp(p, min_depth, max_depth);
    const double ratio = std::max(gt / p, p / gt);
    a1 += ratio < 1.25;
    a2 += ratio < 1.25 * 1.25;
    a3 += ratio < 1.25 * 1.25 * 1.25;
    abs_rel += std::abs(gt - p) / gt;
    sq_rel += (gt - p) * (gt - p) / gt;
    se += (gt - p) * (gt - p);
    sle += (std::log(gt) - std::log(p)) * (std::log(gt) - std::log(p));
    ++m.pixels;
  }
  if (m.pixels == 0) return m;
  const double k = static_cast<double>(m.pixels);
  m.abs_rel = abs_rel / k, m.sq_rel = sq_rel / k, m.rmse = std::sqrt(se / k), m.rmse_log = std::sqrt(sle / k);
  m.a1 = a1 / k, m.a2 = a2 / k, m.a3 = a3 / k;
  return m;
}

DepthMetrics MeanDepthMetrics(const std::vector<DepthMetrics>& per_image) {
  DepthMetrics mean;
  int images = 0;
  for (const DepthMetrics& m : per_image) {
    if (m.pixels == 0) continue;
    ++images;
    mean.abs_rel += m.abs_rel, mean.sq_rel += m.sq_rel, mean.rmse += m.rmse, mean.rmse_log += m.rmse_log;
    mean.a1 += m.a1, mean.a2 += m.a2, mean.a3 += m.a3, mean.pixels += m.pixels;
  }
  if (images == 0) return mean;
  const double k = images;
  mean.abs_rel /= k, mean.sq_rel /= k, mean.rmse /= k, mean.rmse_log /= k, mean.a1 /= k, mean.a2 /= k, mean.a3 /= k;
  return mean;
}

double MedianScale(const GreyImage& predicted, const GreyImage& truth, double min_depth, double max_depth,
                   const GreyImage* mask) {
  CheckSizes(predicted, truth, mask);
  std::vector<double> gt, pred;
  const size_t n = static_cast<size_t>(truth.width()) * truth.height();
  for (size_t i = 0; i < n; ++i) {
    if (!Valid(truth.data()[i], min_depth, max_depth, mask, i) || !(predicted.data()[i] > 0)) continue;
    gt.push_back(truth.data()[i]);
    pred.push_back(predicted.data()[i]);
  }
  if (gt.empty()) return 0;
  const auto median = [](std::vector<double>& v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  return median(gt) / median(pred);
}

}  // namespace d3vo

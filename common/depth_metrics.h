// The standard depth metrics of the monocular-depth literature (Eigen et al. 2014): abs_rel,
// sq_rel, rmse, rmse_log and the threshold accuracies delta < 1.25^k, over the pixels with valid
// ground truth, per image; and their mean over images.
#pragma once

#include <string>
#include <vector>

#include "common/config.h"
#include "common/image.h"

namespace d3vo {

struct DepthMetrics {
  double abs_rel = 0, sq_rel = 0, rmse = 0, rmse_log = 0, a1 = 0, a2 = 0, a3 = 0;
  long pixels = 0;  // Pixels compared.

  Json ToJson() const;
  static std::vector<std::string> Names() { return {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"}; }
};

// Metrics of one prediction against ground truth of the same size: pixels with min_depth < gt <
// max_depth (gt 0 = none) and `mask` non-zero when given; predictions clamped to [min_depth,
// max_depth] after multiplying by `scale`. Throws DataError on a size mismatch; no valid pixel
// gives pixels = 0.
DepthMetrics ComputeDepthMetrics(const GreyImage& predicted, const GreyImage& truth, double min_depth = 1e-3,
                                 double max_depth = 80.0, double scale = 1.0, const GreyImage* mask = nullptr);

// Mean of per-image metrics (images with pixels = 0 are left out; pixels is the total).
DepthMetrics MeanDepthMetrics(const std::vector<DepthMetrics>& per_image);

// median(truth) / median(prediction) over the valid pixels (monocular models' scale), 0 when none.
double MedianScale(const GreyImage& predicted, const GreyImage& truth, double min_depth = 1e-3, double max_depth = 80.0,
                   const GreyImage* mask = nullptr);

}  // namespace d3vo

// What the VO's deep terms are fed, measured against ground truth: how the predicted photometric
// uncertainty Sigma ranks the depth errors (the uncertainty weights trust it), and how close the
// predicted relative pose and affine brightness are to the truth (the pose prior and factors, the
// tracker's start). Accumulators over frames; `d3vo eval-depth` fills them on rendered data.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "common/config.h"
#include "common/image.h"
#include "common/lie.h"

namespace d3vo {

// Pixels binned by their predicted Sigma (fixed edges, log-spaced), per bin the mean depth error;
// the same per ground-truth depth range and per surface kind of a render (flags). A useful
// uncertainty has errors that grow from bin to bin; its Spearman rank correlation with the
// |log depth error| is the one-number summary (on a subsample of every `stride`-th pixel).
class UncertaintyCalibration {
 public:
  // The Sigma bin edges: [0, e0), [e0, e1), ..., [e_last, inf).
  static const std::vector<double>& Edges();
  // Depth ranges (metres, [low, high)) and surface kinds (name, flag bits; 0: none set) it splits by.
  static const std::vector<std::pair<double, double>>& Ranges();
  static const std::vector<std::pair<std::string, int>>& Surfaces();

  explicit UncertaintyCalibration(int stride = 7) : stride_(stride) {}
  // One image: pixels with min_depth < truth < max_depth and `mask` non-zero when given; the
  // prediction multiplied by `scale` and clamped to the range; `flags` (may be empty) the render's
  // surface flags. Throws DataError on a size mismatch.
  void Add(const GreyImage& predicted, const GreyImage& truth, const GreyImage& sigma, const GreyImage& flags,
           double min_depth, double max_depth, double scale = 1.0, const GreyImage* mask = nullptr);
  long pixels() const { return all_.pixels(); }
  // Spearman rank correlation of Sigma and |log(predicted / truth)| (0 when under 2 samples).
  double RankCorrelation() const;
  // {"bins": [...], "rank_correlation", "by_depth_range": [...], "by_surface": [...]}; each bin:
  // sigma range, pixels, mean sigma, abs_rel, mean |log error|.
  Json ToJson() const;
  // A few lines for a terminal: the overall bins of a record ToJson wrote.
  static std::string Table(const Json& record);

 private:
  struct Bins {
    std::vector<double> count, sigma, abs_rel, log_error;
    Bins();
    void Add(size_t bin, double sigma, double abs_rel, double log_error);
    long pixels() const;
    Json ToJson() const;
  };
  int stride_;
  long seen_ = 0;
  Bins all_;
  std::vector<Bins> by_range_, by_surface_;
  std::vector<std::pair<float, float>> samples_;  // (sigma, |log error|), every stride-th pixel.
};

// Predicted against true relative poses (second_from_first) and brightness (I_second = a I_first
// + b, grey levels [0, 255]) of frame pairs.
class PoseQuality {
 public:
  void Add(const SE3& predicted, const SE3& truth, double a, double b, double true_a, double true_b);
  size_t pairs() const { return translation_error_.size(); }
  // {"pairs", "translation_rmse_m", "true_translation_mean_m", "rotation_rmse_deg",
  //  "scale_ratio_median" (|t_pred| / |t_true| over pairs moving 1 cm or more), "direction_error_median_deg",
  //  "a_rmse", "b_rmse", "a_rmse_identity", "b_rmse_identity" (what a = 1, b = 0 would give)}.
  Json ToJson() const;

 private:
  std::vector<double> translation_error_, true_translation_, rotation_error_, scale_ratio_, direction_error_;
  double a_sq_ = 0, b_sq_ = 0, a_sq_identity_ = 0, b_sq_identity_ = 0;
};

}  // namespace d3vo

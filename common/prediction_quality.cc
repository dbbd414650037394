#include "common/prediction_quality.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <numeric>
#include <sstream>

#include "common/dataset.h"
#include "common/error.h"

namespace d3vo {

const std::vector<double>& UncertaintyCalibration::Edges() {
  static const std::vector<double> edges = {0.0025, 0.005, 0.01, 0.02, 0.04, 0.08, 0.16, 0.32};
  return edges;
}

const std::vector<std::pair<double, double>>& UncertaintyCalibration::Ranges() {
  static const std::vector<std::pair<double, double>> ranges = {{0, 10}, {10, 20}, {20, 40}, {40, 80}};
  return ranges;
}

const std::vector<std::pair<std::string, int>>& UncertaintyCalibration::Surfaces() {
  static const std::vector<std::pair<std::string, int>> surfaces = {{"plain", 0},
                                                                    {"mirror", kMirrorFlag},
                                                                    {"specular", kSpecularFlag},
                                                                    {"moving", kMovingFlag},
                                                                    {"clipped", kSaturatedFlag}};
  return surfaces;
}

UncertaintyCalibration::Bins::Bins()
    : count(Edges().size() + 1, 0.0),
      sigma(Edges().size() + 1, 0.0),
      abs_rel(Edges().size() + 1, 0.0),
      log_error(Edges().size() + 1, 0.0) {}

void UncertaintyCalibration::Bins::Add(size_t bin, double s, double rel, double log_error_value) {
  count[bin] += 1, sigma[bin] += s, abs_rel[bin] += rel, log_error[bin] += log_error_value;
}

long UncertaintyCalibration::Bins::pixels() const {
  return static_cast<long>(std::accumulate(count.begin(), count.end(), 0.0));
}

Json UncertaintyCalibration::Bins::ToJson() const {
  Json bins = Json::array();
  const std::vector<double>& e = Edges();
  for (size_t k = 0; k < count.size(); ++k) {
    if (count[k] == 0) continue;
    bins.push_back({{"sigma_from", k == 0 ? 0.0 : e[k - 1]},
                    {"sigma_to", k < e.size() ? Json(e[k]) : Json("inf")},
                    {"pixels", static_cast<long>(count[k])},
                    {"mean_sigma", sigma[k] / count[k]},
                    {"abs_rel", abs_rel[k] / count[k]},
                    {"mean_abs_log_error", log_error[k] / count[k]}});
  }
  return bins;
}

void UncertaintyCalibration::Add(const GreyImage& predicted, const GreyImage& truth, const GreyImage& sigma,
                                 const GreyImage& flags, double min_depth, double max_depth, double scale,
                                 const GreyImage* mask) {
  const int w = truth.width(), h = truth.height();
  D3VO_CHECK_AS(
      DataError, predicted.width() == w && predicted.height() == h && sigma.width() == w && sigma.height() == h,
      "uncertainty calibration: prediction " << predicted.width() << "x" << predicted.height() << ", sigma "
                                             << sigma.width() << "x" << sigma.height() << ", truth " << w << "x" << h);
  const bool with_flags = flags.width() == w && flags.height() == h;
  if (by_range_.empty()) by_range_.resize(Ranges().size()), by_surface_.resize(Surfaces().size());
  const std::vector<double>& edges = Edges();
  for (int i = 0; i < w * h; ++i) {
    const double t = truth.data()[i];
    if (!(t > min_depth && t < max_depth) || (mask != nullptr && mask->data()[i] == 0)) continue;
    const double s = sigma.data()[i];
    if (!std::isfinite(s)) continue;
    const double p = std::clamp(predicted.data()[i] * scale, min_depth, max_depth);
    const double rel = std::abs(p - t) / t, log_error = std::abs(std::log(p / t));
    const size_t bin = static_cast<size_t>(std::upper_bound(edges.begin(), edges.end(), s) - edges.begin());
    all_.Add(bin, s, rel, log_error);
    for (size_t r = 0; r < Ranges().size(); ++r) {
      if (t >= Ranges()[r].first && t < Ranges()[r].second) by_range_[r].Add(bin, s, rel, log_error);
    }
    if (with_flags) {
      const int v = static_cast<int>(flags.data()[i]);
      for (size_t k = 0; k < Surfaces().size(); ++k) {
        const int bits = Surfaces()[k].second;
        if (bits == 0 ? v == 0 : (v & bits) != 0) by_surface_[k].Add(bin, s, rel, log_error);
      }
    }
    if (seen_++ % stride_ == 0) samples_.emplace_back(static_cast<float>(s), static_cast<float>(log_error));
  }
}

namespace {
// Ranks 0..n-1 with ties given their mean rank.
std::vector<double> Ranks(const std::vector<float>& v) {
  std::vector<size_t> order(v.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return v[a] < v[b]; });
  std::vector<double> ranks(v.size());
  for (size_t i = 0; i < order.size();) {
    size_t j = i;
    while (j + 1 < order.size() && v[order[j + 1]] == v[order[i]]) ++j;
    for (size_t k = i; k <= j; ++k) ranks[order[k]] = 0.5 * static_cast<double>(i + j);
    i = j + 1;
  }
  return ranks;
}
}  // namespace

double UncertaintyCalibration::RankCorrelation() const {
  const size_t n = samples_.size();
  if (n < 2) return 0.0;
  std::vector<float> a(n), b(n);
  for (size_t i = 0; i < n; ++i) a[i] = samples_[i].first, b[i] = samples_[i].second;
  const std::vector<double> ra = Ranks(a), rb = Ranks(b);
  const double mean = 0.5 * static_cast<double>(n - 1);
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < n; ++i) {
    sab += (ra[i] - mean) * (rb[i] - mean), saa += (ra[i] - mean) * (ra[i] - mean);
    sbb += (rb[i] - mean) * (rb[i] - mean);
  }
  return saa > 0 && sbb > 0 ? sab / std::sqrt(saa * sbb) : 0.0;
}

Json UncertaintyCalibration::ToJson() const {
  Json out{{"pixels", pixels()}, {"rank_correlation", RankCorrelation()}, {"bins", all_.ToJson()}};
  Json ranges = Json::array();
  for (size_t r = 0; r < by_range_.size(); ++r) {
    if (by_range_[r].pixels() == 0) continue;
    ranges.push_back({{"range_m", {Ranges()[r].first, Ranges()[r].second}}, {"bins", by_range_[r].ToJson()}});
  }
  out["by_depth_range"] = ranges;
  Json surfaces = Json::array();
  for (size_t k = 0; k < by_surface_.size(); ++k) {
    if (by_surface_[k].pixels() == 0) continue;
    surfaces.push_back({{"surface", Surfaces()[k].first}, {"bins", by_surface_[k].ToJson()}});
  }
  if (!surfaces.empty()) out["by_surface"] = surfaces;
  return out;
}

std::string UncertaintyCalibration::Table(const Json& record) {
  std::ostringstream out;
  out << std::fixed;
  const long pixels = record["pixels"].get<long>();
  for (const Json& b : record["bins"]) {
    out << "    sigma " << std::setprecision(4) << b["sigma_from"].get<double>() << "-";
    if (b["sigma_to"].is_string()) {
      out << "inf   ";
    } else {
      out << b["sigma_to"].get<double>();
    }
    out << ": abs_rel " << b["abs_rel"].get<double>() << "  (" << std::setprecision(1)
        << 100.0 * b["pixels"].get<double>() / std::max<long>(pixels, 1) << "% of the pixels)\n";
  }
  return out.str();
}

void PoseQuality::Add(const SE3& predicted, const SE3& truth, double a, double b, double true_a, double true_b) {
  const Vec3 tp = predicted.translation(), tt = truth.translation();
  translation_error_.push_back((tp - tt).norm());
  true_translation_.push_back(tt.norm());
  rotation_error_.push_back(RotationAngle(predicted.rotation() * truth.rotation().inverse()) * 180.0 / M_PI);
  if (tt.norm() >= 0.01) {
    scale_ratio_.push_back(tp.norm() / tt.norm());
    const double c = tp.norm() > 0 ? std::clamp(tp.dot(tt) / (tp.norm() * tt.norm()), -1.0, 1.0) : -1.0;
    direction_error_.push_back(std::acos(c) * 180.0 / M_PI);
  }
  a_sq_ += (a - true_a) * (a - true_a), b_sq_ += (b - true_b) * (b - true_b);
  a_sq_identity_ += (1 - true_a) * (1 - true_a), b_sq_identity_ += true_b * true_b;
}

namespace {
double Rms(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x * x;
  return v.empty() ? 0.0 : std::sqrt(s / static_cast<double>(v.size()));
}
double Mean(const std::vector<double>& v) {
  return v.empty() ? 0.0 : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}
double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}
}  // namespace

Json PoseQuality::ToJson() const {
  const double n = std::max<double>(1.0, static_cast<double>(pairs()));
  return Json{{"pairs", pairs()},
              {"translation_rmse_m", Rms(translation_error_)},
              {"true_translation_mean_m", Mean(true_translation_)},
              {"rotation_rmse_deg", Rms(rotation_error_)},
              {"scale_ratio_median", Median(scale_ratio_)},
              {"scale_ratio_mean", Mean(scale_ratio_)},
              {"direction_error_median_deg", Median(direction_error_)},
              {"a_rmse", std::sqrt(a_sq_ / n)},
              {"b_rmse", std::sqrt(b_sq_ / n)},
              {"a_rmse_identity", std::sqrt(a_sq_identity_ / n)},
              {"b_rmse_identity", std::sqrt(b_sq_identity_ / n)}};
}

}  // namespace d3vo

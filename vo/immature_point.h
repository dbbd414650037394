// Immature points: candidate pixels of a keyframe whose inverse depth is known only as an
// interval (from the depth predictor's estimate and its uncertainty). Each frame tracked against
// the host narrows the interval by a search along the epipolar segment the interval spans (DSO's
// trace: a discrete search at 1-pixel steps, then Gauss-Newton along the line), or marks the point
// an outlier when nothing on the segment matches its pattern (occlusions, moving objects). A
// trace whose error bound is not clearly shorter than the segment leaves the interval as it is
// (DSO's bad condition), so an interval never grows past what was searched. Points leave this
// state when the next keyframe activates them into the bundle adjustment (CanActivate: every point
// not dropped or an outlier, or, as DSO, only the well-traced ones).
#pragma once

#include <array>
#include <limits>
#include <string>

#include "common/lie.h"
#include "vo/frame.h"
#include "vo/photometric.h"

namespace d3vo {

struct ImmatureOptions {
  bool trace = true;               // Refine along the epipolar line on every tracked frame.
  double initial_interval = 0.25;  // Half-width of the first inverse-depth interval, relative.
  double min_search = 1.5;         // Segments shorter than this (pixels) are not searched.
  double max_search = 0.027;       // Longest search, x (width + height) pixels (around the estimate).
  double huber = 9.0;              // Huber threshold of the match energy: vo.photometric's.
  double outlier_rms = 15.0;       // Best match RMS above this (grey levels): an outlier trace.
  double min_quality = 2.0;        // Second-best / best energy below this: ambiguous, interval kept.
  // DSO's bad condition: a trace is kept only when min_improvement x its error bound along the line
  // (pixels; small when the pattern's gradient is along it) is shorter than the segment searched.
  double min_improvement = 2.0;
  double max_pixel_error = 10.0;  // The error bound is capped here (a gradient almost normal to the line).
  // Activation (CanActivate): the last trace good, skipped, of bad condition or out of bounds, its
  // interval shorter than this (pixels), and its match unambiguous (quality >= min_quality).
  double max_activation_interval = 8.0;
  // false (the default): every candidate not dropped or an outlier is activated, with the
  // predictor's inverse depth where no trace narrowed it. DSO's rule (true) needs a trace because
  // its candidates have no depth before one; with a predictor's depth it cost accuracy here (lighter
  // oracle, fresh seed-21 drives: room ATE 111 mm against 99, dso-mode road t_rel 4.27% against 3.81%;
  // full-mode road 0.50% against 0.55%).
  bool activate_only_traced = false;
  int gauss_newton_iterations = 3;
  int max_outlier_traces = 2;  // Consecutive outlier traces that drop the point.

  template <class V>
  void VisitFields(V& v) {
    v("trace", trace);
    v("initial_interval", initial_interval);
    v("min_search", min_search);
    v("max_search", max_search);
    v("outlier_rms", outlier_rms);
    v("min_quality", min_quality);
    v("min_improvement", min_improvement);
    v("max_pixel_error", max_pixel_error);
    v("max_activation_interval", max_activation_interval);
    v("activate_only_traced", activate_only_traced);
    v("gauss_newton_iterations", gauss_newton_iterations);
    v("max_outlier_traces", max_outlier_traces);
  }
  void Check(const std::string& prefix) const;
};

enum class TraceStatus {
  kUntraced,      // Not traced yet.
  kGood,          // Matched; the interval was narrowed.
  kSkipped,       // The segment is shorter than min_search: the interval is already tight.
  kBadCondition,  // The error bound along the line is not clearly shorter than the segment: no gain.
  kAmbiguous,     // Another position on the segment matches almost as well.
  kOutOfBounds,   // The segment (or the pattern) leaves the target image, or lies behind it.
  kOutlier,       // No position matches.
};
const char* TraceStatusName(TraceStatus status);

struct ImmaturePoint {
  Vec2 uv = Vec2::Zero();                     // Level-0 pixel in the host (integer coordinates).
  double idepth_prior = 0.0;                  // The predictor's inverse depth.
  double idepth_min = 0.0, idepth_max = 0.0;  // Current interval.
  std::array<float, kPatternSize> host_intensity;
  std::array<Vec2f, kPatternSize> host_gradient;
  TraceStatus status = TraceStatus::kUntraced;
  int good_traces = 0;
  int outlier_traces = 0;  // Consecutive.
  bool dropped = false;    // Too many outlier traces: never activated.
  // Second-best / best match energy of the last search (infinite before one), and the pixel length
  // of the interval the last trace left (the segment, or 2 x the error bound after a good match;
  // 0 out of bounds; infinite before a trace).
  double quality = std::numeric_limits<double>::infinity();
  double last_interval_pixels = std::numeric_limits<double>::infinity();

  // The best estimate: the interval's centre once a trace narrowed it, the predictor's otherwise.
  double idepth() const { return good_traces > 0 ? 0.5 * (idepth_min + idepth_max) : idepth_prior; }
  // The predictor's estimate (relative standard deviation `prior_sigma`) and the traced interval
  // (taken as +-2 standard deviations) fused by their inverse variances.
  double FusedIdepth(double prior_sigma) const;
};

// Whether the point may enter the bundle adjustment (DSO's rule): not dropped, its last trace good,
// skipped, of bad condition or out of bounds, with an interval shorter than max_activation_interval
// pixels and an unambiguous match. With activate_only_traced false: anything but dropped or outlier.
bool CanActivate(const ImmaturePoint& point, const ImmatureOptions& options);

// A candidate at level-0 pixel uv of `host` with the predictor's inverse depth; false when the
// pattern leaves the image.
bool MakeImmaturePoint(const Frame& host, const Vec2& uv, double idepth_prior, const ImmatureOptions& options,
                       ImmaturePoint* point);

// Searches the epipolar segment of the point's interval in `target` (level 0), with
// target_from_host and the brightness of the target relative to the host; updates the point.
TraceStatus TraceImmaturePoint(const PinholeCamera& camera, const GradientImage& target, const SE3& target_from_host,
                               const AffineBrightness& affine, const ImmatureOptions& options, ImmaturePoint* point);

}  // namespace d3vo

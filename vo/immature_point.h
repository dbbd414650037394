// Immature points: candidate pixels of a keyframe whose inverse depth is known only as an
// interval (from the depth predictor's estimate and its uncertainty). Each frame tracked against
// the host narrows the interval by a search along the epipolar segment the interval spans (DSO's
// trace: a discrete search at 1-pixel steps, then Gauss-Newton along the line), or marks the point
// an outlier when nothing on the segment matches its pattern (occlusions, moving objects).
// Points leave this state when the next keyframe activates them into the bundle adjustment.
#pragma once

#include <array>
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
  double huber = 9.0;              // Huber threshold of the match energy, grey levels.
  double outlier_rms = 15.0;       // Best match RMS above this (grey levels): an outlier trace.
  double min_quality = 2.0;        // Second-best / best energy below this: ambiguous, interval kept.
  double max_pixel_error = 10.0;   // Gradient almost normal to the line (error bound above this): skipped.
  int gauss_newton_iterations = 3;
  int max_outlier_traces = 2;  // Consecutive outlier traces that drop the point.

  template <class V>
  void VisitFields(V& v) {
    v("trace", trace);
    v("initial_interval", initial_interval);
    v("min_search", min_search);
    v("max_search", max_search);
    v("huber", huber);
    v("outlier_rms", outlier_rms);
    v("min_quality", min_quality);
    v("max_pixel_error", max_pixel_error);
    v("gauss_newton_iterations", gauss_newton_iterations);
    v("max_outlier_traces", max_outlier_traces);
  }
  void Check(const std::string& prefix) const;
};

enum class TraceStatus {
  kUntraced,      // Not traced yet.
  kGood,          // Matched; the interval was narrowed.
  kSkipped,       // The segment is shorter than min_search: the interval is already tight.
  kBadCondition,  // The image gradient is (nearly) normal to the epipolar line.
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

  // The best estimate: the interval's centre once a trace narrowed it, the predictor's otherwise.
  double idepth() const { return good_traces > 0 ? 0.5 * (idepth_min + idepth_max) : idepth_prior; }
  // The predictor's estimate (relative standard deviation `prior_sigma`) and the traced interval
  // (taken as +-2 standard deviations) fused by their inverse variances.
  double FusedIdepth(double prior_sigma) const;
};

// A candidate at level-0 pixel uv of `host` with the predictor's inverse depth; false when the
// pattern leaves the image.
bool MakeImmaturePoint(const Frame& host, const Vec2& uv, double idepth_prior, const ImmatureOptions& options,
                       ImmaturePoint* point);

// Searches the epipolar segment of the point's interval in `target` (level 0), with
// target_from_host and the brightness of the target relative to the host; updates the point.
TraceStatus TraceImmaturePoint(const PinholeCamera& camera, const GradientImage& target, const SE3& target_from_host,
                               const AffineBrightness& affine, const ImmatureOptions& options, ImmaturePoint* point);

}  // namespace d3vo

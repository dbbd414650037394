#include "vo/immature_point.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "common/config.h"

namespace d3vo {

void ImmatureOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "initial_interval", initial_interval, 1e-4, 10.0);
  CheckRange(prefix, "min_search", min_search, 0.0, 1000.0);
  CheckRange(prefix, "max_search", max_search, 1e-3, 1.0);
  CheckRange(prefix, "outlier_rms", outlier_rms, 0.1, 255.0);
  CheckRange(prefix, "min_quality", min_quality, 1.0, 1000.0);
  CheckRange(prefix, "min_improvement", min_improvement, 0.0, 100.0);
  CheckRange(prefix, "max_pixel_error", max_pixel_error, 0.5, 1000.0);
  CheckRange(prefix, "max_activation_interval", max_activation_interval, 0.0, 1e6);
  CheckRange(prefix, "gauss_newton_iterations", gauss_newton_iterations, 0, 100);
  CheckRange(prefix, "max_outlier_traces", max_outlier_traces, 1, 1000);
}

const char* TraceStatusName(TraceStatus status) {
  switch (status) {
    case TraceStatus::kUntraced:
      return "untraced";
    case TraceStatus::kGood:
      return "good";
    case TraceStatus::kSkipped:
      return "skipped";
    case TraceStatus::kBadCondition:
      return "bad_condition";
    case TraceStatus::kAmbiguous:
      return "ambiguous";
    case TraceStatus::kOutOfBounds:
      return "out_of_bounds";
    case TraceStatus::kOutlier:
      return "outlier";
  }
  return "?";
}

double ImmaturePoint::FusedIdepth(double prior_sigma) const {
  if (good_traces == 0) return idepth_prior;
  const double sigma_trace = std::max(0.25 * (idepth_max - idepth_min), 1e-12);
  const double sigma_prior = std::max(prior_sigma * idepth_prior, 1e-12);
  const double w_trace = 1.0 / (sigma_trace * sigma_trace), w_prior = 1.0 / (sigma_prior * sigma_prior);
  return (w_trace * idepth() + w_prior * idepth_prior) / (w_trace + w_prior);
}

bool CanActivate(const ImmaturePoint& p, const ImmatureOptions& options) {
  if (p.dropped || p.status == TraceStatus::kOutlier) return false;
  if (!options.activate_only_traced) return true;
  const bool status_ok = p.status == TraceStatus::kGood || p.status == TraceStatus::kSkipped ||
                         p.status == TraceStatus::kBadCondition || p.status == TraceStatus::kOutOfBounds;
  return status_ok && p.last_interval_pixels < options.max_activation_interval && p.quality >= options.min_quality;
}

bool MakeImmaturePoint(const Frame& host, const Vec2& uv, double idepth_prior, const ImmatureOptions& options,
                       ImmaturePoint* point) {
  if (!(idepth_prior > 0) || !std::isfinite(idepth_prior)) return false;
  ImmaturePoint p;
  p.uv = uv;
  p.idepth_prior = idepth_prior;
  p.idepth_min = std::max(1e-5, idepth_prior * (1.0 - options.initial_interval));
  p.idepth_max = idepth_prior * (1.0 + options.initial_interval);
  for (int j = 0; j < kPatternSize; ++j) {
    Vec3f s;
    if (!SampleIntensityAndGradient(host.level(0), uv.x() + kPattern[j][0], uv.y() + kPattern[j][1], &s)) return false;
    p.host_intensity[j] = s[0];
    p.host_gradient[j] = Vec2f(s[1], s[2]);
  }
  *point = p;
  return true;
}

// One function on purpose (about 130 lines): its stages (the interval projected into the target,
// the short-segment check, DSO's error bound, the search, the sub-pixel refinement, the new
// interval) share the segment's geometry and the pattern energy along it; each stage is marked.
TraceStatus TraceImmaturePoint(const PinholeCamera& camera, const GradientImage& target, const SE3& target_from_host,
                               const AffineBrightness& affine, const ImmatureOptions& options, ImmaturePoint* point) {
  ImmaturePoint& p = *point;
  const auto finish = [&](TraceStatus s, double interval_pixels) {
    p.last_interval_pixels = interval_pixels;
    return p.status = s;
  };
  // Pixels of the point at inverse depth d: K (R K^-1 [u; 1] + d t), dehomogenized.
  const Mat3 k = camera.K();
  const Mat3 krki = k * target_from_host.rotation().matrix() * k.inverse();
  const Vec3 kt = k * target_from_host.translation();
  const Vec3 pr = krki * Vec3(p.uv.x(), p.uv.y(), 1.0);
  const auto project = [&](double d, Vec2* uv) {
    const Vec3 y = pr + d * kt;
    if (!(y.z() > 1e-9)) return false;
    *uv = y.head<2>() / y.z();
    return true;
  };
  Vec2 far, near;
  if (!project(p.idepth_min, &far) || !project(p.idepth_max, &near)) return finish(TraceStatus::kOutOfBounds, 0);
  const double border = kPatternRadius + 2.0;
  const auto inside = [&](const Vec2& q) {
    return q.x() >= border && q.y() >= border && q.x() <= target.width() - 1.0 - border &&
           q.y() <= target.height() - 1.0 - border;
  };
  const Vec2 segment = near - far;
  const double length = segment.norm();
  const Vec2 dir = length > 0 ? Vec2(segment / length) : Vec2(1, 0);
  // Pattern offsets as they appear in the target (the rotation's effect on the image plane).
  const Mat2 plane = krki.topLeftCorner<2, 2>();
  std::array<Vec2, kPatternSize> offsets;
  for (int j = 0; j < kPatternSize; ++j) offsets[j] = plane * Vec2(kPattern[j][0], kPattern[j][1]);
  const double scale = affine.scale > 0 ? affine.scale : std::exp(affine.a);
  const double inf = std::numeric_limits<double>::infinity();
  const auto energy = [&](const Vec2& q, double* h, double* g) {
    if (!inside(q)) return inf;
    double e = 0;
    for (int j = 0; j < kPatternSize; ++j) {
      Vec3f s;
      if (!SampleIntensityAndGradient(target, q.x() + offsets[j].x(), q.y() + offsets[j].y(), &s)) return inf;
      const double r = s[0] - (scale * p.host_intensity[j] + affine.b);
      e += HuberCost(r, options.huber);
      if (h) {
        const double w = HuberWeight(r, options.huber);
        const double jac = dir.x() * s[1] + dir.y() * s[2];
        *h += w * jac * jac;
        *g += w * jac * r;
      }
    }
    return e;
  };

  const auto outlier = [&](double e) {
    if (std::sqrt(2.0 * e / kPatternSize) <= options.outlier_rms) return false;
    if (++p.outlier_traces >= options.max_outlier_traces) p.dropped = true;
    return true;
  };
  // A short segment is not searched, but a point that no longer matches there is an outlier.
  if (length < options.min_search) {
    const double e = energy(0.5 * (far + near), nullptr, nullptr);
    if (e == inf) return finish(TraceStatus::kOutOfBounds, 0);
    if (outlier(e)) return finish(TraceStatus::kOutlier, length);
    p.outlier_traces = 0;
    return finish(TraceStatus::kSkipped, length);
  }

  // DSO's error bound along the line: small when the pattern's gradient is along the line.
  double along = 0, across = 0;
  for (int j = 0; j < kPatternSize; ++j) {
    const Vec2 g = p.host_gradient[j].cast<double>();
    along += std::pow(g.dot(dir), 2);
    across += std::pow(g.x() * dir.y() - g.y() * dir.x(), 2);
  }
  double pixel_error = along > 0 ? 0.2 + 0.2 * (along + across) / along : inf;
  // No gain from this trace: the interval it would leave is not clearly shorter than the segment.
  if (options.min_improvement * pixel_error > length) return finish(TraceStatus::kBadCondition, length);
  pixel_error = std::min(pixel_error, options.max_pixel_error);

  // The searched part of the segment: all of it, or max_search pixels around the estimate.
  double s0 = 0, s1 = length;
  const double max_length = options.max_search * (target.width() + target.height());
  if (length > max_length) {
    Vec2 centre;
    double c = 0.5 * length;
    if (project(p.idepth(), &centre)) c = std::clamp((centre - far).dot(dir), 0.0, length);
    s0 = std::clamp(c - 0.5 * max_length, 0.0, length - max_length);
    s1 = s0 + max_length;
  }
  const int steps = static_cast<int>(std::floor(s1 - s0)) + 1;
  std::vector<double> energies(static_cast<size_t>(steps));
  int best = -1;
  for (int i = 0; i < steps; ++i) {
    energies[i] = energy(far + (s0 + i) * dir, nullptr, nullptr);
    if (energies[i] < inf && (best < 0 || energies[i] < energies[best])) best = i;
  }
  if (best < 0) return finish(TraceStatus::kOutOfBounds, 0);
  double second = inf;
  for (int i = 0; i < steps; ++i) {
    if (std::abs(i - best) > 2) second = std::min(second, energies[i]);
  }
  // Sub-pixel refinement along the line.
  double s = s0 + best, e_best = energies[best];
  for (int it = 0; it < options.gauss_newton_iterations; ++it) {
    double h = 0, g = 0;
    energy(far + s * dir, &h, &g);
    if (!(h > 0)) break;
    const double step = std::clamp(-g / h, -0.5, 0.5);
    const double e = energy(far + (s + step) * dir, nullptr, nullptr);
    if (!(e < e_best)) break;
    s += step, e_best = e;
    if (std::abs(step) < 1e-3) break;
  }
  if (outlier(e_best)) return finish(TraceStatus::kOutlier, length);
  p.outlier_traces = 0;
  p.quality = second < inf ? second / std::max(e_best, 1e-9) : inf;
  if (p.quality < options.min_quality) return finish(TraceStatus::kAmbiguous, length);
  // The interval of pixel positions s +- pixel_error, back to inverse depth along the line.
  const bool use_x = std::abs(dir.x()) > std::abs(dir.y());
  const auto idepth_at = [&](double along_line) {
    const Vec2 q = far + along_line * dir;
    return use_x ? (pr.x() - q.x() * pr.z()) / (q.x() * kt.z() - kt.x())
                 : (pr.y() - q.y() * pr.z()) / (q.y() * kt.z() - kt.y());
  };
  double d0 = idepth_at(s - pixel_error), d1 = idepth_at(s + pixel_error);
  if (d0 > d1) std::swap(d0, d1);
  if (!std::isfinite(d0) || !std::isfinite(d1) || !(d1 > 0)) return finish(TraceStatus::kBadCondition, length);
  // Never past what was searched: the segment is the old interval.
  p.idepth_min = std::max({d0, p.idepth_min, 1e-5});
  p.idepth_max = std::min(d1, p.idepth_max);
  if (!(p.idepth_max > p.idepth_min)) return finish(TraceStatus::kBadCondition, length);
  ++p.good_traces;
  return finish(TraceStatus::kGood, 2 * pixel_error);
}

}  // namespace d3vo

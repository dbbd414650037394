#include "vo/coarse_tracker.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <map>

#include "common/config.h"
#include "common/error.h"

namespace d3vo {

void TrackerOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "levels", levels, 0, 12);
  CheckOption(!max_iterations.empty(), prefix, "max_iterations", "[]", "one count per level (finest first)");
  for (int n : max_iterations) CheckOption(n >= 0, prefix, "max_iterations", Json(n).dump(), "non-negative counts");
  CheckOption(!coarse_pattern_pixels.empty(), prefix, "coarse_pattern_pixels", "[]",
              "one count per level above the finest (8, 5 or 1)");
  for (int n : coarse_pattern_pixels) {
    CheckOption(n == 8 || n == 5 || n == 1, prefix, "coarse_pattern_pixels", Json(n).dump(), "8, 5 or 1");
  }
  CheckRange(prefix, "min_relative_decrease", min_relative_decrease, 0.0, 1.0);
  CheckRange(prefix, "min_step", min_step, 0.0, 1.0);
  CheckRange(prefix, "outlier_threshold", outlier_threshold, huber, 1000.0);
  CheckRange(prefix, "lambda", lambda, 0.0, 1e6);
  CheckRange(prefix, "affine_prior", affine_prior, 0.0, 1e12);
  CheckRange(prefix, "pose_prior_weight", pose_prior_weight, 0.0, 1e6);
  CheckRange(prefix, "max_rmse", max_rmse, 0.0, 255.0);
  CheckRange(prefix, "min_inlier_ratio", min_inlier_ratio, 0.0, 1.0);
  CheckRange(prefix, "min_residuals", min_residuals, 0, 1 << 30);
  CheckRange(prefix, "fallback_levels", fallback_levels, 0, 12);
  CheckRange(prefix, "rotation_search_degrees", rotation_search_degrees, 0.0, 45.0);
  CheckRange(prefix, "rotation_search_step_degrees", rotation_search_step_degrees, 0.05, 45.0);
  CheckRange(prefix, "rotation_search_candidates", rotation_search_candidates, 0, 100);
}

const char* StartKindName(StartKind kind) {
  switch (kind) {
    case StartKind::kGiven: return "given";
    case StartKind::kFineLevels: return "fine levels";
    case StartKind::kRotationSearch: return "rotation search";
  }
  return "?";
}

PoseErrorCalibration::PoseErrorCalibration(int window, int min_samples, double max_sigmas)
    : window_(std::max(1, window)), min_samples_(std::max(1, min_samples)), max_sigmas_(max_sigmas) {}

void PoseErrorCalibration::Add(const Vec6& error) {
  if (!error.allFinite()) return;
  Vec6 e = error;
  if (ready() && max_sigmas_ > 0) {
    for (int k = 0; k < 6; ++k) {
      const double limit = max_sigmas_ * std::sqrt(variance_(k));
      e(k) = std::clamp(e(k), -limit, limit);
    }
  }
  ++samples_;
  const double alpha = 1.0 / std::min(samples_, window_);
  variance_ += alpha * (e.cwiseAbs2() - variance_);
}

Mat6 PoseErrorCalibration::Information(const Mat6& stated) const {
  if (!ready()) return stated;
  return variance_.cwiseMax(1e-12).cwiseInverse().asDiagonal();
}

Vec6 PoseErrorCalibration::ImageOnlyError(const SE3& x, const SE3& mu, const Mat6& total, const Mat6& photometric) {
  const Vec6 offset = (x * mu.inverse()).Log();
  const Eigen::LDLT<Mat6> photo(photometric);
  if (photo.info() != Eigen::Success || !(photometric.diagonal().minCoeff() > 0)) return offset;
  return photo.solve(total * offset);
}

TrackPrior ComposePosePrior(const SE3& last_from_ref, const Mat6& last_information, const SE3& cur_from_last,
                            const Mat6& predicted_information) {
  // cur = Exp(e2) P Exp(e1) L = Exp(e2) Exp(Ad(P) e1) P L: to first order e = e2 + Ad(P) e1.
  const Eigen::SelfAdjointEigenSolver<Mat6> last(last_information);
  Mat6 last_covariance = Mat6::Zero();
  for (int k = 0; k < 6; ++k) {
    const double lambda = last.eigenvalues()(k);
    if (lambda > 1e-12) last_covariance += last.eigenvectors().col(k) * last.eigenvectors().col(k).transpose() / lambda;
  }
  const Mat6 adjoint = cur_from_last.Adjoint();
  const Mat6 covariance = predicted_information.inverse() + adjoint * last_covariance * adjoint.transpose();
  TrackPrior prior;
  prior.cur_from_ref = cur_from_last * last_from_ref;
  prior.information = covariance.inverse();
  prior.information = 0.5 * (prior.information + prior.information.transpose()).eval();
  return prior;
}

double WeakestDirectionSigma(const Mat6& information, double depth) {
  Vec6 scale;
  scale << 1, 1, 1, Vec3::Constant(1.0 / std::max(depth, 1e-6));
  const Mat6 scaled = scale.asDiagonal() * information * scale.asDiagonal();
  const double smallest = Eigen::SelfAdjointEigenSolver<Mat6>(scaled, Eigen::EigenvaluesOnly).eigenvalues()(0);
  return smallest > 0 ? 1.0 / std::sqrt(smallest) : std::numeric_limits<double>::infinity();
}

CoarseTracker::CoarseTracker(const TrackerOptions& options) : options_(options) { options_.Check("tracker"); }

std::map<std::pair<int, int>, CoarseTracker::ReferenceCell> CoarseTracker::MergeIntoCells(
    const std::vector<TrackPoint>& points, double scale) {
  std::map<std::pair<int, int>, ReferenceCell> cells;
  for (const TrackPoint& p : points) {
    if (!(p.idepth > 0) || !std::isfinite(p.idepth)) continue;
    const Vec2 uv = (p.uv + Vec2(0.5, 0.5)) * scale - Vec2(0.5, 0.5);
    const std::pair<int, int> key(static_cast<int>(std::lround(uv.x())), static_cast<int>(std::lround(uv.y())));
    ReferenceCell& cell = cells[key];
    cell.uv += uv;
    cell.idepth += p.idepth;
    cell.count += 1;
    if (p.uncertainty >= 0) cell.sigma += p.uncertainty, cell.with_sigma += 1;
  }
  return cells;
}

std::vector<int> CoarseTracker::LevelPattern(int l) const {
  std::vector<int> pattern;
  const int wanted =
      l == 0 ? kPatternSize
             : options_.coarse_pattern_pixels[std::min<size_t>(l - 1, options_.coarse_pattern_pixels.size() - 1)];
  for (int k = 0; k < kPatternSize; ++k) {
    const int dx = kPattern[k][0], dy = kPattern[k][1];
    const bool centre = dx == 0 && dy == 0, cross = std::abs(dx) + std::abs(dy) == 2 && (dx == 0 || dy == 0);
    if (wanted == kPatternSize || centre || (wanted == 5 && cross)) pattern.push_back(k);
  }
  return pattern;
}

void CoarseTracker::SetReference(std::shared_ptr<const Frame> reference, const std::vector<TrackPoint>& points) {
  D3VO_CHECK(reference != nullptr, "no reference frame");
  reference_ = std::move(reference);
  const int levels =
      options_.levels > 0 ? std::min(options_.levels, reference_->num_levels()) : reference_->num_levels();
  arrays_.assign(levels, {});
  std::vector<double> depths;
  for (const TrackPoint& p : points) {
    if (p.idepth > 0 && std::isfinite(p.idepth)) depths.push_back(1.0 / p.idepth);
  }
  if (!depths.empty()) {
    std::nth_element(depths.begin(), depths.begin() + depths.size() / 2, depths.end());
    median_depth_ = depths[depths.size() / 2];
  }
  for (int l = 0; l < levels; ++l) {
    const PinholeCamera& cam = reference_->camera(l);
    const GradientImage& image = reference_->level(l);
    const double scale = 1.0 / static_cast<double>(1 << l);
    const std::map<std::pair<int, int>, ReferenceCell> cells = MergeIntoCells(points, scale);
    const std::vector<int> pattern = LevelPattern(l);
    LevelArrays& a = arrays_[l];
    const auto add = [&](double x, double y, double idepth, bool deep_weight, double deep) {
      Vec3f sample;
      if (!SampleIntensityAndGradient(image, x, y, &sample)) return;
      // The ray scaled to z = 1 (and the inverse depth with it): Y = R ray + d t keeps its direction.
      const Vec3 ray = cam.Ray(Vec2(x, y));
      a.ray_x.push_back(static_cast<float>(ray.x() / ray.z()));
      a.ray_y.push_back(static_cast<float>(ray.y() / ray.z()));
      a.idepth.push_back(static_cast<float>(idepth / ray.z()));
      a.host_intensity.push_back(sample[0]);
      const double gradient =
          options_.gradient_weight > 0 ? GradientWeight(sample[1], sample[2], options_.gradient_weight) : 1.0;
      a.weight.push_back(static_cast<float>(
          !deep_weight ? gradient : options_.uncertainty_with_gradient_weight ? deep * gradient : deep));
    };
    if (l == 0 || !options_.merge_coarse_pixels) {
      for (const auto& [key, cell] : cells) {
        const int n = cell.count;
        const Vec2 uv = cell.uv / n;
        const bool deep_weight = options_.uncertainty_alpha > 0 && cell.with_sigma > 0;
        const double deep =
            deep_weight ? UncertaintyWeight(cell.sigma / cell.with_sigma, options_.uncertainty_alpha) : 0;
        for (const int k : pattern) {
          add(uv.x() + kPattern[k][0], uv.y() + kPattern[k][1], cell.idepth / n, deep_weight, deep);
        }
      }
      continue;
    }
    // Coarser levels: the patterns of neighbouring cells overlap (at the coarsest, each pixel
    // would be counted several times over): each pixel the patterns cover is sampled once, with
    // the mean inverse depth (and uncertainty) of the cells whose pattern covers it.
    // A dense grid of the level (column-major, so that the pixels come out in the cells' order,
    // x then y); pixels outside the image cannot be sampled and are left out.
    const int w = image.width(), h = image.height();
    struct Covered {
      double idepth = 0.0, sigma = 0.0;
      int count = 0, with_sigma = 0;
    };
    std::vector<Covered> grid(static_cast<size_t>(w) * h);
    std::vector<int> covered;
    for (const auto& [key, cell] : cells) {
      for (const int k : pattern) {
        const int x = key.first + kPattern[k][0], y = key.second + kPattern[k][1];
        if (x < 0 || y < 0 || x >= w || y >= h) continue;
        Covered& px = grid[static_cast<size_t>(x) * h + y];
        if (px.count == 0) covered.push_back(x * h + y);
        px.idepth += cell.idepth / cell.count;
        px.count += 1;
        if (cell.with_sigma > 0) px.sigma += cell.sigma / cell.with_sigma, px.with_sigma += 1;
      }
    }
    std::sort(covered.begin(), covered.end());
    for (const int index : covered) {
      const Covered& px = grid[static_cast<size_t>(index)];
      const bool deep_weight = options_.uncertainty_alpha > 0 && px.with_sigma > 0;
      const double deep = deep_weight ? UncertaintyWeight(px.sigma / px.with_sigma, options_.uncertainty_alpha) : 0;
      add(index / h, index % h, px.idepth / px.count, deep_weight, deep);
    }
  }
}

namespace {

// Four residuals at a time in SSE registers (GCC / Clang vector extensions; casts between these
// types reinterpret the bits, comparisons give all-ones lanes).
using F4 = float __attribute__((vector_size(16)));
using I4 = int32_t __attribute__((vector_size(16)));
using D2 = double __attribute__((vector_size(16)));

inline F4 Load4(const float* p) {
  F4 v;
  std::memcpy(&v, p, sizeof(v));
  return v;
}
inline F4 Where(I4 mask, F4 yes, F4 no) { return (F4)(((I4)yes & mask) | ((I4)no & ~mask)); }
inline D2 Where(I4 mask, int lane, D2 yes, D2 no) {  // Lanes `lane`, `lane` + 1 of a float mask.
  const int64_t m0 = mask[lane], m1 = mask[lane + 1];
  using L2 = int64_t __attribute__((vector_size(16)));
  const L2 m = {m0, m1};
  return (D2)(((L2)yes & m) | ((L2)no & ~m));
}
inline D2 Low(F4 v) { return D2{v[0], v[1]}; }
inline D2 High(F4 v) { return D2{v[2], v[3]}; }
inline D2 Abs(D2 v) { return D2{std::abs(v[0]), std::abs(v[1])}; }

}  // namespace

// One function on purpose (about 150 lines): the tracker's inner loop, four residuals per step in
// SSE lanes, with the normal matrix accumulated in registers; split, the lanes would go through memory.
CoarseTracker::LevelSystem CoarseTracker::Linearize(const Frame& frame, int level, const SE3& cur_from_ref,
                                                    const AffineBrightness& affine, bool with_system) const {
  LevelSystem s;
  const PinholeCamera& cam = frame.camera(level);
  const GradientImage& image = frame.level(level);
  const LevelArrays& a = arrays_[level];
  // Single precision for the geometry and the normal matrix (pixel positions to 1e-4 px; the
  // matrix's lane sums flushed into double every 512 residuals); the gradient, which cancels near
  // the optimum, and the costs in double.
  const Eigen::Matrix3f rm = cur_from_ref.rotation().matrix().cast<float>();
  const Eigen::Vector3f tv = cur_from_ref.translation().cast<float>();
  const F4 r00 = F4{} + rm(0, 0), r01 = F4{} + rm(0, 1), r02 = F4{} + rm(0, 2);
  const F4 r10 = F4{} + rm(1, 0), r11 = F4{} + rm(1, 1), r12 = F4{} + rm(1, 2);
  const F4 r20 = F4{} + rm(2, 0), r21 = F4{} + rm(2, 1), r22 = F4{} + rm(2, 2);
  const F4 t0 = F4{} + tv(0), t1 = F4{} + tv(1), t2 = F4{} + tv(2);
  const float fx = static_cast<float>(cam.fx()), fy = static_cast<float>(cam.fy());
  const float cx = static_cast<float>(cam.cx()), cy = static_cast<float>(cam.cy());
  const float max_u = static_cast<float>(image.width() - 3), max_v = static_cast<float>(image.height() - 3);
  const float scale = static_cast<float>(std::exp(affine.a)), offset = static_cast<float>(affine.b);
  const float outlier = static_cast<float>(options_.outlier_threshold);
  const double huber = options_.huber;
  const double outlier_cost = HuberCost(options_.outlier_threshold, huber);
  const bool affine_on = options_.estimate_affine;
  const int stride = 3 * image.width();
  const size_t n = a.ray_x.size();
  // Where Y = R ray + d t (the target point scaled by d) lands, and which lanes can be sampled.
  const auto project = [&](const float* rx_p, const float* ry_p, const float* d_p, I4 lanes, F4* y0, F4* y1, F4* y2,
                           F4* inv_z, F4* u, F4* v) {
    const F4 rx = Load4(rx_p), ry = Load4(ry_p), d = Load4(d_p);
    *y0 = r00 * rx + r01 * ry + r02 + d * t0;
    *y1 = r10 * rx + r11 * ry + r12 + d * t1;
    *y2 = r20 * rx + r21 * ry + r22 + d * t2;
    const I4 in_front = *y2 > 1e-9f;
    *inv_z = 1.0f / Where(in_front, *y2, F4{} + 1.0f);
    *u = fx * *y0 * *inv_z + cx, *v = fy * *y1 * *inv_z + cy;
    return lanes & in_front & (*u >= 2.0f) & (*v >= 2.0f) & (*u <= max_u) & (*v <= max_v);
  };
  // The last partial group of four, padded (its extra lanes masked off).
  float tail[5][4] = {};
  const size_t full = n & ~size_t{3};
  for (size_t k = full; k < n; ++k) {
    tail[0][k - full] = a.ray_x[k], tail[1][k - full] = a.ray_y[k], tail[2][k - full] = a.idepth[k];
    tail[3][k - full] = a.host_intensity[k], tail[4][k - full] = a.weight[k];
  }
  const auto column = [&](int which, const std::vector<float>& v, size_t i) {
    return i < full ? v.data() + i : tail[which];
  };
  // The image rows a group's bilinear lookups read are requested a few groups ahead where the
  // image is larger than the cache.
  const bool prefetch = static_cast<size_t>(image.width()) * image.height() * 12 > (size_t{1} << 19);
  constexpr size_t kAhead = 16;
  F4 h[36] = {};  // Upper triangle, column by column.
  double h_sum[36] = {};
  D2 g[8][2] = {}, cost = {}, squared = {};
  int blocks = 0;
  const auto flush = [&]() {
    for (int k = 0; k < 36; ++k) {
      h_sum[k] += static_cast<double>(h[k][0] + h[k][1] + h[k][2] + h[k][3]);
      h[k] = F4{};
    }
    blocks = 0;
  };
  for (size_t i = 0; i < n; i += 4) {
    if (prefetch && i + kAhead + 4 <= full) {
      const size_t k = i + kAhead;
      F4 y0, y1, y2, inv_z, u, v;
      const I4 ok = project(&a.ray_x[k], &a.ray_y[k], &a.idepth[k], I4{} - 1, &y0, &y1, &y2, &inv_z, &u, &v);
      for (int l = 0; l < 4; ++l) {
        if (!ok[l]) continue;
        const float* row = image.row(static_cast<int>(v[l])) + 3 * static_cast<int>(u[l]);
        __builtin_prefetch(row);
        __builtin_prefetch(row + stride);
      }
    }
    const I4 lanes = i < full ? I4{} - 1 : I4{0, 1, 2, 3} < static_cast<int32_t>(n - full);
    F4 y0, y1, y2, inv_z, u, v;
    const I4 ok = project(column(0, a.ray_x, i), column(1, a.ray_y, i), column(2, a.idepth, i), lanes, &y0, &y1, &y2,
                          &inv_z, &u, &v);
    if (!(ok[0] | ok[1] | ok[2] | ok[3])) continue;
    // Bilinear intensity and gradient (vo/frame.h's SampleIntensityAndGradient, lane by lane).
    F4 intensity = {}, gx = {}, gy = {};
    for (int l = 0; l < 4; ++l) {
      if (!ok[l]) continue;
      const int ix = static_cast<int>(u[l]), iy = static_cast<int>(v[l]);
      const float tx = u[l] - static_cast<float>(ix), ty = v[l] - static_cast<float>(iy);
      const float* p0 = image.row(iy) + 3 * ix;
      const float* p1 = p0 + stride;
      float out[3];
      for (int c = 0; c < 3; ++c) {
        const float top = p0[c] + tx * (p0[3 + c] - p0[c]);
        const float bottom = p1[c] + tx * (p1[3 + c] - p1[c]);
        out[c] = top + ty * (bottom - top);
      }
      intensity[l] = out[0], gx[l] = out[1], gy[l] = out[2];
    }
    const F4 host = Load4(column(3, a.host_intensity, i)), weight = Load4(column(4, a.weight, i));
    const F4 res = intensity - (scale * host + offset);
    const F4 abs_r = Where(res < 0.0f, -res, res);
    const I4 inlier = ok & (abs_r <= outlier);
    for (int l = 0; l < 4; ++l) s.residuals -= ok[l], s.inliers -= inlier[l];
    // Costs in double: Huber inside, the capped outlier cost outside.
    for (int half = 0; half < 2; ++half) {
      const D2 r = half == 0 ? Low(res) : High(res);
      const D2 w = half == 0 ? Low(weight) : High(weight);
      const D2 ar = Abs(r);
      const D2 inside = 0.5 * r * r, outside = huber * (ar - 0.5 * huber);
      const D2 huber_cost = D2{ar[0] <= huber ? inside[0] : outside[0], ar[1] <= huber ? inside[1] : outside[1]};
      const D2 lane_cost = w * Where(inlier, 2 * half, huber_cost, D2{} + outlier_cost);
      cost += Where(ok, 2 * half, lane_cost, D2{});
      squared += Where(inlier, 2 * half, r * r, D2{});
    }
    if (!with_system) continue;
    // dr/dY = grad I dp/dY; J = [d dr/dY, Y x dr/dY, dr/da, dr/db] (vo/photometric.h).
    const F4 d = Load4(column(2, a.idepth, i));
    const F4 dx = gx * fx * inv_z, dy = gy * fy * inv_z;
    const F4 dz = -(dx * y0 + dy * y1) * inv_z;
    const F4 j[8] = {d * dx,
                     d * dy,
                     d * dz,
                     y1 * dz - y2 * dy,
                     y2 * dx - y0 * dz,
                     y0 * dy - y1 * dx,
                     affine_on ? -scale * host : F4{},
                     affine_on ? F4{} - 1.0f : F4{}};
    // Huber weight, and nothing for the lanes that are not inliers.
    const F4 hw = Where(abs_r <= static_cast<float>(huber), F4{} + 1.0f,
                        F4{static_cast<float>(huber / abs_r[0]), static_cast<float>(huber / abs_r[1]),
                           static_cast<float>(huber / abs_r[2]), static_cast<float>(huber / abs_r[3])});
    const F4 w = Where(inlier, weight * hw, F4{});
    for (int c = 0, k = 0; c < 8; ++c) {
      const F4 wc = w * j[c];
      for (int r = 0; r <= c; ++r, ++k) h[k] += wc * j[r];
    }
    const D2 wr[2] = {Low(w) * Low(res), High(w) * High(res)};
    for (int c = 0; c < 8; ++c) g[c][0] += wr[0] * Low(j[c]), g[c][1] += wr[1] * High(j[c]);
    if (++blocks == 128) flush();
  }
  s.cost = cost[0] + cost[1];
  s.squared_sum = squared[0] + squared[1];
  if (with_system) {
    flush();
    for (int c = 0, k = 0; c < 8; ++c) {
      for (int r = 0; r <= c; ++r, ++k) s.h(r, c) = s.h(c, r) = h_sum[k];
      s.g(c) = g[c][0][0] + g[c][0][1] + g[c][1][0] + g[c][1][1];
    }
  }
  return s;
}

Mat6 CoarseTracker::PoseInformation(const Eigen::Matrix<double, 8, 8>& h) const {
  Mat6 info = h.topLeftCorner<6, 6>();
  if (options_.estimate_affine) {
    const Eigen::Matrix2d haa = h.bottomRightCorner<2, 2>();
    if (std::abs(haa.determinant()) > 1e-12) info -= h.topRightCorner<6, 2>() * haa.inverse() * h.bottomLeftCorner<2, 6>();
  }
  return Mat6(info / (options_.residual_sigma * options_.residual_sigma));
}

void CoarseTracker::FinestLevel(const Frame& frame, const LevelSystem& current, const SE3& cur_from_ref,
                                const AffineBrightness& affine, bool with_pose_prior, TrackResult* result) const {
  result->residuals = current.residuals;
  result->inlier_ratio = current.residuals > 0 ? static_cast<double>(current.inliers) / current.residuals : 0.0;
  result->information = PoseInformation(current.h);
  LevelSystem photometric = current;
  if (with_pose_prior) photometric = Linearize(frame, 0, cur_from_ref, affine, true);
  result->photometric_information = PoseInformation(photometric.h);
  result->weakest_sigma = WeakestDirectionSigma(result->photometric_information, median_depth_);
}

void CoarseTracker::Classify(TrackResult* r) const {
  TrackResult& result = *r;
  const SE3& cur_from_ref = result.cur_from_ref;
  const AffineBrightness& affine = result.affine;
  const double translation = cur_from_ref.translation().norm();
  if (!std::isfinite(result.rmse) || !std::isfinite(translation) || !std::isfinite(affine.a)) {
    result.status = TrackResult::Status::kDiverged;
    result.reason = "non-finite estimate";
  } else if (result.residuals < options_.min_residuals) {
    result.status = TrackResult::Status::kLost;
    result.reason = "only " + std::to_string(result.residuals) + " usable residuals";
  } else if (result.inlier_ratio < options_.min_inlier_ratio) {
    result.status = TrackResult::Status::kLost;
    result.reason = "inlier ratio " + std::to_string(result.inlier_ratio);
  } else if (result.rmse > options_.max_rmse) {
    result.status = TrackResult::Status::kLost;
    result.reason = "RMSE " + std::to_string(result.rmse) + " above " + std::to_string(options_.max_rmse);
  } else {
    result.status = TrackResult::Status::kOk;
  }
}

TrackResult CoarseTracker::Align(const Frame& frame, SE3 cur_from_ref, AffineBrightness affine, int levels,
                                 int coarsest, const TrackPrior* pose_prior) const {
  TrackResult result;
  const AffineBrightness prior = affine;
  // The pose prior in the tracker's units (grey levels^2): x residual_sigma^2.
  const double pose_prior_weight =
      pose_prior == nullptr ? 0.0 : pose_prior->weight >= 0 ? pose_prior->weight : options_.pose_prior_weight;
  const bool with_pose_prior = pose_prior_weight > 0;
  const double pose_prior_scale = pose_prior_weight * options_.residual_sigma * options_.residual_sigma;
  const SE3 prior_ref_from_cur = with_pose_prior ? pose_prior->cur_from_ref.inverse() : SE3();
  const auto add_pose_prior = [&](LevelSystem* s, const SE3& at) {
    if (!with_pose_prior) return;
    // e(delta) = Log(Exp(delta) at mean^-1) ~ e0 + J_l(e0)^-1 delta.
    const Vec6 e0 = (at * prior_ref_from_cur).Log();
    const Mat6 j = SE3::LeftJacobian(e0).inverse();
    const Mat6 lambda = pose_prior_scale * pose_prior->information;
    s->h.topLeftCorner<6, 6>() += j.transpose() * lambda * j;
    s->g.head<6>() += j.transpose() * lambda * e0;
    s->cost += 0.5 * e0.dot(lambda * e0);
  };
  result.level_rmse.assign(levels, 0.0);
  for (int level = std::min(coarsest, levels - 1); level >= 0; --level) {
    const int max_iterations =
        options_.max_iterations[std::min<size_t>(static_cast<size_t>(level), options_.max_iterations.size() - 1)];
    double lambda = options_.lambda;
    LevelSystem current = Linearize(frame, level, cur_from_ref, affine, true);
    const auto add_prior = [&](LevelSystem* s, const AffineBrightness& at) {
      if (options_.affine_prior <= 0 || !options_.estimate_affine) return;
      s->h(6, 6) += options_.affine_prior, s->h(7, 7) += options_.affine_prior;
      s->g(6) += options_.affine_prior * (at.a - prior.a), s->g(7) += options_.affine_prior * (at.b - prior.b);
      s->cost +=
          0.5 * options_.affine_prior * ((at.a - prior.a) * (at.a - prior.a) + (at.b - prior.b) * (at.b - prior.b));
    };
    add_prior(&current, affine);
    add_pose_prior(&current, cur_from_ref);
    for (int it = 0; it < max_iterations && current.residuals > 8; ++it) {
      Eigen::Matrix<double, 8, 8> h = current.h;
      for (int k = 0; k < 8; ++k) h(k, k) *= 1.0 + lambda;
      if (!options_.estimate_affine) h(6, 6) = h(7, 7) = 1.0;
      const Eigen::Matrix<double, 8, 1> step = -h.ldlt().solve(current.g);
      if (!step.allFinite()) {
        result.status = TrackResult::Status::kDiverged;
        result.reason = "non-finite step";
        return result;
      }
      const SE3 candidate = SE3::Exp(Vec6(step.head<6>())) * cur_from_ref;
      AffineBrightness candidate_affine = affine;
      if (options_.estimate_affine) candidate_affine.a += step(6), candidate_affine.b += step(7);
      LevelSystem next = Linearize(frame, level, candidate, candidate_affine, true);
      add_prior(&next, candidate_affine);
      add_pose_prior(&next, candidate);
      ++result.iterations;
      // Accept when the cost per usable residual falls (the set of usable residuals may change).
      const double cost_now = current.cost / std::max(current.residuals, 1);
      const double cost_next = next.cost / std::max(next.residuals, 1);
      const double min_step = options_.min_step * static_cast<double>(1 << level);
      const bool tiny_step = step.head<6>().norm() < min_step && std::abs(step(6)) < 10 * min_step &&
                             std::abs(step(7)) < 1000 * min_step;
      if (next.residuals > 8 && cost_next < cost_now) {
        cur_from_ref = candidate;
        affine = candidate_affine;
        current = next;
        lambda = std::max(lambda * 0.5, 1e-6);
        if (tiny_step || cost_now - cost_next < options_.min_relative_decrease * cost_now) break;
      } else {
        // As DSO: a rejected step that is already tiny ends the level too (at the minimum, raising
        // the damping only shrinks the step further; before, about 12 more rejections followed
        // until lambda passed 1e5).
        lambda *= 4.0;
        if (tiny_step || lambda > 1e5) break;
      }
    }
    result.level_rmse[level] = current.inliers > 0 ? std::sqrt(current.squared_sum / current.inliers) : 1e9;
    if (level == 0) FinestLevel(frame, current, cur_from_ref, affine, with_pose_prior, &result);
  }
  result.cur_from_ref = cur_from_ref;
  result.affine = affine;
  result.rmse = result.level_rmse[0];
  Classify(&result);
  return result;
}

bool TrackResultRanksAbove(const TrackResult& a, const TrackResult& b, bool prefer_near) {
  const bool a_ok = a.status == TrackResult::Status::kOk, b_ok = b.status == TrackResult::Status::kOk;
  if (a_ok != b_ok) return a_ok;
  if (prefer_near && a.near_start != b.near_start) return a.near_start;
  return a.rmse < b.rmse;
}

double CoarseTracker::Displacement(const SE3& motion) const {
  return motion.translation().norm() + median_depth_ * RotationAngle(motion.rotation());
}

TrackResult CoarseTracker::Track(const Frame& frame, const std::vector<SE3>& hypotheses, const AffineBrightness& affine,
                                 double good_enough_rmse, const TrackPrior* prior, double max_jump,
                                 NearPolicy near) const {
  D3VO_CHECK(reference_ != nullptr, "Track() before SetReference()");
  D3VO_CHECK_AS(DataError,
                frame.camera(0).width() == reference_->camera(0).width() &&
                    frame.camera(0).height() == reference_->camera(0).height(),
                "frame " << frame.id() << " is " << frame.camera(0).width() << "x" << frame.camera(0).height()
                         << " but the keyframe is " << reference_->camera(0).width() << "x"
                         << reference_->camera(0).height());
  const int levels = std::min<int>(static_cast<int>(arrays_.size()), frame.num_levels());
  TrackResult best;
  best.rmse = 1e300;
  std::vector<HypothesisTrial> trials;
  const bool prefer_near = near == NearPolicy::kPrefer;
  std::shared_ptr<TrackResult> best_near;  // kReport: the best result near a start.
  const auto good_enough = [&]() {
    return best.status == TrackResult::Status::kOk && best.rmse < good_enough_rmse &&
           (near == NearPolicy::kIgnore || best.near_start);
  };
  const auto attempt = [&](const SE3& start, int coarsest, StartKind kind) {
    TrackResult r = Align(frame, start, affine, levels, coarsest, prior);
    r.hypothesis = static_cast<int>(trials.size());
    // Where the camera ended against where the nearest hypothesis put it (camera centres in the
    // reference's frame: a rotation's change alone moves no camera, however far the reference
    // keyframe is). The nearest, not its own: a poor network pose that converges onto constant
    // velocity's is a sound result.
    r.start_distance = 1e300;
    for (const SE3& h : hypotheses) {
      r.start_distance =
          std::min(r.start_distance, (r.cur_from_ref.inverse().translation() - h.inverse().translation()).norm());
    }
    r.near_start = max_jump <= 0 || r.start_distance <= max_jump;
    trials.push_back({kind, r.status == TrackResult::Status::kOk, r.rmse, r.residuals, r.start_distance});
    // A fallback start is there to find a minimum near the given starts that the pyramid missed;
    // one that slid far from all of them (a turn onto a plain wall matches it at a tiny RMSE) is
    // recorded, not kept.
    if (kind != StartKind::kGiven && !r.near_start) return good_enough();
    if (near == NearPolicy::kReport && r.near_start && r.status == TrackResult::Status::kOk &&
        (!best_near || TrackResultRanksAbove(r, *best_near))) {
      best_near = std::make_shared<TrackResult>(r);
    }
    if (best.hypothesis < 0 || TrackResultRanksAbove(r, best, prefer_near)) best = r;
    return good_enough();
  };
  // The distinct hypotheses (on the second frame constant velocity and no motion are the same).
  std::vector<SE3> distinct;
  for (const SE3& h : hypotheses) {
    const bool repeated = std::any_of(distinct.begin(), distinct.end(), [&](const SE3& d) {
      return (h.translation() - d.translation()).norm() < 1e-12 &&
             RotationAngle(h.rotation() * d.rotation().inverse()) < 1e-12;
    });
    if (!repeated) distinct.push_back(h);
  }
  bool done = false;
  for (size_t i = 0; i < hypotheses.size() && !done; ++i) done = attempt(hypotheses[i], levels - 1, StartKind::kGiven);
  if (options_.fallback_levels > 0 && options_.fallback_levels < levels) {
    for (size_t i = 0; i < distinct.size() && !done; ++i) {
      done = attempt(distinct[i], options_.fallback_levels - 1, StartKind::kFineLevels);
    }
  }
  if (!done && options_.rotation_search_degrees > 0 && options_.rotation_search_candidates > 0 && !distinct.empty()) {
    for (const SE3& start : RotationSearch(frame, distinct, affine, levels - 1)) {
      if (attempt(start, levels - 1, StartKind::kRotationSearch)) break;
    }
  }
  if (hypotheses.empty()) best.reason = "no motion hypothesis";
  if (!best.near_start && best_near) best.near_alternative = std::move(best_near);
  best.hypotheses_tried = static_cast<int>(trials.size());
  best.trials = std::move(trials);
  return best;
}

std::vector<SE3> CoarseTracker::RotationSearch(const Frame& frame, const std::vector<SE3>& hypotheses,
                                               const AffineBrightness& affine, int level) const {
  const double step = options_.rotation_search_step_degrees * M_PI / 180.0;
  const int n = static_cast<int>(std::floor(options_.rotation_search_degrees / options_.rotation_search_step_degrees));
  const int side = 2 * n + 1;
  const auto turn = [&](int i, int j) { return SE3(SO3::Exp(Vec3(i * step, j * step, 0.0)), Vec3::Zero()); };
  struct Candidate {
    double cost;
    SE3 start;
  };
  std::vector<Candidate> found;
  for (const SE3& h : hypotheses) {
    // Cost per usable residual over the grid (pitch about x, yaw about y, in the current camera:
    // the camera centre stays where the hypothesis put it).
    std::vector<double> cost(static_cast<size_t>(side) * side, 1e300);
    const auto at = [&](int i, int j) -> double& { return cost[static_cast<size_t>(i + n) * side + (j + n)]; };
    // A rotation that turns most points out of view is no candidate.
    const auto score = [&](int i, int j, const LevelSystem& s, int base_residuals) {
      if (s.residuals > 8 && 2 * s.residuals >= base_residuals) at(i, j) = s.cost / s.residuals;
    };
    const LevelSystem base = Linearize(frame, level, h, affine, false);
    score(0, 0, base, base.residuals);
    for (int i = -n; i <= n; ++i) {
      for (int j = -n; j <= n; ++j) {
        if (i != 0 || j != 0) score(i, j, Linearize(frame, level, turn(i, j) * h, affine, false), base.residuals);
      }
    }
    for (int i = -n; i <= n; ++i) {
      for (int j = -n; j <= n; ++j) {
        if ((i == 0 && j == 0) || !(at(i, j) < at(0, 0))) continue;
        bool minimum = true;
        for (int a = std::max(-n, i - 1); a <= std::min(n, i + 1) && minimum; ++a) {
          for (int b = std::max(-n, j - 1); b <= std::min(n, j + 1) && minimum; ++b) minimum = at(i, j) <= at(a, b);
        }
        if (minimum) found.push_back({at(i, j), turn(i, j) * h});
      }
    }
  }
  std::stable_sort(found.begin(), found.end(), [](const Candidate& a, const Candidate& b) { return a.cost < b.cost; });
  std::vector<SE3> starts;
  for (size_t k = 0; k < found.size() && static_cast<int>(k) < options_.rotation_search_candidates; ++k) {
    starts.push_back(found[k].start);
  }
  return starts;
}

}  // namespace d3vo

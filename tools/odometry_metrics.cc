#include "tools/odometry_metrics.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>

#include "common/alignment.h"
#include "common/error.h"

namespace d3vo {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

// The devkit's rotation error: acos of (trace - 1) / 2, clamped.
Mat4 RawMatrix(const StampedPose& pose) {
  Mat4 m = Mat4::Identity();
  m.topRows<3>() = pose.raw ? *pose.raw : pose.world_from_cam.matrix3x4();
  return m;
}

Mat4 RawRelativeError(const PosePairs& pairs, size_t i, size_t j) {
  const auto at = [](const std::vector<Mat4>& raw, const std::vector<SE3>& poses, size_t k) -> Mat4 {
    if (k < raw.size()) return raw[k];
    Mat4 m = Mat4::Identity();
    m.topRows<3>() = poses[k].matrix3x4();
    return m;
  };
  const Mat4 delta_gt =
      at(pairs.ground_truth_raw, pairs.ground_truth, i).inverse() * at(pairs.ground_truth_raw, pairs.ground_truth, j);
  const Mat4 delta_est =
      at(pairs.estimate_raw, pairs.estimate, i).inverse() * at(pairs.estimate_raw, pairs.estimate, j);
  return delta_est.inverse() * delta_gt;
}

SE3 RelativeError(const PosePairs& pairs, size_t i, size_t j) {
  const SE3 delta_gt = pairs.ground_truth[i].inverse() * pairs.ground_truth[j];
  const SE3 delta_est = pairs.estimate[i].inverse() * pairs.estimate[j];
  return delta_est.inverse() * delta_gt;
}

RpeResult RpeFromPairs(const PosePairs& pairs, const std::vector<std::pair<size_t, size_t>>& index_pairs,
                       std::string description) {
  D3VO_CHECK_AS(DataError, !index_pairs.empty(),
                "RPE over " << description << ": the trajectory (" << pairs.estimate.size()
                            << " poses) has no pose pair that far apart");
  std::vector<double> translation, rotation;
  for (const auto& [i, j] : index_pairs) {
    const SE3 error = RelativeError(pairs, i, j);
    translation.push_back(error.translation().norm());
    rotation.push_back(RotationAngle(error.rotation()) * kRadToDeg);
  }
  RpeResult result;
  result.delta_description = std::move(description);
  result.translation = ComputeStats(translation);
  result.rotation = ComputeStats(rotation);
  return result;
}

}  // namespace

PosePairs PairByIndex(const Trajectory& estimate, const Trajectory& ground_truth, const std::string& est_name,
                      const std::string& gt_name) {
  D3VO_CHECK_AS(DataError, estimate.size() == ground_truth.size(),
                "KITTI-format trajectories are paired by index, but " << est_name << " has " << estimate.size()
                                                                      << " poses and " << gt_name << " has "
                                                                      << ground_truth.size());
  PosePairs pairs;
  for (size_t i = 0; i < estimate.size(); ++i) {
    pairs.estimate.push_back(estimate[i].world_from_cam);
    pairs.ground_truth.push_back(ground_truth[i].world_from_cam);
    pairs.timestamps.push_back(ground_truth[i].timestamp);
    pairs.estimate_raw.push_back(RawMatrix(estimate[i]));
    pairs.ground_truth_raw.push_back(RawMatrix(ground_truth[i]));
  }
  return pairs;
}

PosePairs PairByTimestamp(const Trajectory& estimate, const Trajectory& ground_truth, double max_dt, double offset,
                          const std::string& est_name, const std::string& gt_name) {
  const auto matches = AssociateTimestamps(Timestamps(estimate), Timestamps(ground_truth), max_dt, offset);
  D3VO_CHECK_AS(DataError, !matches.empty(),
                "no timestamps of " << est_name << " (" << estimate.front().timestamp << " .. "
                                    << estimate.back().timestamp << " s, offset " << offset << ") match " << gt_name
                                    << " (" << ground_truth.front().timestamp << " .. " << ground_truth.back().timestamp
                                    << " s) within max_dt " << max_dt << " s");
  PosePairs pairs;
  for (const auto& [i, j] : matches) {
    pairs.estimate.push_back(estimate[i].world_from_cam);
    pairs.ground_truth.push_back(ground_truth[j].world_from_cam);
    pairs.estimate_raw.push_back(RawMatrix(estimate[i]));
    pairs.ground_truth_raw.push_back(RawMatrix(ground_truth[j]));
    pairs.timestamps.push_back(ground_truth[j].timestamp);
  }
  return pairs;
}

std::vector<double> DistanceTravelled(const std::vector<SE3>& poses) {
  std::vector<double> distance(poses.size(), 0.0);
  for (size_t i = 1; i < poses.size(); ++i) {
    distance[i] = distance[i - 1] + (poses[i].translation() - poses[i - 1].translation()).norm();
  }
  return distance;
}

ErrorStats ComputeStats(std::vector<double> values) {
  ErrorStats stats;
  stats.count = values.size();
  if (values.empty()) return stats;
  const double n = static_cast<double>(values.size());
  double sum = 0, sum_sq = 0;
  for (double v : values) {
    sum += v;
    sum_sq += v * v;
  }
  stats.mean = sum / n;
  stats.rmse = std::sqrt(sum_sq / n);
  stats.std = std::sqrt(std::max(0.0, sum_sq / n - stats.mean * stats.mean));
  std::sort(values.begin(), values.end());
  stats.min = values.front();
  stats.max = values.back();
  const size_t mid = values.size() / 2;
  stats.median = values.size() % 2 ? values[mid] : 0.5 * (values[mid - 1] + values[mid]);
  return stats;
}

KittiResult EvaluateKitti(const PosePairs& pairs, const std::vector<double>& lengths, size_t step) {
  const std::vector<double> dist = DistanceTravelled(pairs.ground_truth);
  KittiResult result;
  const size_t n = pairs.ground_truth.size();
  for (size_t first = 0; first < n; first += step) {
    for (double length : lengths) {
      // The devkit's lastFrameFromSegmentLength: first frame strictly beyond the length.
      size_t last = n;
      for (size_t i = first; i < n; ++i) {
        if (dist[i] > dist[first] + length) {
          last = i;
          break;
        }
      }
      if (last == n) continue;
      // As the devkit computes it: on the files' matrices, with general 4x4 inverses.
      const Mat4 error = RawRelativeError(pairs, first, last);
      const double t_err = error.block<3, 1>(0, 3).norm();
      const double d = 0.5 * (error(0, 0) + error(1, 1) + error(2, 2) - 1.0);
      const double r_err = std::acos(std::max(std::min(d, 1.0), -1.0));
      result.segments.push_back({first, length, t_err / length, r_err / length});
    }
  }
  if (result.segments.empty()) return result;
  double t_sum = 0, r_sum = 0;
  for (const KittiSegmentError& s : result.segments) {
    t_sum += s.translation;
    r_sum += s.rotation;
  }
  const double count = static_cast<double>(result.segments.size());
  result.t_rel_percent = 100.0 * t_sum / count;
  result.r_rel_deg_per_100m = 100.0 * kRadToDeg * r_sum / count;
  for (double length : lengths) {
    KittiLengthResult per;
    per.length = length;
    double t = 0, r = 0;
    for (const KittiSegmentError& s : result.segments) {
      if (s.length != length) continue;
      ++per.segments;
      t += s.translation;
      r += s.rotation;
    }
    if (per.segments == 0) continue;
    per.t_rel_percent = 100.0 * t / per.segments;
    per.r_rel_deg_per_100m = 100.0 * kRadToDeg * r / per.segments;
    result.per_length.push_back(per);
  }
  return result;
}

Alignment ParseAlignment(const std::string& name) {
  const std::optional<Alignment> alignment = EnumFromName<Alignment>(name);
  D3VO_CHECK_AS(ConfigError, alignment.has_value(),
                "unknown alignment '" << name << "', expected " << EnumChoiceList<Alignment>());
  return *alignment;
}

Sim3 AlignTrajectory(const PosePairs& pairs, Alignment alignment, size_t first_n) {
  if (alignment == Alignment::kNone) return Sim3();
  const size_t n = first_n > 0 ? std::min(first_n, pairs.estimate.size()) : pairs.estimate.size();
  Eigen::Matrix3Xd est(3, n), gt(3, n);
  for (size_t i = 0; i < n; ++i) {
    est.col(i) = pairs.estimate[i].translation();
    gt.col(i) = pairs.ground_truth[i].translation();
  }
  return AlignUmeyama(est, gt, alignment == Alignment::kSim3, /*allow_collinear=*/true);
}

PlotSeries TrajectorySeries(const std::vector<SE3>& poses, bool top, std::string label, std::array<int, 3> rgb,
                            bool dashed) {
  PlotSeries s = Series(std::move(label), rgb);
  s.dashed = dashed;
  s.mark_start = true;
  for (const SE3& p : poses) {
    s.x.push_back(top ? p.translation()(0) : p.translation()(2));
    s.y.push_back(top ? p.translation()(2) : -p.translation()(1));
  }
  return s;
}

std::vector<SE3> TransformPoses(const Sim3& gt_from_est, const std::vector<SE3>& poses) {
  std::vector<SE3> out;
  out.reserve(poses.size());
  for (const SE3& pose : poses) out.push_back(gt_from_est.TransformPose(pose));
  return out;
}

AteResult EvaluateAte(const PosePairs& pairs, Alignment alignment, size_t align_first_n) {
  AteResult result;
  result.alignment = alignment;
  result.gt_from_est = AlignTrajectory(pairs, alignment, align_first_n);
  result.scale = result.gt_from_est.scale();
  for (size_t i = 0; i < pairs.estimate.size(); ++i) {
    result.errors.push_back(
        (pairs.ground_truth[i].translation() - result.gt_from_est * pairs.estimate[i].translation()).norm());
  }
  result.translation = ComputeStats(result.errors);
  return result;
}

RpeResult EvaluateRpeFrames(const PosePairs& pairs, size_t delta_frames) {
  D3VO_CHECK_AS(ConfigError, delta_frames >= 1, "RPE delta must be at least 1 frame");
  std::vector<std::pair<size_t, size_t>> index_pairs;
  for (size_t i = 0; i + delta_frames < pairs.estimate.size(); ++i) index_pairs.emplace_back(i, i + delta_frames);
  return RpeFromPairs(pairs, index_pairs, std::to_string(delta_frames) + (delta_frames == 1 ? " frame" : " frames"));
}

RpeResult EvaluateRpeMetres(const PosePairs& pairs, double delta_metres) {
  D3VO_CHECK_AS(ConfigError, delta_metres > 0, "RPE delta must be positive, got " << delta_metres << " m");
  const std::vector<double> dist = DistanceTravelled(pairs.ground_truth);
  std::vector<std::pair<size_t, size_t>> index_pairs;
  size_t j = 0;
  for (size_t i = 0; i < dist.size(); ++i) {
    j = std::max(j, i + 1);
    while (j < dist.size() && dist[j] - dist[i] < delta_metres) ++j;
    if (j >= dist.size()) break;
    index_pairs.emplace_back(i, j);
  }
  std::ostringstream description;
  description << delta_metres << " m";
  return RpeFromPairs(pairs, index_pairs, description.str());
}

}  // namespace d3vo

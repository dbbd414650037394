// Odometry metrics: the KITTI odometry benchmark's t_rel / r_rel (as its devkit computes them),
// absolute trajectory error with optional SE(3) / Sim(3) alignment, and relative pose error.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "common/config.h"
#include "common/lie.h"
#include "common/trajectory.h"
#include "tools/plot.h"

namespace d3vo {

// Two trajectories paired pose by pose (after association).
struct PosePairs {
  std::vector<SE3> estimate;
  std::vector<SE3> ground_truth;
  std::vector<double> timestamps;  // Of the ground truth.
  // The files' matrices as read (KITTI: not re-orthonormalized), for the devkit's t_rel / r_rel.
  std::vector<Mat4> estimate_raw, ground_truth_raw;
};

// Pairs by index (KITTI files: one pose per frame): lengths must match. Throws DataError naming both.
PosePairs PairByIndex(const Trajectory& estimate, const Trajectory& ground_truth, const std::string& est_name,
                      const std::string& gt_name);
// Pairs by timestamp: estimate time + offset within max_dt of a ground-truth time. Throws
// DataError when nothing overlaps.
PosePairs PairByTimestamp(const Trajectory& estimate, const Trajectory& ground_truth, double max_dt, double offset,
                          const std::string& est_name, const std::string& gt_name);

// Cumulative distance travelled along the ground truth, metres (0 at the first pose).
std::vector<double> DistanceTravelled(const std::vector<SE3>& poses);

struct ErrorStats {
  double rmse = 0, mean = 0, median = 0, std = 0, min = 0, max = 0;
  size_t count = 0;
};
ErrorStats ComputeStats(std::vector<double> values);

// ---------------------------------------------------------------- KITTI benchmark

struct KittiSegmentError {
  size_t first_frame = 0;
  double length = 0;       // Segment length, metres.
  double translation = 0;  // Translation error / length (m/m).
  double rotation = 0;     // Rotation error / length (rad/m).
};

struct KittiLengthResult {
  double length = 0;
  size_t segments = 0;
  double t_rel_percent = 0;
  double r_rel_deg_per_100m = 0;
};

struct KittiResult {
  std::vector<KittiSegmentError> segments;
  std::vector<KittiLengthResult> per_length;  // Only lengths with at least one segment.
  double t_rel_percent = 0;                   // Mean over all segments, x100.
  double r_rel_deg_per_100m = 0;              // Mean over all segments, rad/m -> deg/100 m.
  bool valid() const { return !segments.empty(); }
};

// Exactly the devkit's evaluation: segments of `lengths` metres of ground-truth path, starting
// every `step` frames, no alignment; error of inv(est_i^-1 est_j) * (gt_i^-1 gt_j).
KittiResult EvaluateKitti(const PosePairs& pairs,
                          const std::vector<double>& lengths = {100, 200, 300, 400, 500, 600, 700, 800},
                          size_t step = 10);

// ---------------------------------------------------------------- ATE

enum class Alignment { kNone, kSE3, kSim3 };
constexpr std::array<EnumChoice<Alignment>, 3> EnumChoices(Alignment) {
  return {{{Alignment::kNone, "none"}, {Alignment::kSE3, "se3"}, {Alignment::kSim3, "sim3"}}};
}
inline const char* AlignmentName(Alignment alignment) { return EnumName(alignment); }
Alignment ParseAlignment(const std::string& name);  // none | se3 | sim3; ConfigError otherwise.

// gt_from_est aligning the estimate's positions to the ground truth's (Umeyama), using the first
// `first_n` pairs only when first_n > 0. Identity for kNone.
Sim3 AlignTrajectory(const PosePairs& pairs, Alignment alignment, size_t first_n = 0);

struct AteResult {
  Alignment alignment = Alignment::kNone;
  Sim3 gt_from_est;
  double scale = 1;            // gt_from_est.scale().
  ErrorStats translation;      // |p_gt - T p_est|, metres.
  std::vector<double> errors;  // Per pair.
};
AteResult EvaluateAte(const PosePairs& pairs, Alignment alignment, size_t align_first_n = 0);

// ---------------------------------------------------------------- RPE

struct RpeResult {
  std::string delta_description;  // "1 frame" or "100 m".
  ErrorStats translation;         // Metres.
  ErrorStats rotation;            // Degrees.
};
// Relative pose error over pairs (i, i + delta_frames).
RpeResult EvaluateRpeFrames(const PosePairs& pairs, size_t delta_frames);
// Relative pose error over pairs (i, j) where j is the first pose >= delta_metres of ground-truth
// path after i.
RpeResult EvaluateRpeMetres(const PosePairs& pairs, double delta_metres);

// A trajectory's positions as a plot series (camera frames x right, y down, z forward): the top view
// (x against z) or the side view (z against height, -y); the start marked.
PlotSeries TrajectorySeries(const std::vector<SE3>& poses, bool top, std::string label, std::array<int, 3> rgb,
                            bool dashed);

// Applies gt_from_est to every estimated pose.
std::vector<SE3> TransformPoses(const Sim3& gt_from_est, const std::vector<SE3>& poses);

}  // namespace d3vo

// Trajectory files: KITTI pose files, TUM files, EuRoC ground-truth CSV; timestamps; association.
//
// Every reader names the file and the line of the first problem (non-numeric field, wrong column
// count, non-increasing timestamp, empty file) in a DataError.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "common/config.h"
#include "common/lie.h"

namespace d3vo {

struct StampedPose {
  double timestamp = 0;  // Seconds.
  SE3 world_from_cam;
  // The 3x4 matrix exactly as a KITTI file held it (before re-orthonormalization), for evaluations
  // that must reproduce the KITTI devkit digit for digit; empty for poses from elsewhere.
  std::optional<Mat34> raw = std::nullopt;
};
using Trajectory = std::vector<StampedPose>;

enum class TrajectoryFormat { kKitti, kTum, kEuroc };
constexpr std::array<EnumChoice<TrajectoryFormat>, 3> EnumChoices(TrajectoryFormat) {
  return {{{TrajectoryFormat::kKitti, "kitti"}, {TrajectoryFormat::kTum, "tum"}, {TrajectoryFormat::kEuroc, "euroc"}}};
}
const char* TrajectoryFormatName(TrajectoryFormat format);
// "kitti" | "tum" | "euroc"; throws ConfigError otherwise.
TrajectoryFormat ParseTrajectoryFormat(const std::string& name);

// KITTI: one line per frame, 12 numbers (row-major 3x4 world_from_cam). Timestamps are the frame
// index times `frame_period` seconds (KITTI odometry: 0.1 s); callers with a times.txt replace them.
Trajectory ReadKittiTrajectory(const std::string& path, double frame_period = 0.1);
void WriteKittiTrajectory(const std::string& path, const Trajectory& trajectory);
// One line of that format, '\n' included (for files written as frames finish).
std::string KittiTrajectoryLine(const SE3& world_from_cam);

// TUM: "t tx ty tz qx qy qz qw" per line, '#' comments allowed, non-decreasing t: a repeated
// timestamp (camera-rate estimates, TUM RGB-D ground truth) keeps its first pose, the others are
// dropped with a warning that counts them; a decreasing one is a DataError.
Trajectory ReadTumTrajectory(const std::string& path);
void WriteTumTrajectory(const std::string& path, const Trajectory& trajectory);
std::string TumTrajectoryLine(const StampedPose& pose);

// EuRoC state_groundtruth_estimate0/data.csv: "timestamp[ns], px, py, pz, qw, qx, qy, qz, ..." per
// line (at least 8 columns), '#' header. Poses are world_from_body; timestamps in seconds.
Trajectory ReadEurocGroundTruth(const std::string& path);
// Writes the first 8 columns of that format (timestamps rounded to nanoseconds).
void WriteEurocGroundTruth(const std::string& path, const Trajectory& trajectory);

// Decides the format from the first data line: comma-separated with >= 8 fields -> EuRoC,
// 12 numbers -> KITTI, 8 numbers -> TUM. Throws DataError naming the file and line otherwise.
TrajectoryFormat DetectTrajectoryFormat(const std::string& path);
Trajectory ReadTrajectory(const std::string& path, TrajectoryFormat format);

// One timestamp (seconds) per line, strictly increasing (KITTI times.txt). Throws DataError.
std::vector<double> ReadTimestamps(const std::string& path);
// Throws DataError naming `source` and the 1-based entry unless the timestamps strictly increase.
void CheckIncreasingTimestamps(const std::vector<double>& timestamps, const std::string& source);

// Pairs (i, j) with |a[i] + offset - b[j]| <= max_dt, each index used at most once, in increasing
// order of both (a greedy nearest-neighbour match, as TUM's associate tool). Both inputs must be
// strictly increasing.
std::vector<std::pair<size_t, size_t>> AssociateTimestamps(const std::vector<double>& a, const std::vector<double>& b,
                                                           double max_dt, double offset = 0.0);

std::vector<double> Timestamps(const Trajectory& trajectory);
// Seconds with every digit the double holds ("1403715273.262142"; the shortest text that reads back
// as the same number), for messages about timestamps.
std::string FullPrecision(double seconds);

}  // namespace d3vo

#include "common/trajectory.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <sstream>

#include "common/error.h"
#include "common/files.h"
#include "common/logging.h"

namespace d3vo {
namespace {

bool IsCommentOrBlank(const std::string& text) {
  const std::string trimmed = Trim(text);
  return trimmed.empty() || trimmed[0] == '#';
}

std::vector<double> ParseNumbers(const std::vector<std::string>& fields, const std::string& path, int line) {
  std::vector<double> numbers;
  numbers.reserve(fields.size());
  for (size_t i = 0; i < fields.size(); ++i) {
    numbers.push_back(ParseDouble(fields[i], path, line, "column " + std::to_string(i + 1)));
  }
  return numbers;
}

SE3 PoseFromMatrix(const Mat34& m, const std::string& path, int line) {
  try {
    return SE3::FromMatrix(m);
  } catch (const DataError& e) {
    D3VO_THROW(DataError, path << " line " << line << ": pose rotation is invalid: " << WithoutLocation(e));
  }
}

SE3 PoseFromQuaternion(const Vec3& t, double qw, double qx, double qy, double qz, const std::string& path, int line) {
  const double norm = std::sqrt(qw * qw + qx * qx + qy * qy + qz * qz);
  D3VO_CHECK_AS(DataError, std::abs(norm - 1.0) < 1e-2,
                path << " line " << line << ": quaternion has norm " << norm << ", expected 1");
  return SE3(SO3(Quat(qw, qx, qy, qz)), t);
}

void CheckNotEmpty(const Trajectory& trajectory, const std::string& path) {
  D3VO_CHECK_AS(DataError, !trajectory.empty(), path << " holds no poses (empty file)");
}

}  // namespace

const char* TrajectoryFormatName(TrajectoryFormat format) { return EnumName(format); }

TrajectoryFormat ParseTrajectoryFormat(const std::string& name) {
  const std::optional<TrajectoryFormat> format = EnumFromName<TrajectoryFormat>(name);
  D3VO_CHECK_AS(ConfigError, format.has_value(),
                "unknown trajectory format '" << name << "', expected " << EnumChoiceList<TrajectoryFormat>());
  return *format;
}

std::string FullPrecision(double seconds) {
  // The shortest text that reads back as the same double.
  for (int digits = 15; digits <= 17; ++digits) {
    std::ostringstream out;
    out << std::setprecision(digits) << seconds;
    if (std::stod(out.str()) == seconds || digits == 17) return out.str();
  }
  return std::to_string(seconds);
}

namespace {
void ReportRepeated(const std::string& path, long repeated) {
  if (repeated > 0) {
    D3VO_LOG(Warning) << path << ": " << repeated
                      << " poses with a repeated timestamp dropped (the first of each kept)";
  }
}
}  // namespace

Trajectory ReadKittiTrajectory(const std::string& path, double frame_period) {
  Trajectory trajectory;
  for (const TextLine& line : ReadTextLines(path)) {
    if (Trim(line.text).empty()) continue;
    const std::vector<std::string> fields = SplitFields(line.text);
    D3VO_CHECK_AS(DataError, fields.size() == 12,
                  path << " line " << line.number << ": " << fields.size()
                       << " columns, expected 12 (a row-major 3x4 pose, KITTI format)");
    const std::vector<double> v = ParseNumbers(fields, path, line.number);
    Mat34 m;
    for (int i = 0; i < 12; ++i) m(i / 4, i % 4) = v[i];
    trajectory.push_back(
        {static_cast<double>(trajectory.size()) * frame_period, PoseFromMatrix(m, path, line.number), m});
  }
  CheckNotEmpty(trajectory, path);
  return trajectory;
}

std::string KittiTrajectoryLine(const SE3& world_from_cam) {
  std::ostringstream out;
  out << std::setprecision(9) << std::scientific;
  const Mat34 m = world_from_cam.matrix3x4();
  for (int i = 0; i < 12; ++i) out << (i ? " " : "") << m(i / 4, i % 4);
  out << '\n';
  return out.str();
}

void WriteKittiTrajectory(const std::string& path, const Trajectory& trajectory) {
  std::string out;
  for (const StampedPose& pose : trajectory) out += KittiTrajectoryLine(pose.world_from_cam);
  WriteFileAtomically(path, out);
}

Trajectory ReadTumTrajectory(const std::string& path) {
  Trajectory trajectory;
  int previous_line = 0;
  long repeated = 0;
  for (const TextLine& line : ReadTextLines(path)) {
    if (IsCommentOrBlank(line.text)) continue;
    const std::vector<std::string> fields = SplitFields(line.text);
    D3VO_CHECK_AS(DataError, fields.size() == 8,
                  path << " line " << line.number << ": " << fields.size()
                       << " columns, expected 8 (TUM format: t tx ty tz qx qy qz qw)");
    const std::vector<double> v = ParseNumbers(fields, path, line.number);
    if (!trajectory.empty() && v[0] == trajectory.back().timestamp) {  // Camera-rate duplicates: keep the first.
      ++repeated;
      continue;
    }
    D3VO_CHECK_AS(DataError, trajectory.empty() || v[0] > trajectory.back().timestamp,
                  path << " line " << line.number << ": timestamp " << FullPrecision(v[0]) << " is before "
                       << FullPrecision(trajectory.back().timestamp) << " (line " << previous_line
                       << "); timestamps must not decrease");
    trajectory.push_back({v[0], PoseFromQuaternion(Vec3(v[1], v[2], v[3]), v[7], v[4], v[5], v[6], path, line.number)});
    previous_line = line.number;
  }
  CheckNotEmpty(trajectory, path);
  ReportRepeated(path, repeated);
  return trajectory;
}

std::string TumTrajectoryLine(const StampedPose& pose) {
  std::ostringstream out;
  out << std::fixed;
  const Vec3& t = pose.world_from_cam.translation();
  const Quat& q = pose.world_from_cam.rotation().quaternion();
  out << std::setprecision(9) << pose.timestamp << ' ' << t.x() << ' ' << t.y() << ' ' << t.z() << ' ' << q.x() << ' '
      << q.y() << ' ' << q.z() << ' ' << q.w() << '\n';
  return out.str();
}

void WriteTumTrajectory(const std::string& path, const Trajectory& trajectory) {
  std::string out;
  for (const StampedPose& pose : trajectory) out += TumTrajectoryLine(pose);
  WriteFileAtomically(path, out);
}

Trajectory ReadEurocGroundTruth(const std::string& path) {
  Trajectory trajectory;
  int previous_line = 0;
  long repeated = 0;
  long long previous_ns = 0;
  for (const TextLine& line : ReadTextLines(path)) {
    if (IsCommentOrBlank(line.text)) continue;
    const std::vector<std::string> fields = SplitFields(line.text, ',');
    D3VO_CHECK_AS(DataError, fields.size() >= 8,
                  path << " line " << line.number << ": " << fields.size()
                       << " columns, expected at least 8 (EuRoC: timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z, ...)");
    const long long ns = ParseInteger(fields[0], path, line.number, "timestamp [ns]");
    const std::vector<double> v = ParseNumbers({fields.begin() + 1, fields.begin() + 8}, path, line.number);
    const double t = static_cast<double>(ns) * 1e-9;
    if (!trajectory.empty() && ns == previous_ns) {  // Repeated stamp: keep the first.
      ++repeated;
      continue;
    }
    D3VO_CHECK_AS(DataError, trajectory.empty() || ns > previous_ns,
                  path << " line " << line.number << ": timestamp " << ns << " ns is before line " << previous_line
                       << " (" << previous_ns << " ns); timestamps must not decrease");
    previous_ns = ns;
    trajectory.push_back({t, PoseFromQuaternion(Vec3(v[0], v[1], v[2]), v[3], v[4], v[5], v[6], path, line.number)});
    previous_line = line.number;
  }
  CheckNotEmpty(trajectory, path);
  ReportRepeated(path, repeated);
  return trajectory;
}

void WriteEurocGroundTruth(const std::string& path, const Trajectory& trajectory) {
  std::ostringstream out;
  out << "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []\n"
      << std::setprecision(9) << std::fixed;
  for (const StampedPose& pose : trajectory) {
    const Vec3& t = pose.world_from_cam.translation();
    const Quat& q = pose.world_from_cam.rotation().quaternion();
    out << std::llround(pose.timestamp * 1e9) << ',' << t.x() << ',' << t.y() << ',' << t.z() << ',' << q.w() << ','
        << q.x() << ',' << q.y() << ',' << q.z() << '\n';
  }
  WriteFileAtomically(path, out.str());
}

TrajectoryFormat DetectTrajectoryFormat(const std::string& path) {
  for (const TextLine& line : ReadTextLines(path)) {
    if (IsCommentOrBlank(line.text)) continue;
    if (line.text.find(',') != std::string::npos) {
      D3VO_CHECK_AS(DataError, SplitFields(line.text, ',').size() >= 8,
                    path << " line " << line.number << ": comma-separated but fewer than 8 columns; cannot tell the "
                         << "trajectory format (give --format)");
      return TrajectoryFormat::kEuroc;
    }
    const size_t n = SplitFields(line.text).size();
    if (n == 12) return TrajectoryFormat::kKitti;
    if (n == 8) return TrajectoryFormat::kTum;
    D3VO_THROW(DataError, path << " line " << line.number << ": " << n
                               << " columns; expected 12 (KITTI), 8 (TUM) or a comma-separated EuRoC CSV");
  }
  D3VO_THROW(DataError, path << " holds no poses (empty file)");
}

Trajectory ReadTrajectory(const std::string& path, TrajectoryFormat format) {
  switch (format) {
    case TrajectoryFormat::kKitti:
      return ReadKittiTrajectory(path);
    case TrajectoryFormat::kTum:
      return ReadTumTrajectory(path);
    case TrajectoryFormat::kEuroc:
      return ReadEurocGroundTruth(path);
  }
  D3VO_THROW(InternalError, "unknown trajectory format");
}

std::vector<double> ReadTimestamps(const std::string& path) {
  std::vector<double> times;
  for (const TextLine& line : ReadTextLines(path)) {
    if (IsCommentOrBlank(line.text)) continue;
    const std::vector<std::string> fields = SplitFields(line.text);
    D3VO_CHECK_AS(DataError, fields.size() == 1,
                  path << " line " << line.number << ": " << fields.size() << " columns, expected one timestamp");
    const double t = ParseDouble(fields[0], path, line.number, "timestamp");
    D3VO_CHECK_AS(DataError, times.empty() || t > times.back(),
                  path << " line " << line.number << ": timestamp " << FullPrecision(t) << " is not after "
                       << FullPrecision(times.back()) << "; timestamps must strictly increase");
    times.push_back(t);
  }
  D3VO_CHECK_AS(DataError, !times.empty(), path << " holds no timestamps (empty file)");
  return times;
}

void CheckIncreasingTimestamps(const std::vector<double>& timestamps, const std::string& source) {
  for (size_t i = 1; i < timestamps.size(); ++i) {
    D3VO_CHECK_AS(DataError, timestamps[i] > timestamps[i - 1],
                  source << ": timestamp " << i + 1 << " (" << std::setprecision(17) << timestamps[i]
                         << ") is not after timestamp " << i << " (" << timestamps[i - 1]
                         << "); timestamps must strictly increase");
  }
}

std::vector<std::pair<size_t, size_t>> AssociateTimestamps(const std::vector<double>& a, const std::vector<double>& b,
                                                           double max_dt, double offset) {
  CheckIncreasingTimestamps(a, "first timestamp list");
  CheckIncreasingTimestamps(b, "second timestamp list");
  D3VO_CHECK_AS(ConfigError, max_dt >= 0, "max_dt must be non-negative, got " << max_dt);
  std::vector<std::pair<size_t, size_t>> pairs;
  size_t next_b = 0;  // b indices below this are used or skipped.
  for (size_t i = 0; i < a.size() && next_b < b.size(); ++i) {
    const double t = a[i] + offset;
    // Nearest b at or after next_b.
    const auto it = std::lower_bound(b.begin() + static_cast<long>(next_b), b.end(), t);
    size_t best = b.size();
    double best_dt = std::numeric_limits<double>::infinity();
    for (auto candidate : {it, it == b.begin() + static_cast<long>(next_b) ? b.end() : it - 1}) {
      if (candidate == b.end()) continue;
      const double dt = std::abs(*candidate - t);
      if (dt < best_dt) {
        best_dt = dt;
        best = static_cast<size_t>(candidate - b.begin());
      }
    }
    if (best == b.size() || best_dt > max_dt) continue;
    // If the next a is even closer to this b, let it take it.
    if (i + 1 < a.size() && std::abs(a[i + 1] + offset - b[best]) < best_dt) continue;
    pairs.emplace_back(i, best);
    next_b = best + 1;
  }
  return pairs;
}

std::vector<double> Timestamps(const Trajectory& trajectory) {
  std::vector<double> times;
  times.reserve(trajectory.size());
  for (const StampedPose& pose : trajectory) times.push_back(pose.timestamp);
  return times;
}

}  // namespace d3vo

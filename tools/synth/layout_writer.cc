#include "tools/synth/layout_writer.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iomanip>
#include <sstream>

#include "common/error.h"
#include "common/files.h"
#include "common/image_io.h"
#include "common/trajectory.h"

namespace d3vo {
namespace fs = std::filesystem;
namespace {

// KITTI places the grey camera 0 about 6 cm right of colour camera 2 (the left image here).
constexpr double kCam2LeftOfCam0 = 0.06;
// EuRoC-like epoch of the first image, nanoseconds.
constexpr long long kEurocStartNs = 1600000000000000000LL;

std::string Padded(size_t value, int width) {
  std::ostringstream s;
  s << std::setw(width) << std::setfill('0') << value;
  return s.str();
}

std::string Numbers(const double* values, int count) {
  std::ostringstream s;
  s << std::scientific << std::setprecision(12);
  for (int i = 0; i < count; ++i) s << (i ? " " : "") << values[i];
  return s.str();
}
std::string Matrix34Text(const Mat34& m) {
  double v[12];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) v[4 * r + c] = m(r, c);
  return Numbers(v, 12);
}
std::string Matrix3Text(const Mat3& m) {
  double v[9];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) v[3 * r + c] = m(r, c);
  return Numbers(v, 9);
}

long long FrameNs(const SyntheticSequence& sequence, size_t frame) {
  return kEurocStartNs + std::llround(sequence.Time(frame) * 1e9);
}

}  // namespace

LayoutWriter::LayoutWriter(const SyntheticSequence& sequence, const std::string& root)
    : sequence_(sequence), root_(root), layout_(sequence.options().ResolvedLayout()) {
  const PinholeCamera& cam = sequence.rig().left();
  Mat3 k;
  k << cam.fx(), 0, cam.cx(), 0, cam.fy(), cam.cy(), 0, 0, 1;
  const double b = sequence.rig().baseline();
  // P_rect_0i = K [I | t_i], t_i the offset of rectified camera i from camera 0.
  const double offsets[4] = {0.0, -b, kCam2LeftOfCam0, kCam2LeftOfCam0 - b};
  for (int i = 0; i < 4; ++i) {
    Mat34 p;
    p.leftCols<3>() = k;
    p.col(3) = k * Vec3(offsets[i], 0, 0);
    calibration_.p_rect[i] = p;
    calibration_.image_size[i] = Vec2(cam.width(), cam.height());
  }
  calibration_.r_rect_00 = Mat3::Identity();
  // Velodyne: x forward, y left, z up; 8 cm above and 27 cm behind camera 0.
  Mat3 r;
  r << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  calibration_.cam0_from_velo = SE3(SO3::FromMatrix(r), Vec3(0.0, -0.08, -0.27));
  calibration_.velo_to_cam0_raw = calibration_.cam0_from_velo.matrix().topRows<3>();
  Mat3 body;
  body << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  body_from_cam0_ = SE3(SO3::FromMatrix(body), Vec3(-0.0216, -0.0647, 0.0098));
}

std::string LayoutWriter::DatasetFolder() const {
  const SynthOptions& o = sequence_.options();
  if (layout_ == DatasetLayout::kKittiRaw) {
    return (fs::path(root_) / o.date / (o.date + "_drive_" + Padded(static_cast<size_t>(o.drive), 4) + "_sync"))
        .string();
  }
  if (layout_ == DatasetLayout::kKittiOdometry) return (fs::path(root_) / "sequences" / o.sequence).string();
  return (fs::path(root_) / "mav0").string();
}

std::string LayoutWriter::GroundTruthFolder() const {
  return (fs::path(DatasetFolder()) / SyntheticGroundTruth::kFolder).string();
}

std::string LayoutWriter::SplitsFolder() const {
  return layout_ == DatasetLayout::kKittiRaw ? (fs::path(root_) / "splits" / "synth").string() : std::string();
}

double LayoutWriter::Timestamp(size_t frame) const {
  if (layout_ == DatasetLayout::kKittiRaw) {
    const std::string& d = sequence_.options().date;
    const std::string text = d.substr(0, 4) + "-" + d.substr(5, 2) + "-" + d.substr(8, 2) + " 12:00:00.000000000";
    return ParseKittiDateTime(text, "synth", 0) + sequence_.Time(frame);
  }
  if (layout_ == DatasetLayout::kKittiOdometry) return sequence_.Time(frame);
  return static_cast<double>(FrameNs(sequence_, frame)) * 1e-9;
}

std::string LayoutWriter::ImagePath(size_t frame, Side side) const {
  const fs::path folder(DatasetFolder());
  const bool left = side == Side::kLeft;
  if (layout_ == DatasetLayout::kKittiRaw) {
    return (folder / (left ? "image_02" : "image_03") / "data" / (Padded(frame, 10) + ".png")).string();
  }
  if (layout_ == DatasetLayout::kKittiOdometry)
    return (folder / (left ? "image_2" : "image_3") / (Padded(frame, 6) + ".png")).string();
  return (folder / (left ? "cam0" : "cam1") / "data" / (std::to_string(FrameNs(sequence_, frame)) + ".png")).string();
}

Trajectory LayoutWriter::LeftPoses() const {
  Trajectory poses;
  const SE3 first_from_world = sequence_.WorldFromLeft(0).inverse();
  for (size_t i = 0; i < sequence_.NumFrames(); ++i) {
    poses.push_back({Timestamp(i), first_from_world * sequence_.WorldFromLeft(i)});
  }
  return poses;
}

void LayoutWriter::WriteSequenceFiles() const {
  CreateDirectories(DatasetFolder());
  std::vector<FrameExposure> exposures;
  for (size_t i = 0; i < sequence_.NumFrames(); ++i) exposures.push_back(sequence_.Exposure(i));
  SyntheticGroundTruth::WritePosesAndExposures(GroundTruthFolder(), LeftPoses(), exposures);
  if (layout_ == DatasetLayout::kKittiRaw) WriteKittiRawFiles();
  if (layout_ == DatasetLayout::kKittiOdometry) WriteKittiOdometryFiles();
  if (layout_ == DatasetLayout::kEuroc) WriteEurocFiles();
}

void LayoutWriter::WriteKittiRawFiles() const {
  const fs::path date_folder = fs::path(DatasetFolder()).parent_path();
  std::ostringstream cam;
  cam << "calib_time: 16-Jun-2020 12:00:00\ncorner_dist: 0.000000e+00\n";
  for (int i = 0; i < 4; ++i) {
    const std::string s = "_0" + std::to_string(i);
    const Mat34& p = calibration_.p_rect[i];
    const double size[2] = {calibration_.image_size[i].x(), calibration_.image_size[i].y()};
    const double zeros[5] = {0, 0, 0, 0, 0};
    const double t[3] = {p(0, 3) / p(0, 0), 0, 0};
    cam << "S" << s << ": " << Numbers(size, 2) << "\n"
        << "K" << s << ": " << Matrix3Text(p.leftCols<3>()) << "\n"
        << "D" << s << ": " << Numbers(zeros, 5) << "\n"
        << "R" << s << ": " << Matrix3Text(Mat3::Identity()) << "\n"
        << "T" << s << ": " << Numbers(t, 3) << "\n"
        << "S_rect" << s << ": " << Numbers(size, 2) << "\n"
        << "R_rect" << s << ": " << Matrix3Text(Mat3::Identity()) << "\n"
        << "P_rect" << s << ": " << Matrix34Text(p) << "\n";
  }
  WriteFileAtomically((date_folder / "calib_cam_to_cam.txt").string(), cam.str());
  const Vec3& t = calibration_.cam0_from_velo.translation();
  const double tv[3] = {t.x(), t.y(), t.z()};
  const double zeros[2] = {0, 0};
  std::ostringstream velo;
  velo << "calib_time: 16-Jun-2020 12:00:00\nR: " << Matrix3Text(calibration_.cam0_from_velo.rotation().matrix())
       << "\nT: " << Numbers(tv, 3) << "\ndelta_f: " << Numbers(zeros, 2) << "\ndelta_c: " << Numbers(zeros, 2) << "\n";
  WriteFileAtomically((date_folder / "calib_velo_to_cam.txt").string(), velo.str());
  // The IMU sits at the velodyne here (the synthetic rig has no IMU data).
  const double zero3[3] = {0, 0, 0};
  WriteFileAtomically(
      (date_folder / "calib_imu_to_velo.txt").string(),
      "calib_time: 16-Jun-2020 12:00:00\nR: " + Matrix3Text(Mat3::Identity()) + "\nT: " + Numbers(zero3, 3) + "\n");

  // Timestamps "YYYY-MM-DD hh:mm:ss.nnnnnnnnn", the same for both cameras and the scanner.
  const std::string& d = sequence_.options().date;
  std::ostringstream times;
  for (size_t i = 0; i < sequence_.NumFrames(); ++i) {
    const long long ns = std::llround(sequence_.Time(i) * 1e9) + 12LL * 3600 * 1000000000LL;
    const long long s = ns / 1000000000LL;
    char line[64];
    std::snprintf(line, sizeof(line), "%s-%s-%s %02lld:%02lld:%02lld.%09lld\n", d.substr(0, 4).c_str(),
                  d.substr(5, 2).c_str(), d.substr(8, 2).c_str(), s / 3600, (s / 60) % 60, s % 60, ns % 1000000000LL);
    times << line;
  }
  const fs::path drive(DatasetFolder());
  for (const char* folder : {"image_02", "image_03", "velodyne_points"}) {
    if (std::string(folder) == "velodyne_points" && !sequence_.options().velodyne) continue;
    CreateDirectories((drive / folder / "data").string());
    WriteFileAtomically((drive / folder / "timestamps.txt").string(), times.str());
  }

  // Split files in the monodepth format: train / val / test by contiguous blocks of the drive
  // (frames 1 .. N-2, so every entry has both temporal neighbours). Very short drives (< 20
  // frames) list every interior frame in all three.
  const size_t n = sequence_.NumFrames();
  const std::string name = (fs::path(d) / drive.filename()).string();
  std::ostringstream train, val, test;
  const auto line = [&](std::ostringstream& out, size_t frame) { out << name << ' ' << Padded(frame, 10) << " l\n"; };
  for (size_t i = 1; i + 1 < std::max<size_t>(n, 2); ++i) {
    if (n < 20) {
      line(train, i), line(val, i), line(test, i);
    } else if (i < n * 8 / 10) {
      line(train, i);
    } else if (i < n * 9 / 10) {
      line(val, i);
    } else {
      line(test, i);
    }
  }
  CreateDirectories(SplitsFolder());
  WriteFileAtomically((fs::path(SplitsFolder()) / "train_files.txt").string(), train.str());
  WriteFileAtomically((fs::path(SplitsFolder()) / "val_files.txt").string(), val.str());
  WriteFileAtomically((fs::path(SplitsFolder()) / "test_files.txt").string(), test.str());
}

void LayoutWriter::WriteKittiOdometryFiles() const {
  const fs::path seq(DatasetFolder());
  std::ostringstream calib;
  for (int i = 0; i < 4; ++i) calib << "P" << i << ": " << Matrix34Text(calibration_.p_rect[i]) << "\n";
  calib << "Tr: " << Matrix34Text(calibration_.cam0_from_velo.matrix().topRows<3>()) << "\n";
  WriteFileAtomically((seq / "calib.txt").string(), calib.str());
  std::ostringstream times;
  times << std::scientific << std::setprecision(6);
  for (size_t i = 0; i < sequence_.NumFrames(); ++i) times << Timestamp(i) << "\n";
  WriteFileAtomically((seq / "times.txt").string(), times.str());
  for (const char* folder : {"image_2", "image_3"}) CreateDirectories((seq / folder).string());
  // The published poses are of camera 0, relative to its first pose.
  const SE3 left_from_cam0(SO3(), Vec3(kCam2LeftOfCam0, 0, 0));
  Trajectory cam0;
  for (const StampedPose& p : LeftPoses()) {
    cam0.push_back({p.timestamp, left_from_cam0.inverse() * p.world_from_cam * left_from_cam0});
  }
  const fs::path poses = fs::path(root_) / "poses";
  CreateDirectories(poses.string());
  WriteKittiTrajectory((poses / (sequence_.options().sequence + ".txt")).string(), cam0);
}

void LayoutWriter::WriteEurocFiles() const {
  const fs::path mav0(DatasetFolder());
  const PinholeCamera& cam = sequence_.rig().left();
  const SE3 cam0_from_cam1(SO3(), Vec3(sequence_.rig().baseline(), 0, 0));
  for (int c = 0; c < 2; ++c) {
    const fs::path folder = mav0 / ("cam" + std::to_string(c));
    CreateDirectories((folder / "data").string());
    const Mat4 t_bs = (c == 0 ? body_from_cam0_ : body_from_cam0_ * cam0_from_cam1).matrix();
    std::ostringstream yaml;
    yaml << std::setprecision(12) << "%YAML:1.0\n# General sensor definitions.\nsensor_type: camera\n"
         << "comment: d3vo synthetic camera " << c << "\n\n# Sensor extrinsics wrt. the body-frame.\nT_BS:\n"
         << "  cols: 4\n  rows: 4\n  data: [";
    for (int i = 0; i < 16; ++i) yaml << (i ? ", " : "") << t_bs(i / 4, i % 4);
    yaml << "]\n\n# Camera specific definitions.\nrate_hz: " << sequence_.options().ResolvedFps() << "\nresolution: ["
         << cam.width() << ", " << cam.height() << "]\ncamera_model: pinhole\nintrinsics: [" << cam.fx() << ", "
         << cam.fy() << ", " << cam.cx() << ", " << cam.cy()
         << "] #fu, fv, cu, cv\ndistortion_model: radial-tangential\ndistortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n";
    WriteFileAtomically((folder / "sensor.yaml").string(), yaml.str());
    std::ostringstream csv;
    csv << "#timestamp [ns],filename\n";
    for (size_t i = 0; i < sequence_.NumFrames(); ++i) {
      csv << FrameNs(sequence_, i) << ',' << FrameNs(sequence_, i) << ".png\n";
    }
    WriteFileAtomically((folder / "data.csv").string(), csv.str());
  }
  // Body (IMU) poses in the scene frame at 200 Hz, exact nanosecond stamps that include every image time.
  const fs::path gt = mav0 / "state_groundtruth_estimate0";
  CreateDirectories(gt.string());
  std::ostringstream csv;
  csv << "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
         "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], "
         "b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n"
      << std::fixed << std::setprecision(9);
  const long long step_ns = 5000000;
  const long long end_ns = std::llround(sequence_.Time(sequence_.NumFrames() - 1) * 1e9);
  const SE3 cam0_from_body = body_from_cam0_.inverse();
  const auto body_at = [&](double t) { return sequence_.WorldFromLeftAt(t) * cam0_from_body; };
  for (long long ns = 0; ns <= end_ns; ns += step_ns) {
    const double t = static_cast<double>(ns) * 1e-9;
    const SE3 pose = body_at(t);
    const Vec3 v = (body_at(t + 1e-3).translation() - body_at(t - 1e-3).translation()) / 2e-3;
    const Vec3& p = pose.translation();
    const Quat& q = pose.rotation().quaternion();
    csv << kEurocStartNs + ns << ',' << p.x() << ',' << p.y() << ',' << p.z() << ',' << q.w() << ',' << q.x() << ','
        << q.y() << ',' << q.z() << ',' << v.x() << ',' << v.y() << ',' << v.z() << ",0,0,0,0,0,0\n";
  }
  WriteFileAtomically((gt / "data.csv").string(), csv.str());
}

Eigen::Matrix4Xf LayoutWriter::Scan(size_t frame) const {
  const SE3 world_from_velo = sequence_.WorldFromLeft(frame) * calibration_.RectCamFromVelo(2);
  return sequence_.Scan(frame, world_from_velo);
}

void LayoutWriter::WriteFrame(const SyntheticFrame& frame) const {
  const int level = sequence_.options().png_compression;
  for (const Side side : {Side::kLeft, Side::kRight}) {
    const bool left = side == Side::kLeft;
    if (layout_ == DatasetLayout::kEuroc) {
      WriteGrey(ImagePath(frame.index, side), left ? frame.left_grey : frame.right_grey, false, level);
    } else {
      WriteRgb(ImagePath(frame.index, side), left ? frame.left_rgb : frame.right_rgb, level);
    }
    const GreyImage& depth = left ? frame.left_depth : frame.right_depth;
    if (!depth.empty()) SyntheticGroundTruth::WriteDepth(GroundTruthFolder(), frame.index, side, depth, level);
    const GreyImage& flags = left ? frame.left_flags : frame.right_flags;
    if (!flags.empty()) SyntheticGroundTruth::WriteFlags(GroundTruthFolder(), frame.index, side, flags, level);
  }
  if (layout_ == DatasetLayout::kKittiRaw && sequence_.options().velodyne) {
    const fs::path path = fs::path(DatasetFolder()) / "velodyne_points" / "data" / (Padded(frame.index, 10) + ".bin");
    WriteVelodyneScan(path.string(), Scan(frame.index));
  }
}

}  // namespace d3vo

#include "common/kitti.h"

#include <cmath>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "common/error.h"
#include "common/files.h"
#include "common/image_io.h"
#include "common/logging.h"

namespace d3vo {
namespace fs = std::filesystem;
namespace {

// Translation of rectified camera i relative to rectified camera 0: K^-1 * P(:, 3).
Vec3 RectifiedOffset(const Mat34& p) { return p.leftCols<3>().inverse() * p.col(3); }

std::string FrameName(const std::string& path) { return fs::path(path).stem().string(); }

// Image files of `folder`, which must exist and hold at least one .png.
std::vector<std::string> RequireImages(const std::string& folder, const std::string& what) {
  RequireDirectory(folder, what);
  std::vector<std::string> images = ListFiles(folder, ".png");
  D3VO_CHECK_AS(IoError, !images.empty(), what << " " << folder << " holds no .png images");
  return images;
}

// Reads the size of the first image, to check it against the calibration.
void ImageSize(const std::string& path, int* width, int* height) {
  const GreyImage image = ReadGrey(path);
  *width = image.width();
  *height = image.height();
}

StereoRig RigFromProjections(const Mat34& left, const Mat34& right, int width, int height, const std::string& source) {
  try {
    const PinholeCamera camera = PinholeCamera::FromProjection(left, width, height);
    const double baseline = RectifiedOffset(left).x() - RectifiedOffset(right).x();
    return StereoRig(camera, baseline);
  } catch (const CalibrationError& e) {
    D3VO_THROW(CalibrationError, source << ": " << WithoutLocation(e));
  }
}

}  // namespace

// ---------------------------------------------------------------- KeyValueFile

KeyValueFile::KeyValueFile(const std::string& path) : path_(path) {
  for (const TextLine& line : ReadTextLines(path)) {
    if (Trim(line.text).empty()) continue;
    const size_t colon = line.text.find(':');
    D3VO_CHECK_AS(CalibrationError, colon != std::string::npos && colon > 0,
                  path << " line " << line.number << ": expected 'KEY: values', got '" << Printable(line.text) << "'");
    rows_[Trim(line.text.substr(0, colon))] = Row{line.number, SplitFields(line.text.substr(colon + 1))};
  }
  D3VO_CHECK_AS(CalibrationError, !rows_.empty(), "calibration file " << path << " is empty");
}

std::vector<double> KeyValueFile::Numbers(const std::string& key, size_t count) const {
  const auto it = rows_.find(key);
  D3VO_CHECK_AS(CalibrationError, it != rows_.end(), "calibration file " << path_ << " has no row '" << key << "'");
  const Row& row = it->second;
  D3VO_CHECK_AS(CalibrationError, row.fields.size() == count,
                path_ << " line " << row.line << ": row '" << key << "' has " << row.fields.size()
                      << " numbers, expected " << count);
  std::vector<double> numbers;
  for (const std::string& field : row.fields) {
    try {
      numbers.push_back(ParseDouble(field, path_, row.line, "value of '" + key + "'"));
    } catch (const DataError& e) {
      throw CalibrationError(e.what());
    }
  }
  return numbers;
}

Mat34 KeyValueFile::Matrix34(const std::string& key) const {
  const std::vector<double> v = Numbers(key, 12);
  Mat34 m;
  for (int i = 0; i < 12; ++i) m(i / 4, i % 4) = v[i];
  return m;
}

Mat3 KeyValueFile::Matrix3(const std::string& key) const {
  const std::vector<double> v = Numbers(key, 9);
  Mat3 m;
  for (int i = 0; i < 9; ++i) m(i / 3, i % 3) = v[i];
  return m;
}

// ---------------------------------------------------------------- KittiRawCalibration

KittiRawCalibration KittiRawCalibration::Read(const std::string& date_folder) {
  const std::string cam_path = (fs::path(date_folder) / "calib_cam_to_cam.txt").string();
  const std::string velo_path = (fs::path(date_folder) / "calib_velo_to_cam.txt").string();
  RequireFile(cam_path, "KITTI calibration");
  RequireFile(velo_path, "KITTI calibration");
  const KeyValueFile cam(cam_path);
  const KeyValueFile velo(velo_path);
  KittiRawCalibration calib;
  for (int i = 0; i < 4; ++i) {
    const std::string suffix = "_0" + std::to_string(i);
    calib.p_rect[i] = cam.Matrix34("P_rect" + suffix);
    const std::vector<double> size = cam.Numbers("S_rect" + suffix, 2);
    calib.image_size[i] = Vec2(size[0], size[1]);
    D3VO_CHECK_AS(CalibrationError, calib.p_rect[i](0, 0) > 0 && calib.p_rect[i](1, 1) > 0,
                  cam_path << ": P_rect" << suffix << " has fx=" << calib.p_rect[i](0, 0)
                           << " fy=" << calib.p_rect[i](1, 1) << ", expected positive focal lengths");
    D3VO_CHECK_AS(CalibrationError, size[0] > 0 && size[1] > 0,
                  cam_path << ": S_rect" << suffix << " must be a positive image size");
  }
  calib.r_rect_00 = cam.Matrix3("R_rect_00");
  const std::vector<double> t = velo.Numbers("T", 3);
  try {
    calib.cam0_from_velo = SE3(SO3::FromMatrix(velo.Matrix3("R")), Vec3(t[0], t[1], t[2]));
    calib.velo_to_cam0_raw.leftCols<3>() = velo.Matrix3("R");
    calib.velo_to_cam0_raw.col(3) = Vec3(t[0], t[1], t[2]);
    SO3::FromMatrix(calib.r_rect_00);
  } catch (const DataError& e) {
    D3VO_THROW(CalibrationError, "KITTI calibration in " << date_folder << ": " << WithoutLocation(e));
  }
  return calib;
}

StereoRig KittiRawCalibration::Rig(int left_camera) const {
  D3VO_CHECK_AS(ConfigError, left_camera == 0 || left_camera == 2, "KITTI stereo pairs start at camera 0 or 2");
  return RigFromProjections(p_rect[left_camera], p_rect[left_camera + 1], static_cast<int>(image_size[left_camera].x()),
                            static_cast<int>(image_size[left_camera].y()), "calib_cam_to_cam.txt");
}

Mat34 KittiRawCalibration::VeloToImage(int camera) const {
  Mat4 r_rect = Mat4::Identity();
  r_rect.topLeftCorner<3, 3>() = r_rect_00;
  return p_rect[camera] * r_rect * cam0_from_velo.matrix();
}

Mat34 KittiRawCalibration::VeloToImageRaw(int camera) const {
  Mat4 r_rect = Mat4::Identity();
  r_rect.topLeftCorner<3, 3>() = r_rect_00;
  Mat4 velo_to_cam = Mat4::Identity();
  velo_to_cam.topRows<3>() = velo_to_cam0_raw;
  return p_rect[camera] * r_rect * velo_to_cam;
}

SE3 KittiRawCalibration::RectCamFromVelo(int camera) const {
  const SE3 rect0_from_velo = SE3(SO3::FromMatrix(r_rect_00), Vec3::Zero()) * cam0_from_velo;
  return SE3(SO3(), RectifiedOffset(p_rect[camera])) * rect0_from_velo;
}

// ---------------------------------------------------------------- velodyne

Eigen::Matrix4Xf ReadVelodyneScan(const std::string& path) {
  RequireFile(path, "velodyne scan");
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  D3VO_CHECK_AS(IoError, in.good(), "cannot open velodyne scan " << path);
  const std::streamsize bytes = in.tellg();
  D3VO_CHECK_AS(
      DataError, bytes % 16 == 0,
      "velodyne scan " << path << " has " << bytes << " bytes, expected a multiple of 16 (x, y, z, r floats)");
  Eigen::Matrix4Xf points(4, bytes / 16);
  in.seekg(0);
  in.read(reinterpret_cast<char*>(points.data()), bytes);
  D3VO_CHECK_AS(IoError, in.good(), "cannot read velodyne scan " << path);
  return points;
}

void WriteVelodyneScan(const std::string& path, const Eigen::Matrix4Xf& points) {
  WriteFileAtomically(path, std::string(reinterpret_cast<const char*>(points.data()), sizeof(float) * points.size()));
}

// ---------------------------------------------------------------- KittiRawDrive

double ParseKittiDateTime(const std::string& text, const std::string& path, int line) {
  std::tm tm{};
  int year, month, day, hour, minute;
  double second;
  char extra;
  const int n = std::sscanf(text.c_str(), "%d-%d-%d %d:%d:%lf%c", &year, &month, &day, &hour, &minute, &second, &extra);
  D3VO_CHECK_AS(DataError, n == 6 && month >= 1 && month <= 12 && day >= 1 && day <= 31 && second >= 0 && second < 61,
                path << " line " << line << ": '" << text << "' is not a time (expected YYYY-MM-DD hh:mm:ss.fraction)");
  tm.tm_year = year - 1900;
  tm.tm_mon = month - 1;
  tm.tm_mday = day;
  tm.tm_hour = hour;
  tm.tm_min = minute;
  return static_cast<double>(timegm(&tm)) + second;
}

KittiRawDrive::KittiRawDrive(const std::string& drive_folder, const std::string& camera_pair)
    : drive_folder_(drive_folder) {
  RequireDirectory(drive_folder, "KITTI raw drive folder");
  D3VO_CHECK_AS(ConfigError, camera_pair == "colour" || camera_pair == "grey",
                "KITTI raw camera pair '" << camera_pair << "' must be colour|grey");
  left_camera_ = camera_pair == "colour" ? 2 : 0;
  const std::string date_folder = fs::path(drive_folder).lexically_normal().parent_path().string();
  calibration_ = KittiRawCalibration::Read(date_folder.empty() ? "." : date_folder);
  rig_ = calibration_.Rig(left_camera_);

  const auto cam_folder = [&](int cam) {
    return (fs::path(drive_folder) / ("image_0" + std::to_string(cam))).string();
  };
  left_images_ = RequireImages(cam_folder(left_camera_) + "/data", "KITTI raw image folder");
  // A left-only drive (the KITTI object-detection frames, a left-only split) is read as one: its
  // right images are where they would be, and reading one says it is missing.
  std::error_code ec;
  const std::string right_folder = cam_folder(left_camera_ + 1) + "/data";
  if (fs::is_directory(right_folder, ec)) {
    right_images_ = RequireImages(right_folder, "KITTI raw image folder");
    D3VO_CHECK_AS(DataError, left_images_.size() == right_images_.size(),
                  "KITTI raw drive " << drive_folder << ": " << left_images_.size() << " left but "
                                     << right_images_.size() << " right images");
    for (size_t i = 0; i < left_images_.size(); ++i) {
      D3VO_CHECK_AS(DataError, FrameName(left_images_[i]) == FrameName(right_images_[i]),
                    "KITTI raw drive " << drive_folder << ": left image " << left_images_[i]
                                       << " has no right twin (found " << right_images_[i] << ")");
    }
  } else {
    for (const std::string& left : left_images_) {
      right_images_.push_back((fs::path(right_folder) / fs::path(left).filename()).string());
    }
    D3VO_LOG(Info) << "KITTI raw drive " << drive_folder << ": no " << right_folder << " (left images only)";
  }

  const std::string times_path = cam_folder(left_camera_) + "/timestamps.txt";
  if (!fs::exists(times_path, ec)) {
    // What reads only images and scans needs no clock; the VO gets KITTI's 10 Hz.
    D3VO_LOG(Warning) << "KITTI raw drive " << drive_folder << ": no " << times_path
                      << "; frames are taken 0.1 s apart (KITTI's 10 Hz)";
    for (size_t i = 0; i < left_images_.size(); ++i) timestamps_.push_back(0.1 * static_cast<double>(i));
  }
  if (timestamps_.empty()) {
    RequireFile(times_path, "KITTI raw timestamps");
    for (const TextLine& line : ReadTextLines(times_path)) {
      if (Trim(line.text).empty()) continue;
      timestamps_.push_back(ParseKittiDateTime(Trim(line.text), times_path, line.number));
    }
  }
  D3VO_CHECK_AS(DataError, timestamps_.size() == left_images_.size(),
                times_path << " has " << timestamps_.size() << " timestamps for " << left_images_.size() << " images");
  CheckIncreasingTimestamps(timestamps_, times_path);

  int width = 0, height = 0;
  ImageSize(left_images_.front(), &width, &height);
  D3VO_CHECK_AS(DataError, width == rig_.left().width() && height == rig_.left().height(),
                "image " << left_images_.front() << " is " << width << "x" << height
                         << " but the calibration's S_rect_0" << left_camera_ << " says " << rig_.left().width() << "x"
                         << rig_.left().height());
}

double KittiRawDrive::Timestamp(size_t frame) const {
  CheckFrame(frame);
  return timestamps_[frame];
}

std::string KittiRawDrive::ImagePath(size_t frame, Side side) const {
  CheckFrame(frame);
  return side == Side::kLeft ? left_images_[frame] : right_images_[frame];
}

std::optional<Trajectory> KittiRawDrive::GroundTruth() const {
  // Raw drives carry OXTS (GPS/IMU) rather than camera poses; only the synthetic layout has them.
  if (!SyntheticGroundTruth::ExistsIn(drive_folder_)) return std::nullopt;
  return SyntheticGroundTruth((fs::path(drive_folder_) / SyntheticGroundTruth::kFolder).string()).poses();
}

std::string KittiRawDrive::VelodynePath(size_t frame) const {
  CheckFrame(frame);
  return (fs::path(drive_folder_) / "velodyne_points" / "data" / (FrameName(left_images_[frame]) + ".bin")).string();
}

bool KittiRawDrive::HasVelodyne(size_t frame) const {
  std::error_code ec;
  return fs::is_regular_file(VelodynePath(frame), ec);
}

// ---------------------------------------------------------------- KittiOdometrySequence

KittiOdometrySequence::KittiOdometrySequence(const std::string& sequence_folder, const std::string& camera_pair)
    : sequence_folder_(sequence_folder) {
  RequireDirectory(sequence_folder, "KITTI odometry sequence folder");
  const fs::path folder(sequence_folder);
  const std::string calib_path = (folder / "calib.txt").string();
  RequireFile(calib_path, "KITTI odometry calibration");
  const KeyValueFile calib(calib_path);
  std::error_code ec;
  if (camera_pair == "auto") {
    left_camera_ = fs::is_directory(folder / "image_0", ec) ? 0 : 2;
  } else {
    D3VO_CHECK_AS(ConfigError, camera_pair == "grey" || camera_pair == "colour",
                  "KITTI odometry camera pair '" << camera_pair << "' must be auto|grey|colour");
    left_camera_ = camera_pair == "grey" ? 0 : 2;
  }
  for (int i = 0; i < 4; ++i) {
    const std::string key = "P" + std::to_string(i);
    if (i <= left_camera_ + 1 || calib.Has(key)) projections_.push_back(calib.Matrix34(key));
  }
  left_images_ =
      RequireImages((folder / ("image_" + std::to_string(left_camera_))).string(), "KITTI odometry image folder");
  right_folder_ = (folder / ("image_" + std::to_string(left_camera_ + 1))).string();
  if (!fs::is_directory(right_folder_, ec)) {
    D3VO_LOG(Warning) << "KITTI odometry sequence " << sequence_folder << " has no " << right_folder_
                      << " (monocular use only)";
  } else {
    const size_t right_count = ListFiles(right_folder_, ".png").size();
    if (right_count != left_images_.size()) {
      D3VO_LOG(Warning) << "KITTI odometry sequence " << sequence_folder << ": " << right_count << " right images for "
                        << left_images_.size() << " left images";
    }
  }

  int width = 0, height = 0;
  ImageSize(left_images_.front(), &width, &height);
  rig_ = RigFromProjections(projections_[left_camera_], projections_[left_camera_ + 1], width, height, calib_path);

  const std::string times_path = (folder / "times.txt").string();
  if (fs::is_regular_file(times_path, ec)) {
    timestamps_ = ReadTimestamps(times_path);
    D3VO_CHECK_AS(
        DataError, timestamps_.size() == left_images_.size(),
        times_path << " has " << timestamps_.size() << " timestamps for " << left_images_.size() << " images");
  } else {
    for (size_t i = 0; i < left_images_.size(); ++i) timestamps_.push_back(0.1 * static_cast<double>(i));
    D3VO_LOG(Debug) << "no " << times_path << ": assuming 10 Hz";
  }

  // sequences/NN -> poses/NN.txt
  const fs::path normal = folder.lexically_normal();
  const std::string name = (normal.has_filename() ? normal : normal.parent_path()).filename().string();
  const fs::path poses = normal.parent_path().parent_path() / "poses" / (name + ".txt");
  if (fs::is_regular_file(poses, ec)) poses_path_ = poses.string();
}

double KittiOdometrySequence::Timestamp(size_t frame) const {
  CheckFrame(frame);
  return timestamps_[frame];
}

std::string KittiOdometrySequence::ImagePath(size_t frame, Side side) const {
  CheckFrame(frame);
  if (side == Side::kLeft) return left_images_[frame];
  return (fs::path(right_folder_) / fs::path(left_images_[frame]).filename()).string();
}

std::optional<Trajectory> KittiOdometrySequence::GroundTruth() const {
  if (SyntheticGroundTruth::ExistsIn(sequence_folder_)) {
    return SyntheticGroundTruth((fs::path(sequence_folder_) / SyntheticGroundTruth::kFolder).string()).poses();
  }
  if (poses_path_.empty()) return std::nullopt;
  Trajectory poses = ReadKittiTrajectory(poses_path_);
  D3VO_CHECK_AS(DataError, poses.size() == left_images_.size(),
                poses_path_ << " has " << poses.size() << " poses for " << left_images_.size() << " images");
  // The published poses are of camera 0; move them to the left camera in use.
  const SE3 cam0_from_left(SO3(), -RectifiedOffset(projections_[left_camera_]));
  for (size_t i = 0; i < poses.size(); ++i) {
    poses[i].timestamp = timestamps_[i];
    poses[i].world_from_cam = poses[i].world_from_cam * cam0_from_left;
  }
  return poses;
}

// ---------------------------------------------------------------- split files

std::vector<SplitEntry> ReadSplitFile(const std::string& path) {
  std::vector<SplitEntry> entries;
  for (const TextLine& line : ReadTextLines(path)) {
    if (Trim(line.text).empty()) continue;
    const std::vector<std::string> fields = SplitFields(line.text);
    D3VO_CHECK_AS(
        DataError, fields.size() == 3,
        path << " line " << line.number << ": " << fields.size()
             << " fields, expected 3 ('folder frame side', e.g. '2011_09_26/2011_09_26_drive_0002_sync 69 l')");
    SplitEntry entry;
    entry.folder = fields[0];
    entry.frame = static_cast<long>(ParseInteger(fields[1], path, line.number, "frame index"));
    D3VO_CHECK_AS(DataError, entry.frame >= 0, path << " line " << line.number << ": negative frame index");
    D3VO_CHECK_AS(DataError, fields[2] == "l" || fields[2] == "r",
                  path << " line " << line.number << ": side '" << fields[2] << "' must be l or r");
    entry.side = fields[2] == "l" ? Side::kLeft : Side::kRight;
    entries.push_back(entry);
  }
  D3VO_CHECK_AS(DataError, !entries.empty(), "split file " << path << " is empty");
  return entries;
}

}  // namespace d3vo

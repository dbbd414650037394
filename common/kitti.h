// KITTI readers: raw drives (with calibration and velodyne scans), odometry sequences, split files.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "common/dataset.h"

namespace d3vo {

// A "key: v1 v2 ..." calibration text file (KITTI's calib_*.txt and calib.txt).
class KeyValueFile {
 public:
  explicit KeyValueFile(const std::string& path);
  bool Has(const std::string& key) const { return rows_.count(key) > 0; }
  // The row's numbers; throws CalibrationError naming the file, key and line when the row is
  // missing, has another count than `count`, or holds a non-number.
  std::vector<double> Numbers(const std::string& key, size_t count) const;
  Mat34 Matrix34(const std::string& key) const;
  Mat3 Matrix3(const std::string& key) const;
  const std::string& path() const { return path_; }

 private:
  struct Row {
    int line;
    std::vector<std::string> fields;
  };
  std::string path_;
  std::map<std::string, Row> rows_;
};

// calib_cam_to_cam.txt + calib_velo_to_cam.txt of a KITTI raw date folder.
struct KittiRawCalibration {
  Mat34 p_rect[4];     // P_rect_00..03: rectified projection of camera i (in rectified cam 0 coordinates).
  Vec2 image_size[4];  // S_rect_0i: (width, height) of the rectified images.
  Mat3 r_rect_00;      // Rectifying rotation of camera 0.
  SE3 cam0_from_velo;  // calib_velo_to_cam.txt R, T.
  Mat34 velo_to_cam0_raw = Mat34::Zero();  // The same [R|T] with the file's numbers as they are.

  // Reads both files from `date_folder`. Throws IoError/CalibrationError naming file and row.
  static KittiRawCalibration Read(const std::string& date_folder);

  // The rectified pair (left_camera, left_camera + 1): 2 for colour (02/03), 0 for grey (00/01).
  StereoRig Rig(int left_camera) const;
  // 3x4 matrix mapping homogeneous velodyne points to homogeneous pixels of camera i:
  // P_rect_0i * R_rect_00 * cam0_from_velo (the standard depth-benchmark projection).
  Mat34 VeloToImage(int camera) const;
  // The same product from the files' numbers as they are (R not re-orthonormalized), as the
  // standard depth-benchmark export computes it.
  Mat34 VeloToImageRaw(int camera) const;
  // Rectified camera i from velodyne (R_rect_00 * cam0_from_velo, then camera i's offset).
  SE3 RectCamFromVelo(int camera) const;
};

// Velodyne scan: one column (x, y, z, reflectance) per point. Throws IoError/DataError.
Eigen::Matrix4Xf ReadVelodyneScan(const std::string& path);
void WriteVelodyneScan(const std::string& path, const Eigen::Matrix4Xf& points);

// A KITTI raw drive folder DATE/DATE_drive_XXXX_sync (calibration in DATE/).
class KittiRawDrive : public StereoDataset {
 public:
  // camera_pair: "colour" (image_02/03, the default of the depth literature) or "grey" (00/01).
  explicit KittiRawDrive(const std::string& drive_folder, const std::string& camera_pair = "colour");

  std::string layout() const override { return "kitti-raw"; }
  std::string root() const override { return drive_folder_; }
  size_t NumFrames() const override { return left_images_.size(); }
  double Timestamp(size_t frame) const override;
  StereoRig Rig() const override { return rig_; }
  std::string ImagePath(size_t frame, Side side) const override;
  std::optional<Trajectory> GroundTruth() const override;

  const KittiRawCalibration& calibration() const { return calibration_; }
  int left_camera() const { return left_camera_; }
  bool HasVelodyne(size_t frame) const;
  std::string VelodynePath(size_t frame) const;

 private:
  std::string drive_folder_;
  int left_camera_;
  KittiRawCalibration calibration_;
  StereoRig rig_;
  std::vector<std::string> left_images_;
  std::vector<std::string> right_images_;
  std::vector<double> timestamps_;
};

// "2011-09-26 13:02:25.964389445" -> seconds since the Unix epoch (UTC).
double ParseKittiDateTime(const std::string& text, const std::string& path, int line);

// A KITTI odometry sequence folder sequences/NN with calib.txt, image_0..3, optional times.txt;
// ground truth from ../../poses/NN.txt when present.
class KittiOdometrySequence : public StereoDataset {
 public:
  // camera_pair: "auto" (grey image_0/1 when present, else colour), "grey" or "colour".
  explicit KittiOdometrySequence(const std::string& sequence_folder, const std::string& camera_pair = "auto");

  std::string layout() const override { return "kitti-odometry"; }
  std::string root() const override { return sequence_folder_; }
  size_t NumFrames() const override { return left_images_.size(); }
  double Timestamp(size_t frame) const override;
  StereoRig Rig() const override { return rig_; }
  std::string ImagePath(size_t frame, Side side) const override;
  std::optional<Trajectory> GroundTruth() const override;

  // Projection matrices P0..P3 (P2, P3 only when calib.txt has them).
  const std::vector<Mat34>& projections() const { return projections_; }
  int left_camera() const { return left_camera_; }
  std::string poses_path() const { return poses_path_; }

 private:
  std::string sequence_folder_;
  int left_camera_ = 0;
  std::vector<Mat34> projections_;
  StereoRig rig_;
  std::vector<std::string> left_images_;
  std::string right_folder_;
  std::vector<double> timestamps_;
  std::string poses_path_;  // Empty when the sequence has no ground truth.
};

// One line of a monodepth-style split file: "2011_09_26/2011_09_26_drive_0002_sync 0000000069 l".
struct SplitEntry {
  std::string folder;
  long frame = 0;
  Side side = Side::kLeft;
};
// Throws IoError/DataError naming the file and line.
std::vector<SplitEntry> ReadSplitFile(const std::string& path);

}  // namespace d3vo

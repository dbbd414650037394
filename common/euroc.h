// EuRoC MAV (ASL layout) reader with stereo rectification of the radial-tangential pair.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "common/dataset.h"

namespace d3vo {

// One camera's sensor.yaml.
struct EurocCameraInfo {
  SE3 body_from_cam;                      // T_BS.
  int width = 0, height = 0;              // resolution.
  double fx = 0, fy = 0, cx = 0, cy = 0;  // intrinsics [fu, fv, cu, cv].
  Vec4 distortion = Vec4::Zero();         // radial-tangential [k1, k2, p1, p2].
  double rate_hz = 0;

  // Accepts files with and without a leading "%YAML:1.0" line. Throws IoError/CalibrationError
  // naming the file and field.
  static EurocCameraInfo Read(const std::string& path);
};

class EurocSequence : public StereoDataset {
 public:
  // `folder` is the mav0 folder or the folder holding it.
  explicit EurocSequence(const std::string& folder);
  ~EurocSequence() override;

  std::string layout() const override { return "euroc"; }
  std::string root() const override { return root_; }
  size_t NumFrames() const override { return timestamps_ns_.size(); }
  double Timestamp(size_t frame) const override;
  StereoRig Rig() const override { return rig_; }
  std::string ImagePath(size_t frame, Side side) const override;
  GreyImage ReadGrey(size_t frame, Side side) const override;
  RgbImage ReadRgb(size_t frame, Side side) const override;
  // The Vicon/Leica ground truth (state_groundtruth_estimate0) interpolated at the image
  // timestamps and moved to the rectified left camera. Frames outside its time span get no pose,
  // so the result may be shorter than NumFrames(); match by timestamp.
  std::optional<Trajectory> GroundTruth() const override;

  long long TimestampNs(size_t frame) const { return timestamps_ns_[frame]; }
  const EurocCameraInfo& camera_info(Side side) const { return side == Side::kLeft ? cam0_ : cam1_; }
  // Unrectified cam0 from rectified left camera (the rectifying rotation R1^T).
  const SE3& cam0_from_rect() const { return cam0_from_rect_; }
  // Rectifies a raw grey image of `side` (the size of the sensor).
  GreyImage Rectify(const GreyImage& raw, Side side) const;

 private:
  struct Maps;
  std::string root_;  // The mav0 folder.
  EurocCameraInfo cam0_, cam1_;
  std::vector<long long> timestamps_ns_;
  std::vector<std::string> left_files_, right_files_;
  StereoRig rig_;
  SE3 cam0_from_rect_;
  std::unique_ptr<Maps> maps_;
};

}  // namespace d3vo

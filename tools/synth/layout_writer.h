// Writes a SyntheticSequence in the published layouts of KITTI raw, KITTI odometry and EuRoC, plus
// the exact ground truth (SyntheticGroundTruth) beside the images.
#pragma once

#include <string>
#include <vector>

#include "common/config.h"
#include "common/kitti.h"
#include "tools/synth/sequence.h"

namespace d3vo {

class LayoutWriter {
 public:
  // `root` is the output folder (created by the caller).
  LayoutWriter(const SyntheticSequence& sequence, const std::string& root);

  DatasetLayout layout() const { return layout_; }
  // The folder that OpenDataset() opens (the drive, sequence or mav0 folder).
  std::string DatasetFolder() const;
  std::string GroundTruthFolder() const;
  // Split files (kitti-raw only; empty otherwise).
  std::string SplitsFolder() const;
  // The timestamp the dataset's reader reports for `frame`, seconds.
  double Timestamp(size_t frame) const;

  // Calibration, timestamps, trajectories, exposures and split files: everything but the frames.
  void WriteSequenceFiles() const;
  // Images, ground-truth depth and (kitti-raw) the velodyne scan of one frame. Thread-safe for
  // different frames.
  void WriteFrame(const SyntheticFrame& frame) const;
  // The frame's velodyne scan in the sensor frame (kitti-raw calibration).
  Eigen::Matrix4Xf Scan(size_t frame) const;
  const KittiRawCalibration& kitti_calibration() const { return calibration_; }

  // Poses of the left camera relative to the first frame's, with the layout's timestamps.
  Trajectory LeftPoses() const;

 private:
  std::string ImagePath(size_t frame, Side side) const;
  void WriteKittiRawFiles() const;
  void WriteKittiOdometryFiles() const;
  void WriteEurocFiles() const;

  const SyntheticSequence& sequence_;
  std::string root_;
  DatasetLayout layout_;
  KittiRawCalibration calibration_;  // The rig as KITTI's files describe it (also used for odometry).
  SE3 body_from_cam0_;               // EuRoC: T_BS of cam0.
};

}  // namespace d3vo

// The common view of a rectified stereo video that every reader provides (KITTI raw, KITTI
// odometry, EuRoC, and the same layouts written by `d3vo synth`), and layout detection.
#pragma once

#include <array>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "common/camera.h"
#include "common/config.h"
#include "common/image.h"
#include "common/trajectory.h"

namespace d3vo {

enum class Side { kLeft, kRight };
const char* SideName(Side side);

class StereoDataset {
 public:
  virtual ~StereoDataset() = default;

  // "kitti-raw" | "kitti-odometry" | "euroc".
  virtual std::string layout() const = 0;
  // The folder it was opened from.
  virtual std::string root() const = 0;
  virtual size_t NumFrames() const = 0;
  // Seconds, strictly increasing.
  virtual double Timestamp(size_t frame) const = 0;
  // The rectified stereo rig the images are delivered in.
  virtual StereoRig Rig() const = 0;
  // Path of the image file on disk (before any rectification).
  virtual std::string ImagePath(size_t frame, Side side) const = 0;
  // Whether the image exists on disk (some samples have fewer right images).
  virtual bool HasImage(size_t frame, Side side) const;
  // Rectified images: grey in [0, 255], RGB in [0, 1]. Throw IoError naming the file when it is
  // missing or corrupt and DataError when its size differs from the rig's.
  virtual GreyImage ReadGrey(size_t frame, Side side) const;
  virtual RgbImage ReadRgb(size_t frame, Side side) const;
  // Ground-truth world_from_left_camera for every frame, when the dataset has it.
  virtual std::optional<Trajectory> GroundTruth() const = 0;

 protected:
  void CheckFrame(size_t frame) const;
};

// Per-pixel surface flags that `d3vo synth` writes (ground_truth/flags_left|right/NNNNNN.png, 8-bit,
// a bit set per property of the surface the pixel's centre ray hits): where a network's depth or
// the photometric model is expected to fail.
constexpr int kMirrorFlag = 1;     // A mirror-like (reflective) surface: the image shows another place.
constexpr int kSpecularFlag = 2;   // View-dependent highlights.
constexpr int kMovingFlag = 4;     // A moving object.
constexpr int kSaturatedFlag = 8;  // The observed grey value is clipped at 255.

// Ground truth that `d3vo synth` writes into `<sequence>/ground_truth/` beside the usual layout.
struct FrameExposure {
  // Observed intensity = gain * scene intensity + bias (intensities in [0, 255]).
  double left_gain = 1, left_bias = 0, right_gain = 1, right_bias = 0;
};

class SyntheticGroundTruth {
 public:
  static constexpr const char* kFolder = "ground_truth";

  // Reads `<folder>` (validating poses_left.txt, exposure.csv and the depth folders).
  explicit SyntheticGroundTruth(const std::string& folder);
  static bool ExistsIn(const std::string& sequence_root);

  size_t NumFrames() const { return poses_.size(); }
  const Trajectory& poses() const { return poses_; }
  const std::vector<FrameExposure>& exposures() const { return exposures_; }
  // Exact float depth (z, metres; 0 = none) of the frame's left or right image.
  GreyImage ReadDepth(size_t frame, Side side) const;
  std::string DepthPath(size_t frame, Side side, const std::string& extension) const;
  // The frame's surface flags (k*Flag bits as float values), or an empty image for renders that
  // predate them.
  GreyImage ReadFlags(size_t frame, Side side) const;

  // Writers used by the renderer. Depth is written as .pfm (exact) and .png (KITTI 16-bit).
  static void WriteDepth(const std::string& folder, size_t frame, Side side, const GreyImage& depth,
                         int png_compression = -1);
  static void WriteFlags(const std::string& folder, size_t frame, Side side, const GreyImage& flags,
                         int png_compression = -1);
  static void WritePosesAndExposures(const std::string& folder, const Trajectory& poses,
                                     const std::vector<FrameExposure>& exposures);

 private:
  std::string folder_;
  Trajectory poses_;
  std::vector<FrameExposure> exposures_;
};

// `d3vo synth` keeps this file in --out and in the dataset folder while it writes; a folder that
// still holds it is an interrupted render, which OpenDataset refuses (IoError "incomplete render").
constexpr const char* kRenderInProgressMarker = "RENDER_IN_PROGRESS.json";

// A dataset folder's layout: auto (decided from the folder's content), kitti-raw (a
// DATE/DATE_drive_XXXX_sync folder), kitti-odometry (sequences/NN) or euroc (a folder that is or
// holds mav0). A new reader: its class, a value here and its line in OpenDataset.
enum class DatasetLayout { kAuto, kKittiRaw, kKittiOdometry, kEuroc };
constexpr std::array<EnumChoice<DatasetLayout>, 4> EnumChoices(DatasetLayout) {
  return {{{DatasetLayout::kAuto, "auto"},
           {DatasetLayout::kKittiRaw, "kitti-raw"},
           {DatasetLayout::kKittiOdometry, "kitti-odometry"},
           {DatasetLayout::kEuroc, "euroc"}}};
}

// Opens a dataset folder in `layout`. Throws IoError when the folder is missing or matches no
// layout, naming what was looked for, and when it is an incomplete render.
std::unique_ptr<StereoDataset> OpenDataset(const std::string& path, DatasetLayout layout = DatasetLayout::kAuto);

// The synthetic ground truth of an opened dataset, if its folder holds one.
std::optional<SyntheticGroundTruth> OpenSyntheticGroundTruth(const StereoDataset& dataset);

}  // namespace d3vo

#include "common/dataset.h"

#include <algorithm>
#include <filesystem>
#include <sstream>

#include "common/error.h"
#include "common/euroc.h"
#include "common/files.h"
#include "common/image_io.h"
#include "common/kitti.h"
#include "common/logging.h"

namespace d3vo {
namespace fs = std::filesystem;

const char* SideName(Side side) { return side == Side::kLeft ? "left" : "right"; }

void StereoDataset::CheckFrame(size_t frame) const {
  D3VO_CHECK_AS(DataError, frame < NumFrames(),
                "frame " << frame << " is out of range: " << root() << " has " << NumFrames() << " frames");
}

bool StereoDataset::HasImage(size_t frame, Side side) const {
  std::error_code ec;
  return frame < NumFrames() && fs::is_regular_file(ImagePath(frame, side), ec);
}

GreyImage StereoDataset::ReadGrey(size_t frame, Side side) const {
  const std::string path = ImagePath(frame, side);
  GreyImage image = ::d3vo::ReadGrey(path);
  CheckImageSize(image, Rig().left().width(), Rig().left().height(), path);
  return image;
}

RgbImage StereoDataset::ReadRgb(size_t frame, Side side) const {
  const std::string path = ImagePath(frame, side);
  RgbImage image = ::d3vo::ReadRgb(path);
  CheckImageSize(image, Rig().left().width(), Rig().left().height(), path);
  return image;
}

// ---------------------------------------------------------------- SyntheticGroundTruth

namespace {
const char* kExposureHeader = "frame,left_gain,left_bias,right_gain,right_bias";
std::string FrameFileName(size_t frame, const std::string& extension) {
  std::ostringstream name;
  name << std::setw(6) << std::setfill('0') << frame << extension;
  return name.str();
}
std::string DepthFolder(Side side) { return side == Side::kLeft ? "depth_left" : "depth_right"; }
}  // namespace

SyntheticGroundTruth::SyntheticGroundTruth(const std::string& folder) : folder_(folder) {
  RequireDirectory(folder, "synthetic ground-truth folder");
  poses_ = ReadKittiTrajectory((fs::path(folder) / "poses_left.txt").string());
  const std::string times_path = (fs::path(folder) / "times.txt").string();
  const std::vector<double> times = ReadTimestamps(times_path);
  D3VO_CHECK_AS(DataError, times.size() == poses_.size(),
                times_path << " has " << times.size() << " timestamps for " << poses_.size() << " poses");
  for (size_t i = 0; i < times.size(); ++i) poses_[i].timestamp = times[i];

  const std::string exposure_path = (fs::path(folder) / "exposure.csv").string();
  const std::vector<TextLine> lines = ReadTextLines(exposure_path);
  D3VO_CHECK_AS(DataError, !lines.empty() && Trim(lines[0].text) == kExposureHeader,
                exposure_path << " line 1: expected the header '" << kExposureHeader << "'");
  for (size_t i = 1; i < lines.size(); ++i) {
    if (Trim(lines[i].text).empty()) continue;
    const std::vector<std::string> f = SplitFields(lines[i].text, ',');
    D3VO_CHECK_AS(DataError, f.size() == 5,
                  exposure_path << " line " << lines[i].number << ": " << f.size() << " columns, expected 5");
    const long long frame = ParseInteger(f[0], exposure_path, lines[i].number, "frame");
    D3VO_CHECK_AS(
        DataError, frame == static_cast<long long>(exposures_.size()),
        exposure_path << " line " << lines[i].number << ": frame " << frame << ", expected " << exposures_.size());
    FrameExposure e;
    e.left_gain = ParseDouble(f[1], exposure_path, lines[i].number, "left_gain");
    e.left_bias = ParseDouble(f[2], exposure_path, lines[i].number, "left_bias");
    e.right_gain = ParseDouble(f[3], exposure_path, lines[i].number, "right_gain");
    e.right_bias = ParseDouble(f[4], exposure_path, lines[i].number, "right_bias");
    exposures_.push_back(e);
  }
  D3VO_CHECK_AS(DataError, exposures_.size() == poses_.size(),
                exposure_path << " has " << exposures_.size() << " frames for " << poses_.size() << " poses");
  RequireDirectory((fs::path(folder) / DepthFolder(Side::kLeft)).string(), "ground-truth depth folder");
}

bool SyntheticGroundTruth::ExistsIn(const std::string& sequence_root) {
  std::error_code ec;
  return fs::is_directory(fs::path(sequence_root) / kFolder, ec);
}

std::string SyntheticGroundTruth::DepthPath(size_t frame, Side side, const std::string& extension) const {
  return (fs::path(folder_) / DepthFolder(side) / FrameFileName(frame, extension)).string();
}

GreyImage SyntheticGroundTruth::ReadDepth(size_t frame, Side side) const {
  D3VO_CHECK_AS(
      DataError, frame < NumFrames(),
      "ground-truth frame " << frame << " is out of range (" << NumFrames() << " frames in " << folder_ << ")");
  return ReadPfm(DepthPath(frame, side, ".pfm"));
}

namespace {
const char* FlagsFolder(Side side) { return side == Side::kLeft ? "flags_left" : "flags_right"; }
}  // namespace

GreyImage SyntheticGroundTruth::ReadFlags(size_t frame, Side side) const {
  D3VO_CHECK_AS(
      DataError, frame < NumFrames(),
      "ground-truth frame " << frame << " is out of range (" << NumFrames() << " frames in " << folder_ << ")");
  const std::string path = (fs::path(folder_) / FlagsFolder(side) / FrameFileName(frame, ".png")).string();
  std::error_code ec;
  if (!fs::exists(path, ec)) return GreyImage();
  return ReadGrey(path);
}

void SyntheticGroundTruth::WriteFlags(const std::string& folder, size_t frame, Side side, const GreyImage& flags,
                                      int png_compression) {
  const fs::path dir = fs::path(folder) / FlagsFolder(side);
  CreateDirectories(dir.string());
  WriteGrey((dir / FrameFileName(frame, ".png")).string(), flags, false, png_compression);
}

void SyntheticGroundTruth::WriteDepth(const std::string& folder, size_t frame, Side side, const GreyImage& depth,
                                      int png_compression) {
  const fs::path dir = fs::path(folder) / DepthFolder(side);
  CreateDirectories(dir.string());
  WritePfm((dir / FrameFileName(frame, ".pfm")).string(), depth);
  WriteDepthPng((dir / FrameFileName(frame, ".png")).string(), depth, png_compression);
}

void SyntheticGroundTruth::WritePosesAndExposures(const std::string& folder, const Trajectory& poses,
                                                  const std::vector<FrameExposure>& exposures) {
  D3VO_CHECK(poses.size() == exposures.size(), poses.size() << " poses vs " << exposures.size() << " exposures");
  CreateDirectories(folder);
  WriteKittiTrajectory((fs::path(folder) / "poses_left.txt").string(), poses);
  std::ostringstream times;
  times << std::setprecision(17);
  for (const StampedPose& p : poses) times << p.timestamp << '\n';
  WriteFileAtomically((fs::path(folder) / "times.txt").string(), times.str());
  std::ostringstream csv;
  csv << kExposureHeader << '\n' << std::setprecision(9);
  for (size_t i = 0; i < exposures.size(); ++i) {
    const FrameExposure& e = exposures[i];
    csv << i << ',' << e.left_gain << ',' << e.left_bias << ',' << e.right_gain << ',' << e.right_bias << '\n';
  }
  WriteFileAtomically((fs::path(folder) / "exposure.csv").string(), csv.str());
}

// ---------------------------------------------------------------- OpenDataset

namespace {

// A folder above one sequence: a KITTI odometry root (sequences/NN), a KITTI raw date folder
// (DATE_drive_NNNN_sync) or the folder above that, as downloaded or written by `d3vo synth`. Returns the sequence
// folder when there is exactly one; throws naming them when there are several; "" otherwise.
std::string SingleSequenceBelow(const fs::path& folder) {
  std::vector<std::string> found;
  std::error_code ec;
  if (fs::is_directory(folder / "sequences", ec)) {
    for (const auto& e : fs::directory_iterator(folder / "sequences", ec)) {
      if (e.is_directory() && fs::exists(e.path() / "calib.txt")) found.push_back(e.path().string());
    }
  }
  const auto add_drives_in = [&](const fs::path& dir) {
    std::error_code ec2;
    for (const auto& e : fs::directory_iterator(dir, ec2)) {
      const std::string name = e.path().filename().string();
      if (e.is_directory() && name.find("_drive_") != std::string::npos &&
          (fs::exists(e.path() / "image_02") || fs::exists(e.path() / "image_00"))) {
        found.push_back(e.path().string());
      }
    }
  };
  add_drives_in(folder);
  if (found.empty()) {  // A KITTI raw root: DATE/DATE_drive_NNNN_sync (what `d3vo synth` writes).
    for (const auto& e : fs::directory_iterator(folder, ec)) {
      const std::string name = e.path().filename().string();
      if (e.is_directory() && !e.is_symlink() && name.size() == 10 && name[4] == '_' && name[7] == '_') {
        add_drives_in(e.path());
      }
    }
  }
  std::sort(found.begin(), found.end());
  if (found.size() > 1) {
    std::ostringstream list;
    for (const std::string& f : found) list << "\n  " << f;
    D3VO_THROW(IoError, "dataset folder " << folder.string() << " holds " << found.size()
                                          << " sequences; name one of them:" << list.str());
  }
  return found.empty() ? "" : found.front();
}

}  // namespace

std::unique_ptr<StereoDataset> OpenDataset(const std::string& path, DatasetLayout layout) {
  RequireDirectory(path, "dataset folder");
  const fs::path folder(path);
  std::error_code ec;
  const auto has = [&](const char* name) { return fs::exists(folder / name, ec); };
  for (const fs::path& marker : {folder / kRenderInProgressMarker, folder / "mav0" / kRenderInProgressMarker}) {
    D3VO_CHECK_AS(IoError, !fs::exists(marker, ec),
                  "dataset folder " << path << " is an incomplete render: `d3vo synth` did not finish writing it ("
                                    << marker.string() << " is still there); render it again with --force");
  }
  if (!has("mav0") && folder.filename() != "mav0" && !has("calib.txt") && !has("image_02") && !has("image_00")) {
    const std::string below = SingleSequenceBelow(folder);
    if (!below.empty()) {
      D3VO_LOG(Info) << "using the sequence " << below;
      return OpenDataset(below, layout);
    }
  }
  DatasetLayout chosen = layout;
  if (layout == DatasetLayout::kAuto) {
    if (folder.filename() == "mav0" || has("mav0")) {
      chosen = DatasetLayout::kEuroc;
    } else if (has("calib.txt") && (has("image_0") || has("image_2"))) {
      chosen = DatasetLayout::kKittiOdometry;
    } else if (!has("calib.txt") && (has("image_0") || has("image_2"))) {
      D3VO_THROW(IoError, "dataset folder " << path << " looks like a KITTI odometry sequence (image_0/ or image_2/) "
                                            << "but has no calib.txt (" << (folder / "calib.txt").string()
                                            << " is missing)");
    } else if (has("image_02") || has("image_00")) {
      chosen = DatasetLayout::kKittiRaw;
    } else {
      D3VO_THROW(IoError, "dataset folder " << path
                                            << " matches no known layout: expected a KITTI raw drive "
                                               "(image_02/, image_03/), a KITTI odometry sequence (calib.txt, image_0/ "
                                               "or image_2/) or EuRoC (mav0/)");
    }
  }
  switch (chosen) {
    case DatasetLayout::kEuroc:
      return std::make_unique<EurocSequence>(path);
    case DatasetLayout::kKittiOdometry:
      return std::make_unique<KittiOdometrySequence>(path);
    case DatasetLayout::kKittiRaw:
      return std::make_unique<KittiRawDrive>(path, has("image_02") ? "colour" : "grey");
    case DatasetLayout::kAuto:
      break;
  }
  D3VO_THROW(InternalError, "dataset layout " << EnumName(chosen) << " has no reader");
}

std::optional<SyntheticGroundTruth> OpenSyntheticGroundTruth(const StereoDataset& dataset) {
  if (!SyntheticGroundTruth::ExistsIn(dataset.root())) return std::nullopt;
  return SyntheticGroundTruth((fs::path(dataset.root()) / SyntheticGroundTruth::kFolder).string());
}

}  // namespace d3vo

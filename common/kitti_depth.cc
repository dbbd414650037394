#include "common/kitti_depth.h"

#include <algorithm>
#include <cfenv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <unordered_map>

#include "common/error.h"
#include "common/files.h"

namespace d3vo {

GreyImage VelodyneDepthMap(const Eigen::Matrix4Xf& scan, const KittiRawCalibration& calibration, int camera,
                           VelodyneDuplicates duplicates) {
  D3VO_CHECK_AS(DataError, camera >= 0 && camera <= 3, "KITTI camera " << camera << ", expected 0..3");
  const Vec2 size = calibration.image_size[camera];
  const int width = static_cast<int>(size.x()), height = static_cast<int>(size.y());
  // As the standard export: the projection in double from the calibration files' own numbers.
  const Mat34 projection = calibration.VeloToImageRaw(camera);
  GreyImage depth(width, height, 0.0f);
  // std::nearbyint rounds half to even in the default rounding mode, as numpy's round.
  D3VO_CHECK(std::fegetround() == FE_TONEAREST, "the floating-point rounding mode was changed");
  // The published rule's groups by its index: the first point's pixel, the smallest depth, the count.
  struct Group {
    int x = 0, y = 0;
    float smallest = 0;
    int count = 0;
  };
  std::unordered_map<long long, Group> groups;
  for (Eigen::Index k = 0; k < scan.cols(); ++k) {
    const double x = scan(0, k), y = scan(1, k), z = scan(2, k);
    if (!(x >= 0)) continue;  // Behind the sensor (or NaN).
    const Eigen::Vector3d p = projection * Eigen::Vector4d(x, y, z, 1.0);
    const double u = std::nearbyint(p.x() / p.z()) - 1, v = std::nearbyint(p.y() / p.z()) - 1;
    if (!(u >= 0 && v >= 0 && u < width && v < height)) continue;
    const int column = static_cast<int>(u), row = static_cast<int>(v);
    float& d = depth.at(column, row);
    const float value = static_cast<float>(x);
    if (duplicates == VelodyneDuplicates::kNearest) {
      if (d == 0 || value < d) d = value;
      continue;
    }
    d = value;  // The last point of the pixel, as numpy's assignment with repeated indices leaves it.
    Group& g = groups[static_cast<long long>(row) * (width - 1) + column - 1];
    if (g.count++ == 0) {
      g.x = column, g.y = row, g.smallest = value;
    } else {
      g.smallest = std::min(g.smallest, value);
    }
  }
  for (const auto& [index, g] : groups) {
    if (g.count > 1) depth.at(g.x, g.y) = g.smallest;
  }
  // The export then zeroes negative depths; velodyne x >= 0 leaves none, and x = 0 reads as "none".
  return depth;
}

std::string SplitEntryVelodynePath(const std::string& raw_root, const SplitEntry& entry) {
  char name[32];
  std::snprintf(name, sizeof(name), "%010ld.bin", entry.frame);
  return (std::filesystem::path(raw_root) / entry.folder / "velodyne_points" / "data" / name).string();
}

GreyImage SplitEntryGroundTruth(const std::string& raw_root, const SplitEntry& entry,
                                std::map<std::string, KittiRawCalibration>* calibrations,
                                VelodyneDuplicates duplicates) {
  const std::filesystem::path drive = std::filesystem::path(raw_root) / entry.folder;
  const std::string date_folder = drive.parent_path().string();
  auto found = calibrations->find(date_folder);
  if (found == calibrations->end()) {
    found = calibrations->emplace(date_folder, KittiRawCalibration::Read(date_folder)).first;
  }
  const std::string scan_path = SplitEntryVelodynePath(raw_root, entry);
  D3VO_CHECK_AS(IoError, std::filesystem::is_regular_file(scan_path),
                "split entry '" << entry.folder << " " << entry.frame << " " << (entry.side == Side::kLeft ? "l" : "r")
                                << "': no velodyne scan " << scan_path);
  return VelodyneDepthMap(ReadVelodyneScan(scan_path), found->second, entry.side == Side::kLeft ? 2 : 3, duplicates);
}

CropBounds GargCrop(int width, int height) {
  D3VO_CHECK_AS(DataError, width > 0 && height > 0, "Garg crop of a " << width << "x" << height << " image");
  // numpy's astype(np.int32) truncates towards zero.
  CropBounds c;
  c.top = static_cast<int>(0.40810811 * height);
  c.bottom = static_cast<int>(0.99189189 * height);
  c.left = static_cast<int>(0.03594771 * width);
  c.right = static_cast<int>(0.96405229 * width);
  return c;
}

GreyImage CropMask(int width, int height, const CropBounds& crop) {
  GreyImage mask(width, height, 0.0f);
  for (int y = std::max(0, crop.top); y < std::min(height, crop.bottom); ++y)
    for (int x = std::max(0, crop.left); x < std::min(width, crop.right); ++x) mask.at(x, y) = 1.0f;
  return mask;
}

}  // namespace d3vo

// The KITTI depth benchmark's ground truth from raw velodyne scans, built exactly as the standard
// evaluation of the depth literature does (Eigen et al.'s split as exported by Monodepth2's
// export_gt_depth.py): points projected with P_rect_0i * R_rect_00 * [R|T]_velo_to_cam, the
// velodyne-depth convention, MATLAB's 1-based rounding, nearest point per pixel; and the Garg crop.
#pragma once

#include <Eigen/Core>

#include <map>
#include <string>

#include "common/config.h"
#include "common/image.h"
#include "common/kitti.h"

namespace d3vo {

// Where several points land on one pixel.
enum class VelodyneDuplicates {
  // As the published ground truth (Monodepth2's generate_depth_map and the gt_depths.npz that the
  // literature's Eigen-split figures are computed on): each pixel first takes the last of its points;
  // then points are grouped by the index row * (W - 1) + col - 1 (its sub2ind, which should have
  // been row * W + col), and each group of two or more sets the pixel of its first point to the
  // group's smallest depth. Almost always that is the nearest point per pixel, but the index makes
  // pixel (0, row) collide with (W - 1, row - 1): there a pixel can take its neighbour's depth, and
  // the other keeps its last point.
  kAsPublished,
  // The nearest point per pixel, everywhere (what the export meant).
  kNearest,
};
constexpr std::array<EnumChoice<VelodyneDuplicates>, 2> EnumChoices(VelodyneDuplicates) {
  return {{{VelodyneDuplicates::kAsPublished, "as_published"}, {VelodyneDuplicates::kNearest, "nearest"}}};
}

// The depth map of rectified camera `camera` (0..3) at its S_rect size from one scan (columns x, y,
// z, reflectance in the velodyne frame):
// - points with velodyne x < 0 (behind the sensor) are dropped;
// - (u, v, w) = P_rect_0i R_rect_00 [R|T] (x, y, z, 1), pixel = (round(u / w) - 1, round(v / w) - 1)
//   with round-half-to-even (numpy's), kept when inside the image;
// - the depth stored is the point's velodyne x (the standard export's `vel_depth`); several points
//   on one pixel as `duplicates` says; 0 = no ground truth.
GreyImage VelodyneDepthMap(const Eigen::Matrix4Xf& scan, const KittiRawCalibration& calibration, int camera,
                           VelodyneDuplicates duplicates = VelodyneDuplicates::kAsPublished);

// The ground truth of one split entry ("2011_09_26/2011_09_26_drive_0002_sync 0000000069 l") under a
// KITTI raw root (the folder holding the date folders): its velodyne scan
// ROOT/FOLDER/velodyne_points/data/FRAME.bin projected into camera 2 (l) or 3 (r) with the date
// folder's calibration (read once into `calibrations`). Throws IoError naming the entry and the
// missing file, CalibrationError for a bad calibration.
GreyImage SplitEntryGroundTruth(const std::string& raw_root, const SplitEntry& entry,
                                std::map<std::string, KittiRawCalibration>* calibrations,
                                VelodyneDuplicates duplicates = VelodyneDuplicates::kAsPublished);
// ROOT/FOLDER/velodyne_points/data/FRAME.bin of a split entry.
std::string SplitEntryVelodynePath(const std::string& raw_root, const SplitEntry& entry);

// The crop of Garg et al. used by every KITTI Eigen-split table: rows [top, bottom), columns
// [left, right) of a width x height ground-truth map (fractions 0.40810811, 0.99189189 of the
// height and 0.03594771, 0.96405229 of the width, truncated).
struct CropBounds {
  int top = 0, bottom = 0, left = 0, right = 0;
};
CropBounds GargCrop(int width, int height);
// 1 inside the crop, 0 outside.
GreyImage CropMask(int width, int height, const CropBounds& crop);

}  // namespace d3vo

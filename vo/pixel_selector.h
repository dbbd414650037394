// Gradient-adaptive pixel selection (after DSO): thresholds follow the local gradient statistics of
// 32x32 regions, one pixel per block (the strongest along a block-specific direction), with
// coarser blocks and lower thresholds where nothing passes, and a block size adapted until about
// the wanted number of points is found. Points spread over the image; at least
// `border` pixels from its edge.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/lie.h"
#include "vo/frame.h"

namespace d3vo {

struct PixelSelectorOptions {
  int target_points = 2000;       // Wanted number of points.
  int region_size = 32;           // Region of the gradient statistics, pixels.
  double threshold_offset = 7.0;  // Gradient threshold above the region's median |grad I|, grey levels.
  double coarse_factor = 0.75;    // Threshold scale for each coarser block size tried.
  int border = 4;                 // Minimum distance from the image edge (pattern + interpolation).
  uint64_t seed = 1;              // Block directions and subsampling.

  template <class V>
  void VisitFields(V& v) {
    v("target_points", target_points);
    v("region_size", region_size);
    v("threshold_offset", threshold_offset);
    v("coarse_factor", coarse_factor);
    v("border", border);
    v("seed", seed);
  }
  void Check(const std::string& prefix) const;
};

struct SelectedPixel {
  Vec2 uv = Vec2::Zero();  // Level-0 pixel (integer coordinates).
  int block_level = 0;     // 0: passed at the finest block size; 1, 2: found in a coarser block.
  float gradient = 0.0f;   // |grad I| there.
};

std::vector<SelectedPixel> SelectPixels(const Frame& frame, const PixelSelectorOptions& options);

}  // namespace d3vo

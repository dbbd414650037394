// Colour maps a person can look at (depth, uncertainty, errors), shared by synth, infer and
// the depth evaluation.
#pragma once

#include <vector>

#include "common/image.h"

namespace d3vo {

// Values in [0, top] (clamped) on a dark-violet-to-yellow ramp; pixels with value <= 0 when
// `zero_is_empty` stay black.
RgbImage ColourMap(const GreyImage& values, float top, bool zero_is_empty = true);
// Depth coloured by inverse depth (near = bright), scaled to the 95th percentile of the image's.
RgbImage ColourizeDepth(const GreyImage& depth);
// Images of one height placed left to right (a 4-pixel black gap between them).
RgbImage SideBySide(const std::vector<RgbImage>& images);

}  // namespace d3vo

#include "vo/virtual_stereo.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "common/error.h"

namespace d3vo {

std::shared_ptr<const VirtualStereoImage> MakeVirtualStereoImage(const GradientImage& left,
                                                                 const GreyImage& right_depth, double fx,
                                                                 double baseline) {
  D3VO_CHECK_AS(DataError, right_depth.width() == left.width() && right_depth.height() == left.height(),
                "the predicted right depth is " << right_depth.width() << "x" << right_depth.height() << ", the image "
                                                << left.width() << "x" << left.height());
  D3VO_CHECK_AS(DataError, fx > 0 && baseline > 0,
                "virtual stereo needs fx > 0 and a baseline > 0 (" << baseline << ")");
  const int w = left.width(), h = left.height();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  GreyImage intensity(w, h, nan);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const float z = right_depth.at(x, y);
      if (!(z > 0) || !std::isfinite(z)) continue;
      // The right pixel (x, y) shows the point the left camera sees f_x b / z further right.
      const double u = x + fx * baseline / z;
      Vec3f sample;
      if (SampleIntensityAndGradient(left, u, y, &sample)) intensity.at(x, y) = sample[0];
    }
  }
  auto out = std::make_shared<VirtualStereoImage>();
  out->fx_baseline = fx * baseline;
  out->image = GradientImage(w, h, nan);
  for (int y = 1; y + 1 < h; ++y) {
    for (int x = 1; x + 1 < w; ++x) {
      out->image.at(x, y, 0) = intensity.at(x, y);
      // Central differences; NaN wherever a neighbour is unknown (so is every lookup near it).
      out->image.at(x, y, 1) = 0.5f * (intensity.at(x + 1, y) - intensity.at(x - 1, y));
      out->image.at(x, y, 2) = 0.5f * (intensity.at(x, y + 1) - intensity.at(x, y - 1));
    }
  }
  return out;
}

double RightToLeftDepthScale(const GreyImage& left_depth, const GreyImage& right_depth, double fx, double baseline,
                             int stride) {
  D3VO_CHECK_AS(DataError, right_depth.width() == left_depth.width() && right_depth.height() == left_depth.height(),
                "the right depth is " << right_depth.width() << "x" << right_depth.height() << ", the left "
                                      << left_depth.width() << "x" << left_depth.height());
  std::vector<float> ratios;
  const int w = left_depth.width(), h = left_depth.height();
  for (int y = 0; y < h; y += stride) {
    for (int x = 0; x < w; x += stride) {
      const float z = left_depth.at(x, y);
      if (!(z > 0) || !std::isfinite(z)) continue;
      const long u = std::lround(x - fx * baseline / z);
      if (u < 0 || u >= w) continue;
      const float zr = right_depth.at(static_cast<int>(u), y);
      if (zr > 0 && std::isfinite(zr)) ratios.push_back(z / zr);
    }
  }
  if (ratios.empty()) return 0.0;
  std::nth_element(ratios.begin(), ratios.begin() + static_cast<long>(ratios.size() / 2), ratios.end());
  return ratios[ratios.size() / 2];
}

}  // namespace d3vo

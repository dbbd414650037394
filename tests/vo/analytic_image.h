// A smooth test image with a closed-form value everywhere, so that image gradients from central
// differences match the derivative of the interpolated image and Jacobians can be checked
// against finite differences without interpolation error hiding a sign.
#pragma once

#include <cmath>

#include "common/image.h"

namespace d3vo::testing {

inline double AnalyticIntensity(double x, double y, double phase = 0.3) {
  return 128.0 + 60.0 * std::sin(0.07 * x + phase) * std::cos(0.05 * y) + 30.0 * std::sin(0.02 * x + 0.04 * y + 1.0);
}

inline GreyImage AnalyticImage(int w, int h, double phase = 0.3) {
  GreyImage image(w, h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) image.at(x, y) = static_cast<float>(AnalyticIntensity(x, y, phase));
  return image;
}

}  // namespace d3vo::testing

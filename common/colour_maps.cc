#include "common/colour_maps.h"

#include <algorithm>
#include <cmath>
#include <vector>

namespace d3vo {

RgbImage ColourMap(const GreyImage& values, float top, bool zero_is_empty) {
  static const float kStops[6][3] = {{0.05f, 0.03f, 0.2f}, {0.3f, 0.07f, 0.5f},  {0.7f, 0.15f, 0.45f},
                                     {0.95f, 0.4f, 0.25f}, {0.99f, 0.75f, 0.2f}, {0.99f, 0.99f, 0.6f}};
  RgbImage out(values.width(), values.height());
  const float scale = top > 0 ? 1.0f / top : 0.0f;
  for (int y = 0; y < values.height(); ++y) {
    for (int x = 0; x < values.width(); ++x) {
      const float value = values.at(x, y);
      if (!(value > 0) && zero_is_empty) continue;
      const float v = std::clamp(std::isfinite(value) ? value * scale : 1.0f, 0.0f, 1.0f) * 5.0f;
      const int k = std::min(static_cast<int>(v), 4);
      const float t = v - static_cast<float>(k);
      for (int c = 0; c < 3; ++c) out.at(x, y, c) = kStops[k][c] * (1 - t) + kStops[k + 1][c] * t;
    }
  }
  return out;
}

RgbImage ColourizeDepth(const GreyImage& depth) {
  GreyImage inverse(depth.width(), depth.height());
  std::vector<float> values;
  for (int i = 0; i < depth.width() * depth.height(); ++i) {
    if (depth.data()[i] > 0) values.push_back(inverse.data()[i] = 1.0f / depth.data()[i]);
  }
  float top = 1.0f;
  if (!values.empty()) {
    std::nth_element(values.begin(), values.begin() + static_cast<long>(values.size() * 95 / 100), values.end());
    top = values[values.size() * 95 / 100];
  }
  return ColourMap(inverse, top);
}

RgbImage SideBySide(const std::vector<RgbImage>& images) {
  constexpr int kGap = 4;
  int width = 0, height = images.empty() ? 0 : images.front().height();
  for (const RgbImage& image : images) {
    D3VO_CHECK_AS(DataError, image.height() == height, "SideBySide: images of different heights");
    width += image.width();
  }
  if (!images.empty()) width += kGap * static_cast<int>(images.size() - 1);
  RgbImage out(width, height);
  int x0 = 0;
  for (const RgbImage& image : images) {
    for (int y = 0; y < height; ++y) std::copy(image.row(y), image.row(y) + image.width() * 3, out.row(y) + x0 * 3);
    x0 += image.width() + kGap;
  }
  return out;
}

}  // namespace d3vo

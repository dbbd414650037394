#include "common/image.h"

#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace d3vo {

GreyImage Downsample2x(const GreyImage& image) {
  GreyImage out(image.width() / 2, image.height() / 2);
  for (int y = 0; y < out.height(); ++y) {
    const float* r0 = image.row(2 * y);
    const float* r1 = image.row(2 * y + 1);
    float* dst = out.row(y);
    for (int x = 0; x < out.width(); ++x) {
      dst[x] = 0.25f * (r0[2 * x] + r0[2 * x + 1] + r1[2 * x] + r1[2 * x + 1]);
    }
  }
  return out;
}

std::vector<GreyImage> BuildPyramid(const GreyImage& image, int num_levels) {
  D3VO_CHECK_AS(ConfigError, num_levels >= 1, "pyramid needs at least 1 level, got " << num_levels);
  std::vector<GreyImage> levels{image};
  for (int level = 1; level < num_levels; ++level) {
    D3VO_CHECK_AS(ConfigError, levels.back().width() >= 2 && levels.back().height() >= 2,
                  "pyramid level " << level << " of a " << image.width() << "x" << image.height()
                                   << " image would be empty; use at most " << level << " levels");
    levels.push_back(Downsample2x(levels.back()));
  }
  return levels;
}

bool SampleBilinear(const GreyImage& image, double x, double y, float* value, Vec2* gradient) {
  if (!(x >= 0 && y >= 0 && x <= image.width() - 1 && y <= image.height() - 1)) return false;
  // Clamp the cell so that x == width - 1 uses the last cell with fx = 1.
  const int x0 = std::min(static_cast<int>(x), std::max(image.width() - 2, 0));
  const int y0 = std::min(static_cast<int>(y), std::max(image.height() - 2, 0));
  const int x1 = std::min(x0 + 1, image.width() - 1);
  const int y1 = std::min(y0 + 1, image.height() - 1);
  const double fx = x - x0;
  const double fy = y - y0;
  const double i00 = image.at(x0, y0), i10 = image.at(x1, y0);
  const double i01 = image.at(x0, y1), i11 = image.at(x1, y1);
  const double top = i00 + fx * (i10 - i00);
  const double bottom = i01 + fx * (i11 - i01);
  *value = static_cast<float>(top + fy * (bottom - top));
  if (gradient) {
    gradient->x() = (1 - fy) * (i10 - i00) + fy * (i11 - i01);
    gradient->y() = bottom - top;
  }
  return true;
}

Image<3> WithGradients(const GreyImage& image) {
  const int w = image.width(), h = image.height();
  Image<3> out(w, h);
  for (int y = 0; y < h; ++y) {
    const int ym = std::max(y - 1, 0), yp = std::min(y + 1, h - 1);
    // x 0.5 halves exactly as a division by 2 would; no division per pixel.
    const float inv_dy = yp - ym == 2 ? 0.5f : yp > ym ? 1.0f : 0.0f;
    const float *r = image.row(y), *rm = image.row(ym), *rp = image.row(yp);
    float* o = out.row(y);
    const auto put = [&](int x, float gx) {
      o[3 * x] = r[x];
      o[3 * x + 1] = gx;
      o[3 * x + 2] = (rp[x] - rm[x]) * inv_dy;
    };
    if (w == 1) {
      put(0, 0.0f);
      continue;
    }
    put(0, r[1] - r[0]);
    for (int x = 1; x + 1 < w; ++x) put(x, (r[x + 1] - r[x - 1]) * 0.5f);
    put(w - 1, r[w - 1] - r[w - 2]);
  }
  return out;
}

void ComputeGradients(const GreyImage& image, GreyImage* gx, GreyImage* gy) {
  const Image<3> all = WithGradients(image);
  *gx = GreyImage(image.width(), image.height());
  *gy = GreyImage(image.width(), image.height());
  for (int y = 0; y < image.height(); ++y) {
    for (int x = 0; x < image.width(); ++x) gx->at(x, y) = all.at(x, y, 1), gy->at(x, y) = all.at(x, y, 2);
  }
}

GreyImage RgbToGrey(const RgbImage& rgb, float scale) {
  GreyImage grey(rgb.width(), rgb.height());
  for (int y = 0; y < rgb.height(); ++y) {
    const float* src = rgb.row(y);
    float* dst = grey.row(y);
    for (int x = 0; x < rgb.width(); ++x) {
      dst[x] = scale * (0.299f * src[3 * x] + 0.587f * src[3 * x + 1] + 0.114f * src[3 * x + 2]);
    }
  }
  return grey;
}

RgbImage GreyToRgb(const GreyImage& grey, float scale) {
  RgbImage rgb(grey.width(), grey.height());
  for (int y = 0; y < grey.height(); ++y) {
    const float* src = grey.row(y);
    float* dst = rgb.row(y);
    for (int x = 0; x < grey.width(); ++x) dst[3 * x] = dst[3 * x + 1] = dst[3 * x + 2] = scale * src[x];
  }
  return rgb;
}

RgbImage ResizeRgb(const RgbImage& image, int width, int height) {
  if (image.width() == width && image.height() == height) return image;
  cv::Mat src(image.height(), image.width(), CV_32FC3, const_cast<float*>(image.data()));
  RgbImage out(width, height);
  cv::Mat dst(height, width, CV_32FC3, out.data());
  cv::resize(src, dst, dst.size(), 0, 0, width < image.width() ? cv::INTER_AREA : cv::INTER_LINEAR);
  return out;
}

}  // namespace d3vo

// Float images (grey and RGB), pyramids, and bilinear sampling with gradients.
//
// Pixel (x, y) is the centre of column x, row y. Grey images used by the VO hold intensities in
// [0, 255]; RGB images for the networks hold [0, 1] (see image_io.h).
#pragma once

#include <vector>

#include "common/error.h"
#include "common/lie.h"

namespace d3vo {

// A row-major float image with C interleaved channels.
template <int C>
class Image {
 public:
  static constexpr int kChannels = C;
  Image() = default;
  Image(int width, int height, float fill = 0.0f) : width_(width), height_(height) {
    D3VO_CHECK_AS(DataError, width >= 0 && height >= 0,
                  "image size must be non-negative, got " << width << "x" << height);
    data_.assign(static_cast<size_t>(width) * height * C, fill);
  }

  int width() const { return width_; }
  int height() const { return height_; }
  bool empty() const { return data_.empty(); }
  float* data() { return data_.data(); }
  const float* data() const { return data_.data(); }
  float* row(int y) { return data_.data() + static_cast<size_t>(y) * width_ * C; }
  const float* row(int y) const { return data_.data() + static_cast<size_t>(y) * width_ * C; }
  float& at(int x, int y, int c = 0) { return row(y)[x * C + c]; }
  float at(int x, int y, int c = 0) const { return row(y)[x * C + c]; }
  bool operator==(const Image& o) const { return width_ == o.width_ && height_ == o.height_ && data_ == o.data_; }

 private:
  int width_ = 0;
  int height_ = 0;
  std::vector<float> data_;
};

using GreyImage = Image<1>;
using RgbImage = Image<3>;

// 2x2 box downsampling to (width / 2) x (height / 2); an odd last row or column is dropped,
// matching PinholeCamera::Halved().
GreyImage Downsample2x(const GreyImage& image);

// Level 0 is `image`; each further level is Downsample2x of the previous one. Throws ConfigError
// when a level would be smaller than 1x1.
std::vector<GreyImage> BuildPyramid(const GreyImage& image, int num_levels);

// Bilinear interpolation at (x, y). Returns false (and writes nothing) outside
// [0, width - 1] x [0, height - 1]. `gradient` receives the exact derivative of the bilinear
// interpolant, (dI/dx, dI/dy), when given.
bool SampleBilinear(const GreyImage& image, double x, double y, float* value, Vec2* gradient = nullptr);

// Central-difference gradients (one-sided at the border): gx(x,y) = (I(x+1,y) - I(x-1,y)) / 2.
void ComputeGradients(const GreyImage& image, GreyImage* gx, GreyImage* gy);
// The same gradients interleaved with the image, (I, dI/dx, dI/dy) per pixel, in one pass (the VO's
// pyramid levels).
Image<3> WithGradients(const GreyImage& image);

// Luminance (ITU-R BT.601: 0.299 R + 0.587 G + 0.114 B), scaled by `scale`.
GreyImage RgbToGrey(const RgbImage& rgb, float scale = 1.0f);
// Copies the grey channel to R, G and B, scaled by `scale`.
RgbImage GreyToRgb(const GreyImage& grey, float scale = 1.0f);

// `image` at width x height: area averaging when it shrinks (by width), bilinear when it grows. How
// the networks' inputs are made, in training (train/train_data.cc) and at inference alike.
RgbImage ResizeRgb(const RgbImage& image, int width, int height);

}  // namespace d3vo

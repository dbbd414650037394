// A video frame as the VO sees it: grey float intensities (0..255) with an image pyramid whose
// levels hold intensity and central-difference gradients side by side, for one bilinear lookup
// of all three.
#pragma once

#include <vector>

#include "common/camera.h"
#include "common/image.h"

namespace d3vo {

using Vec2f = Eigen::Vector2f;
using Vec3f = Eigen::Vector3f;

// Per pixel: (I, dI/dx, dI/dy).
using GradientImage = Image<3>;

// Bilinear lookup of (I, gx, gy) at (x, y). Returns false outside [0, w - 2] x [0, h - 2] (the
// four neighbours must exist). No bounds checks beyond that: the hot path of the VO.
inline bool SampleIntensityAndGradient(const GradientImage& image, double x, double y, Vec3f* out) {
  if (!(x >= 0.0 && y >= 0.0 && x < image.width() - 1.0 && y < image.height() - 1.0)) return false;
  const int ix = static_cast<int>(x), iy = static_cast<int>(y);
  const float tx = static_cast<float>(x - ix), ty = static_cast<float>(y - iy);
  const float* p0 = image.row(iy) + 3 * ix;
  const float* p1 = p0 + 3 * image.width();
  for (int c = 0; c < 3; ++c) {
    const float top = p0[c] + tx * (p0[3 + c] - p0[c]);
    const float bottom = p1[c] + tx * (p1[3 + c] - p1[c]);
    (*out)[c] = top + ty * (bottom - top);
  }
  return true;
}

class Frame {
 public:
  // `image` grey in [0, 255] of the size of cameras[0]; `cameras` is the camera pyramid (one per
  // level, from CameraPyramid). `exposure_time` in seconds when known (1 otherwise). `colour`, when
  // given, is the same image in RGB [0, 1] (kept for the predictor: the networks are trained on
  // colour). Throws DataError when an image's size differs from the camera's.
  Frame(int id, double timestamp, const GreyImage& image, const std::vector<PinholeCamera>& cameras,
        double exposure_time = 1.0, const RgbImage* colour = nullptr);

  int id() const { return id_; }
  double timestamp() const { return timestamp_; }
  double exposure_time() const { return exposure_time_; }
  int num_levels() const { return static_cast<int>(levels_.size()); }
  const GradientImage& level(int l) const { return levels_[l]; }
  const PinholeCamera& camera(int l) const { return cameras_[l]; }
  const GreyImage& image() const { return image_; }
  // The image in colour, or null when the frame was given grey only.
  const RgbImage* colour() const { return colour_.empty() ? nullptr : &colour_; }

 private:
  int id_;
  double timestamp_;
  double exposure_time_;
  GreyImage image_;
  RgbImage colour_;  // Empty when not given.
  std::vector<PinholeCamera> cameras_;
  std::vector<GradientImage> levels_;
};

}  // namespace d3vo

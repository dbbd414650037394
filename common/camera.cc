#include "common/camera.h"

#include <cmath>

#include "common/error.h"

namespace d3vo {

PinholeCamera::PinholeCamera(double fx, double fy, double cx, double cy, int width, int height)
    : fx_(fx), fy_(fy), cx_(cx), cy_(cy), width_(width), height_(height) {
  D3VO_CHECK_AS(CalibrationError, std::isfinite(fx) && std::isfinite(fy) && std::isfinite(cx) && std::isfinite(cy),
                "camera intrinsics must be finite, got fx=" << fx << " fy=" << fy << " cx=" << cx << " cy=" << cy);
  D3VO_CHECK_AS(CalibrationError, fx > 0 && fy > 0,
                "camera focal lengths must be positive, got fx=" << fx << " fy=" << fy);
  D3VO_CHECK_AS(CalibrationError, width > 0 && height > 0,
                "camera image size must be positive, got " << width << "x" << height);
  // Physically possible pinhole cameras: focal lengths up to 10^6 pixels, principal point within
  // an image width / height of the image.
  D3VO_CHECK_AS(CalibrationError, fx <= 1e6 && fy <= 1e6,
                "camera focal lengths must be at most 1e6 pixels, got fx=" << fx << " fy=" << fy);
  D3VO_CHECK_AS(
      CalibrationError, cx > -width && cx < 2.0 * width && cy > -height && cy < 2.0 * height,
      "camera principal point (" << cx << ", " << cy << ") is far outside the " << width << "x" << height << " image");
}

PinholeCamera PinholeCamera::FromProjection(const Mat34& P, int width, int height) {
  D3VO_CHECK_AS(CalibrationError, std::abs(P(1, 0)) < 1e-9 && std::abs(P(2, 0)) < 1e-9 && std::abs(P(2, 1)) < 1e-9,
                "projection matrix is not upper-triangular on its left 3x3 block (not a rectified pinhole)");
  D3VO_CHECK_AS(CalibrationError, std::abs(P(2, 2) - 1.0) < 1e-9,
                "projection matrix must have P(2,2) = 1, got " << P(2, 2));
  return PinholeCamera(P(0, 0), P(1, 1), P(0, 2), P(1, 2), width, height);
}

Mat3 PinholeCamera::K() const {
  Mat3 k;
  k << fx_, 0, cx_, 0, fy_, cy_, 0, 0, 1;
  return k;
}

bool PinholeCamera::Project(const Vec3& p, Vec2* uv, Mat23* d_uv_d_p, double min_depth) const {
  if (!(p.z() > min_depth)) return false;
  const double inv_z = 1.0 / p.z();
  const double x = p.x() * inv_z;
  const double y = p.y() * inv_z;
  *uv = Vec2(fx_ * x + cx_, fy_ * y + cy_);
  if (d_uv_d_p) {
    *d_uv_d_p << fx_ * inv_z, 0, -fx_ * x * inv_z, 0, fy_ * inv_z, -fy_ * y * inv_z;
  }
  return true;
}

Vec3 PinholeCamera::Unproject(const Vec2& uv, double depth, Mat32* d_p_d_uv, Vec3* d_p_d_depth) const {
  const Vec3 ray = Ray(uv);
  if (d_p_d_uv) *d_p_d_uv << depth / fx_, 0, 0, depth / fy_, 0, 0;
  if (d_p_d_depth) *d_p_d_depth = ray;
  return depth * ray;
}

bool PinholeCamera::InImage(const Vec2& uv, double border) const {
  return uv.x() >= border - 0.5 && uv.y() >= border - 0.5 && uv.x() <= width_ - 0.5 - border &&
         uv.y() <= height_ - 0.5 - border;
}

PinholeCamera PinholeCamera::Scaled(int new_width, int new_height) const {
  const double sx = static_cast<double>(new_width) / width_;
  const double sy = static_cast<double>(new_height) / height_;
  return PinholeCamera(fx_ * sx, fy_ * sy, (cx_ + 0.5) * sx - 0.5, (cy_ + 0.5) * sy - 0.5, new_width, new_height);
}

PinholeCamera PinholeCamera::Halved() const {
  return PinholeCamera(fx_ / 2, fy_ / 2, (cx_ + 0.5) / 2 - 0.5, (cy_ + 0.5) / 2 - 0.5, width_ / 2, height_ / 2);
}

PinholeCamera PinholeCamera::Cropped(int x0, int y0, int crop_width, int crop_height) const {
  D3VO_CHECK_AS(CalibrationError,
                x0 >= 0 && y0 >= 0 && crop_width > 0 && crop_height > 0 && x0 + crop_width <= width_ &&
                    y0 + crop_height <= height_,
                "crop (" << x0 << ", " << y0 << ") " << crop_width << "x" << crop_height << " leaves the " << width_
                         << "x" << height_ << " image");
  return PinholeCamera(fx_, fy_, cx_ - x0, cy_ - y0, crop_width, crop_height);
}

bool PinholeCamera::operator==(const PinholeCamera& o) const {
  return fx_ == o.fx_ && fy_ == o.fy_ && cx_ == o.cx_ && cy_ == o.cy_ && width_ == o.width_ && height_ == o.height_;
}

std::vector<PinholeCamera> CameraPyramid(const PinholeCamera& base, int num_levels) {
  D3VO_CHECK_AS(ConfigError, num_levels >= 1, "pyramid needs at least 1 level, got " << num_levels);
  std::vector<PinholeCamera> levels{base};
  for (int level = 1; level < num_levels; ++level) {
    const PinholeCamera& prev = levels.back();
    D3VO_CHECK_AS(ConfigError, prev.width() >= 2 && prev.height() >= 2,
                  "pyramid level " << level << " of a " << base.width() << "x" << base.height()
                                   << " image would be empty; use at most " << level << " levels");
    levels.push_back(prev.Halved());
  }
  return levels;
}

StereoRig::StereoRig(const PinholeCamera& camera, double baseline) : camera_(camera), baseline_(baseline) {
  D3VO_CHECK_AS(CalibrationError, std::isfinite(baseline) && baseline > 0,
                "stereo baseline must be positive, got " << baseline << " m");
}

}  // namespace d3vo

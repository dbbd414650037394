// Pinhole camera, rectified stereo rig, and camera pyramid.
//
// Pixel convention: integer coordinates are pixel centres; the image covers
// [-0.5, width - 0.5] x [-0.5, height - 0.5]. Camera frame: x right, y down, z forward.
#pragma once

#include <optional>
#include <vector>

#include "common/lie.h"

namespace d3vo {

using Mat23 = Eigen::Matrix<double, 2, 3>;
using Mat32 = Eigen::Matrix<double, 3, 2>;

class PinholeCamera {
 public:
  PinholeCamera() = default;
  // Throws CalibrationError unless fx, fy > 0, width, height > 0 and all values finite.
  PinholeCamera(double fx, double fy, double cx, double cy, int width, int height);
  // From the left 3x3 block of a 3x4 projection matrix P = K [R | t].
  static PinholeCamera FromProjection(const Mat34& P, int width, int height);

  double fx() const { return fx_; }
  double fy() const { return fy_; }
  double cx() const { return cx_; }
  double cy() const { return cy_; }
  int width() const { return width_; }
  int height() const { return height_; }
  Mat3 K() const;

  // uv = (fx x/z + cx, fy y/z + cy). Valid for z > min_depth (the point is in front of the camera;
  // it may still fall outside the image, see InImage). d_uv_d_p (2x3) is written only when given:
  //   [fx/z, 0, -fx x/z^2; 0, fy/z, -fy y/z^2].
  bool Project(const Vec3& p_cam, Vec2* uv, Mat23* d_uv_d_p = nullptr, double min_depth = 1e-6) const;
  // Point at `depth` (its z) on the ray through uv. d_p_d_uv (3x2) and d_p_d_depth (3x1) on request.
  Vec3 Unproject(const Vec2& uv, double depth, Mat32* d_p_d_uv = nullptr, Vec3* d_p_d_depth = nullptr) const;
  // Ray direction with z = 1.
  Vec3 Ray(const Vec2& uv) const { return Vec3((uv.x() - cx_) / fx_, (uv.y() - cy_) / fy_, 1.0); }

  // True when uv lies at least `border` pixels inside the image (border 0: inside [-0.5, size - 0.5]).
  bool InImage(const Vec2& uv, double border = 0.0) const;

  // Intrinsics of the image resized to new_width x new_height (pixel-centre correct:
  // cx' = (cx + 0.5) * sx - 0.5).
  PinholeCamera Scaled(int new_width, int new_height) const;
  // Intrinsics of the 2x2-box-downsampled image (width / 2 x height / 2, rounding down; an odd last
  // row or column is dropped, so the factor stays exactly 1/2).
  PinholeCamera Halved() const;
  // Intrinsics of the crop whose top-left pixel is (x0, y0). Throws CalibrationError when the crop
  // leaves the image.
  PinholeCamera Cropped(int x0, int y0, int crop_width, int crop_height) const;

  bool operator==(const PinholeCamera& other) const;

 private:
  double fx_ = 1, fy_ = 1, cx_ = 0, cy_ = 0;
  int width_ = 1, height_ = 1;
};

// Cameras of an image pyramid: level 0 is `base`, each level halves the size (rounding down).
std::vector<PinholeCamera> CameraPyramid(const PinholeCamera& base, int num_levels);

// A rectified stereo pair: both cameras share intrinsics and image size, the right camera sits
// `baseline` metres along the left camera's +x axis, so right_from_left = [I | (-baseline, 0, 0)].
class StereoRig {
 public:
  StereoRig() = default;
  // Throws CalibrationError unless baseline > 0.
  StereoRig(const PinholeCamera& camera, double baseline);

  const PinholeCamera& left() const { return camera_; }
  const PinholeCamera& right() const { return camera_; }
  double baseline() const { return baseline_; }
  SE3 right_from_left() const { return SE3(SO3(), Vec3(-baseline_, 0, 0)); }

  // depth = fx * baseline / disparity (disparity in pixels, u_left - u_right).
  double DepthFromDisparity(double disparity) const { return camera_.fx() * baseline_ / disparity; }
  double DisparityFromDepth(double depth) const { return camera_.fx() * baseline_ / depth; }

  StereoRig Scaled(int new_width, int new_height) const {
    return StereoRig(camera_.Scaled(new_width, new_height), baseline_);
  }

 private:
  PinholeCamera camera_;
  double baseline_ = 1.0;
};

}  // namespace d3vo

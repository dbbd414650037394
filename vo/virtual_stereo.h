// The virtual stereo term of D3VO (from DVSO, paper Eq. 9): the network predicts, from a keyframe's
// left image alone, the depth of a virtual right camera at the training baseline b. A point of the
// keyframe with inverse depth d lands in that virtual image at
//   p^dagger = (u - f_x b d, v)      (the ray has z = 1, the right camera sits at +b along x),
// and the virtual image there is the left image sampled where the predicted right depth says that
// right pixel comes from: I^dagger(q) = I(q_x + f_x b / z^dagger(q), q_y). The residual
//   r = I^dagger(p^dagger) - I(p)
// is zero when the point's depth agrees with the predicted right depth; it depends on the point's
// inverse depth only: dr/dd = -f_x b dI^dagger/dx (p^dagger).
#pragma once

#include <memory>

#include "common/image.h"
#include "vo/frame.h"

namespace d3vo {

struct VirtualStereoImage {
  GradientImage image;       // (I^dagger, d/dx, d/dy); NaN where the right depth is unknown.
  double fx_baseline = 0.0;  // f_x b, pixels x metres.
};

// The virtual right image of a keyframe from its level-0 image (intensity + gradients), the
// predicted right-image depth (metric z, 0 = unknown; the image's size), f_x and the baseline.
// Pixels whose source lies outside the left image or whose depth is unknown are NaN, and so is
// every gradient that would use them.
std::shared_ptr<const VirtualStereoImage> MakeVirtualStereoImage(const GradientImage& left,
                                                                 const GreyImage& right_depth, double fx,
                                                                 double baseline);

// How the right-depth map's scale relates to the left one's: the median over the left pixels with
// depth (every `stride`-th in x and y) of z_left(p) / z_right(p'), p' = (u - f_x b / z_left, v) the
// pixel's position in the right image (skipped where p' leaves the image or has no depth). 1: the
// two maps agree; < 1: the right map puts the surfaces further away. 0 when no pixel pairs up.
double RightToLeftDepthScale(const GreyImage& left_depth, const GreyImage& right_depth, double fx, double baseline,
                             int stride = 4);

// One pattern pixel's residual: the host pixel at `uv` (level 0) with inverse depth `idepth` and
// intensity `host_intensity`. Returns false where the virtual pixel is outside the image or NaN.
// `jacobian` (optional): dr / d idepth.
inline bool EvaluateVirtualStereoResidual(const VirtualStereoImage& v, const Vec2& uv, double idepth,
                                          double host_intensity, double* residual, double* jacobian) {
  const double u = uv.x() - v.fx_baseline * idepth;
  Vec3f sample;
  if (!SampleIntensityAndGradient(v.image, u, uv.y(), &sample)) return false;
  if (!(std::isfinite(sample[0]) && std::isfinite(sample[1]))) return false;
  *residual = sample[0] - host_intensity;
  if (jacobian) *jacobian = -v.fx_baseline * sample[1];
  return true;
}

}  // namespace d3vo

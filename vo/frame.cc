#include "vo/frame.h"

#include <algorithm>

#include "common/error.h"
#include "common/image_io.h"

namespace d3vo {
namespace {

// The image interleaved with its gradients in one pass: the values of ComputeGradients (central
// differences, one-sided at the border; x 0.5 is the exact halving the division by 2 was).
GradientImage WithGradients(const GreyImage& image) {
  const int w = image.width(), h = image.height();
  GradientImage out(w, h);
  for (int y = 0; y < h; ++y) {
    const int ym = std::max(y - 1, 0), yp = std::min(y + 1, h - 1);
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

}  // namespace

Frame::Frame(int id, double timestamp, const GreyImage& image, const std::vector<PinholeCamera>& cameras,
             double exposure_time)
    : id_(id), timestamp_(timestamp), exposure_time_(exposure_time), image_(image), cameras_(cameras) {
  D3VO_CHECK_AS(ConfigError, !cameras.empty(), "a frame needs at least one pyramid level");
  CheckImageSize(image, cameras[0].width(), cameras[0].height(), "VO input frame " + std::to_string(id));
  const std::vector<GreyImage> pyramid = BuildPyramid(image, static_cast<int>(cameras.size()));
  for (size_t l = 0; l < pyramid.size(); ++l) {
    D3VO_CHECK(pyramid[l].width() == cameras[l].width() && pyramid[l].height() == cameras[l].height(),
               "pyramid level " << l << " is " << pyramid[l].width() << "x" << pyramid[l].height() << ", camera "
                                << cameras[l].width() << "x" << cameras[l].height());
    levels_.push_back(WithGradients(pyramid[l]));
  }
}

}  // namespace d3vo

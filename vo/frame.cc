#include "vo/frame.h"

#include "common/error.h"
#include "common/image_io.h"

namespace d3vo {

Frame::Frame(int id, double timestamp, const GreyImage& image, const std::vector<PinholeCamera>& cameras,
             double exposure_time, const RgbImage* colour)
    : id_(id), timestamp_(timestamp), exposure_time_(exposure_time), image_(image), cameras_(cameras) {
  D3VO_CHECK_AS(ConfigError, !cameras.empty(), "a frame needs at least one pyramid level");
  CheckImageSize(image, cameras[0].width(), cameras[0].height(), "VO input frame " + std::to_string(id));
  if (colour != nullptr) {
    CheckImageSize(*colour, cameras[0].width(), cameras[0].height(),
                   "VO input frame " + std::to_string(id) + " (colour)");
    colour_ = *colour;
  }
  const std::vector<GreyImage> pyramid = BuildPyramid(image, static_cast<int>(cameras.size()));
  for (size_t l = 0; l < pyramid.size(); ++l) {
    D3VO_CHECK(pyramid[l].width() == cameras[l].width() && pyramid[l].height() == cameras[l].height(),
               "pyramid level " << l << " is " << pyramid[l].width() << "x" << pyramid[l].height() << ", camera "
                                << cameras[l].width() << "x" << cameras[l].height());
    levels_.push_back(WithGradients(pyramid[l]));
  }
}

}  // namespace d3vo

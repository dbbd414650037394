#include "vo/system.h"

#include "common/error.h"

namespace d3vo {

VisualOdometry::VisualOdometry(const PinholeCamera& camera, const VoOptions& options, Predictor* predictor)
    : options_(options) {
  ShareModel(&options_);
  options_.Check("vo");
  D3VO_CHECK_AS(ConfigError, predictor != nullptr, "the VO needs a depth predictor");
  VerifyTermsHaveInputs(options_, predictor->Capabilities());
  int levels = options_.pyramid_levels;
  if (levels == 0) {
    levels = 1;
    while (levels < 6 && (camera.height() >> levels) >= 24 && (camera.width() >> levels) >= 24) ++levels;
  }
  cameras_ = CameraPyramid(camera, levels);
  mapper_ = std::make_unique<Mapper>(options_, predictor, &observers_, options_.threading == Threading::kSplit);
  frontend_ = std::make_unique<Frontend>(cameras_, options_, predictor, mapper_.get());
}

FrameStats VisualOdometry::AddFrame(const GreyImage& image, double timestamp, size_t source_index,
                                    const RgbImage* colour) {
  const FrameStats stats = frontend_->AddFrame(image, timestamp, source_index, colour);
  if (!observers_.empty()) {
    const SE3 world_from_cam = frontend_->LatestWorldFromCam();
    for (VoObserver* o : observers_) o->OnFrame(stats, world_from_cam);
  }
  return stats;
}

void VisualOdometry::WaitForMapping(bool rethrow) {
  mapper_->WaitUntilIdle();
  if (rethrow) mapper_->RethrowError();
  frontend_->AdoptPublication();
}

Trajectory VisualOdometry::Poses() {
  WaitForMapping(false);  // After a mapping error too: the poses so far.
  return frontend_->Poses();
}

TermUsage VisualOdometry::Usage() {
  WaitForMapping(false);
  TermUsage u = frontend_->usage();
  const TermUsage mapped = mapper_->Usage();
  u.virtual_stereo_keyframes = mapped.virtual_stereo_keyframes;
  u.virtual_stereo_points = mapped.virtual_stereo_points;
  u.virtual_stereo_scale_sum = mapped.virtual_stereo_scale_sum;
  u.uncertainty_points = mapped.uncertainty_points;
  u.pose_factor_keyframes = mapped.pose_factor_keyframes;
  u.moved_points = mapped.moved_points, u.moved_window_points = mapped.moved_window_points;
  return u;
}

void VisualOdometry::Finish() {
  WaitForMapping(true);
  mapper_->ReportWindow();
}

}  // namespace d3vo

// The monocular VO: a thin assembly of the front end (vo/frontend.h: tracking every frame against
// the newest keyframe, the checks, the keyframe decision of vo/keyframe_policy.h) and the mapper
// (vo/mapper.h: immature points refined along the epipolar line, keyframes with the predictor's
// depth, activation into the windowed bundle adjustment, marginalization). Options in
// vo/options.h, what it reports in vo/report.h.
//
// Threading: "single" (the default) runs everything in the caller's thread, deterministically.
// "split" moves the mapping (epipolar traces, keyframes: depth prediction, pixel selection,
// activation, bundle adjustment, marginalization) to a thread of its own, as DSO does: the caller
// tracks against the newest keyframe the mapper has published, which may lag a keyframe behind.
#pragma once

#include <cstddef>
#include <memory>
#include <vector>

#include "common/camera.h"
#include "common/image.h"
#include "common/trajectory.h"
#include "vo/frontend.h"
#include "vo/mapper.h"
#include "vo/options.h"
#include "vo/predictor.h"
#include "vo/report.h"

namespace d3vo {

class VisualOdometry {
 public:
  VisualOdometry(const PinholeCamera& camera, const VoOptions& options, Predictor* predictor);
  VisualOdometry(const VisualOdometry&) = delete;
  VisualOdometry& operator=(const VisualOdometry&) = delete;

  // Processes the next frame (grey, [0, 255], the camera's size). Throws DataError on a wrong size;
  // an error of the mapping thread is rethrown here (or by Poses / Finish).
  // `source_index` is the frame's index in its dataset: what the predictor is asked for (frames may
  // start anywhere and skip). `colour`, when given, is the same image in RGB [0, 1]: what the
  // predictor gets beside the grey one (a network trained on colour must see colour at run time).
  FrameStats AddFrame(const GreyImage& image, double timestamp, size_t source_index, const RgbImage* colour = nullptr);
  // The tracker's current reference points (pixel and inverse depth in the reference keyframe), as
  // last adopted: the prediction's or the window's (track_against).
  const std::vector<TrackPoint>& ReferencePoints() const { return frontend_->reference_points(); }
  // world_from_cam of every frame so far (world = the first camera), keyframes at their latest
  // estimates and other frames relative to their reference keyframe. Waits for the mapping; after
  // an error of the mapping thread, the poses up to it.
  Trajectory Poses();
  // Observers receive every frame (from the caller's thread) and every keyframe that leaves the
  // window (threading "split": from the mapping thread).
  void AddObserver(VoObserver* observer) { observers_.push_back(observer); }
  // Waits for the mapping and marginalizes what is left in the window (observers receive its
  // keyframes).
  void Finish();
  const std::vector<PinholeCamera>& cameras() const { return cameras_; }
  // How often each term acted so far (waits for the mapping).
  TermUsage Usage();

 private:
  // Waits until the mapper has done every job and adopts what it published.
  void WaitForMapping(bool rethrow);

  std::vector<PinholeCamera> cameras_;
  VoOptions options_;
  std::vector<VoObserver*> observers_;
  // Destroyed in reverse order: the front end, then the mapper (its thread joined), then the
  // observers' list its thread reads.
  std::unique_ptr<Mapper> mapper_;
  std::unique_ptr<Frontend> frontend_;
};

}  // namespace d3vo

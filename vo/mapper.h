// The mapping half of the VO: what happens to a tracked frame after tracking. Every frame traces the
// newest keyframe's immature points along its epipolar lines; a keyframe joins the window (its
// prediction: depth, uncertainty, virtual right image; its pixels: the tracker's new reference and
// new candidates), activates the previous keyframe's candidates, runs the bundle adjustment and
// marginalizes what leaves the window. It tells the tracker the new reference and keyframe poses
// through a Publication.
//
// Run in the caller's thread (Submit does the job at once) or, with `threaded`, in a thread of its
// own with a queue of jobs: the caller then waits for what it needs (WaitForReference,
// WaitUntilIdle) and an error of the mapping thread is rethrown to it (RethrowError).
#pragma once

#include <condition_variable>
#include <deque>
#include <exception>
#include <future>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <utility>
#include <vector>

#include "common/lie.h"
#include "vo/coarse_tracker.h"
#include "vo/frame.h"
#include "vo/immature_point.h"
#include "vo/options.h"
#include "vo/predictor.h"
#include "vo/report.h"
#include "vo/window.h"

namespace d3vo {

// Work for the mapper: a tracked frame to trace candidates in, or to make a keyframe of.
struct MappingJob {
  std::shared_ptr<Frame> frame;
  size_t index = 0;         // The VO's count (a keyframe's id).
  size_t source_index = 0;  // The dataset's index (for the predictor).
  bool keyframe = false;
  bool tracked = false;
  int reference_id = -1;  // What the tracker tracked against.
  SE3 cur_from_ref;
  AffineBrightness affine;
  // Keyframes: the predictor's motion from the previous keyframe (frame-to-frame predictions
  // composed, covariance propagated), for the window's pose factor.
  std::optional<PoseFactor> pose_factor;
  // Keyframes, threaded: the prediction, started when the keyframe was decided (invalid: the
  // mapper asks the predictor itself).
  std::shared_future<std::pair<KeyframePrediction, double>> prediction;  // And its milliseconds.
};

// What the mapper tells the tracker after a keyframe: the new reference and keyframe poses.
struct Publication {
  std::shared_ptr<const Frame> frame;  // The new reference (null: poses only).
  int reference_id = -1;
  std::vector<TrackPoint> points;
  std::vector<std::pair<int, SE3>> poses;  // cam_from_world of keyframes in the window and newly marginalized ones.
};

// What the mapping jobs did since the stats were last taken (the counts and times summed; the
// points as after the latest job).
struct MappingStats {
  int active_points = 0, immature_points = 0, activated_points = 0, traced_good = 0, traced_outliers = 0;
  double ms_trace = 0.0, ms_predict = 0.0, ms_backend = 0.0;
};

// Free space: `points` (of earlier views, in the new keyframe's camera frame) that project nearer
// than (1 - margin) x the depth the new keyframe's `depth` holds there moved (no static point can
// lie in front of the surface seen). Marks them in `moved` (sized as `points`) and clears `depth`
// within `radius` pixels of each where its depth is within margin of the point's: the object where
// it is now. Returns how many moved.
int MaskMovedObjects(const std::vector<Vec3>& points, const PinholeCamera& camera, double margin, int radius,
                     GreyImage* depth, std::vector<char>* moved);

class Mapper {
 public:
  // `observers` (owned by the caller, may grow) receive each keyframe that leaves the window.
  Mapper(const VoOptions& options, Predictor* predictor, const std::vector<VoObserver*>* observers, bool threaded);
  ~Mapper();
  Mapper(const Mapper&) = delete;
  Mapper& operator=(const Mapper&) = delete;

  bool threaded() const { return thread_.joinable(); }
  // Does the job (not threaded) or queues it, waiting while max_queued_frames are queued; a
  // keyframe's prediction starts at once beside the queued work.
  void Submit(MappingJob job);
  // Threaded: waits until keyframe `id` is published as the reference, or the mapping failed.
  void WaitForReference(int id);
  // Threaded: waits until every queued job is done.
  void WaitUntilIdle();
  // Rethrows the mapping thread's error, if there was one.
  void RethrowError();
  // What has been published since the last call (null: nothing).
  std::unique_ptr<Publication> TakePublication();
  // The jobs' stats since the last call (each job's work is reported once).
  MappingStats TakeStats();
  // The mapper's term counts (virtual stereo, uncertainty points, pose factors); the others zero.
  TermUsage Usage();
  // After WaitUntilIdle: observers receive the keyframes left in the window with their active points.
  void ReportWindow() const;

  // The keyframe's prediction and its milliseconds (called from several threads).
  std::pair<KeyframePrediction, double> PredictKeyframe(const Frame& frame, size_t source_index) const;

 private:
  void RunJob(const MappingJob& job);
  // Returns how many candidates it activated. `ms_predict`: the keyframe prediction's own time;
  // `ms_waited`: how long the mapper spent on it (the whole call, or waiting for one started
  // early), which the backend's time leaves out.
  int MakeKeyframe(const MappingJob& job, double* ms_predict, double* ms_waited);
  // The prediction's maps, checked against the frame's size (no depth: zeros, to be inherited).
  // Gives the keyframe its virtual right image when the term is on and the prediction has one.
  void AdoptPrediction(int id, const Frame& frame, KeyframePrediction prediction, GreyImage* depth,
                       GreyImage* uncertainty);
  // The keyframe's pixels with depth: the tracker's reference points, and an even share of them
  // as the new candidates.
  std::vector<TrackPoint> SelectReferenceAndCandidates(int id, const Frame& frame, const GreyImage& depth,
                                                       const GreyImage& uncertainty);
  // Returns the good and outlier traces.
  std::pair<int, int> TraceCandidates(const MappingJob& job);
  int ActivateCandidates();
  // Marginalizes keyframes while the window is over its size; returns their ids and final poses.
  std::vector<std::pair<int, SE3>> ShrinkWindow();
  void InheritWindowDepth(const PinholeCamera& camera, const SE3& cam_from_world, int new_id, GreyImage* depth) const;
  // vo.free_space_margin: the window's active points and the previous keyframe's depth map checked
  // against the new keyframe's depth (MaskMovedObjects); the window's moved points become outliers.
  void DropMovedObjects(const PinholeCamera& camera, const SE3& cam_from_world, int new_id, GreyImage* depth);
  SE3 CamFromWorld(int id) const;
  // The window's active points projected into its newest keyframe (merged per pixel, nearest wins),
  // with the prediction's `fill` points where none lands (track_against = both).
  std::vector<TrackPoint> WindowReference(const std::vector<TrackPoint>& fill) const;
  // A new tracking reference (when `reference`) and the window's keyframe poses.
  void Publish(const std::shared_ptr<const Frame>& reference, std::vector<TrackPoint> points,
               std::vector<std::pair<int, SE3>> marginalized);
  void Loop();

  VoOptions options_;
  Predictor* predictor_;
  const std::vector<VoObserver*>* observers_;

  // The mapping thread's state (the caller's without a thread).
  WindowedBundleAdjustment window_;
  std::vector<std::pair<int, SE3>> final_keyframes_;  // Marginalized keyframes: id, cam_from_world.
  std::vector<ImmaturePoint> candidates_;             // Immature points of the newest keyframe.
  int candidates_host_ = -1;
  GreyImage candidates_depth_;        // The predictor's depth of the newest keyframe.
  GreyImage candidates_uncertainty_;  // Its uncertainty (empty when the predictor gives none).

  // Shared with the caller, under mutex_.
  std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<MappingJob> queue_;
  bool busy_ = false, stop_ = false;
  std::unique_ptr<Publication> publication_;
  MappingStats stats_;
  TermUsage usage_;
  std::exception_ptr error_;
  std::thread thread_;
};

}  // namespace d3vo

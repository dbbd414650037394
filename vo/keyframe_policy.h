// When a tracked frame becomes a keyframe, and which keyframe leaves a full window: DSO's rules.
//
// Make: the weighted optical flow of the reference points and the exposure change since the
// reference keyframe (KeyframeScore) exceed 1, the tracking RMSE has grown past a multiple of the
// reference's first one, a maximum interval has passed, or the frame did not track (NeedKeyframe).
// Drop: DSO's visibility and exposure rules, else its distance score (KeyframeToDrop).
#pragma once

#include <array>
#include <string>
#include <vector>

#include "common/camera.h"
#include "common/config.h"
#include "common/lie.h"
#include "vo/coarse_tracker.h"
#include "vo/photometric.h"
#include "vo/window.h"

namespace d3vo {

struct KeyframePolicyOptions {
  // DSO's criterion: a new keyframe when global_weight x (the weighted flow and exposure change
  // below) exceeds 1. DSO's weight is 1; 0.5 measured better here with fewer keyframes
  // (docs/results/2026-12-20-vo.md, VO speed: exact depth, road and room, and a network-like oracle).
  double global_weight = 0.5;
  double flow_translation_weight = 0.04;  // x (640 + 480) / (w + h): RMS flow (translation only) share.
  double flow_weight = 0.02;              // x (640 + 480) / (w + h): RMS flow (full motion) share.
  double exposure_weight = 2.0;           // x |a| (relative log gain to the keyframe).
  double residual_growth = 2.0;           // New keyframe when the RMSE exceeds this x the first one.
  int max_interval = 10;                  // Frames between keyframes at most.

  template <class V>
  void VisitFields(V& v) {
    v("global_weight", global_weight);
    v("flow_translation_weight", flow_translation_weight);
    v("flow_weight", flow_weight);
    v("exposure_weight", exposure_weight);
    v("residual_growth", residual_growth);
    v("max_interval", max_interval);
  }
  void Check(const std::string& prefix) const;
};

// DSO's flow and exposure score of a frame at cur_from_ref with brightness `affine` relative to the
// reference keyframe, over (every eighth of) the reference's points: a new keyframe when over 1.
// 1e9 when no point lands inside the image.
double KeyframeScore(const PinholeCamera& camera, const std::vector<TrackPoint>& reference_points,
                     const SE3& cur_from_ref, const AffineBrightness& affine, const KeyframePolicyOptions& options);

// What the decision looks at for one frame.
struct KeyframeCandidate {
  bool tracked = false;  // Status ok (a frame that did not track always makes a keyframe).
  // A keyframe was decided and is not yet the reference (threading split without waiting): the
  // criteria would measure against the previous reference, so only a frame that did not track
  // makes another.
  bool pending = false;
  double score = 0.0;               // KeyframeScore.
  int frames_since_keyframe = 0;    // This frame included.
  double rmse = 0.0;                // This frame's tracking RMSE.
  double reference_rmse = -1.0;     // The first RMSE tracked against the reference (< 0: none yet).
};
bool NeedKeyframe(const KeyframeCandidate& frame, const KeyframePolicyOptions& options);

// Which keyframe leaves a full window (VoOptions::marginalize, documented there).
enum class Marginalize { kDistance, kOldest };
constexpr std::array<EnumChoice<Marginalize>, 2> EnumChoices(Marginalize) {
  return {{{Marginalize::kDistance, "distance"}, {Marginalize::kOldest, "oldest"}}};
}

// The index (0 = oldest) of the keyframe to marginalize. kOldest: 0. kDistance: DSO's choice,
// never one of the newest two: the oldest keyframe with fewer than `min_visible_share` of its
// points (active and outliers) visible in the newest keyframe, or with an exposure (a) more than
// `max_exposure_change` from the newest one's; else the one whose distance score is highest (far
// from the newest and close to the others).
int KeyframeToDrop(const WindowedBundleAdjustment& window, Marginalize rule, double min_visible_share = 0.05,
                   double max_exposure_change = 0.7);

}  // namespace d3vo

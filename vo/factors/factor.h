// The terms of the windowed bundle adjustment's energy (vo/window.h) are one list of factors, a file
// each in this folder, all built on the interface here:
//   photometric blocks      every active point against every other keyframe (photometric_factor.h)
//   virtual stereo          each point against its host's virtual right image (virtual_stereo_factor.h)
//   pose factors            relative-pose measurements between keyframes (D3VO's E_pose; pose_factors.h)
//   depth priors            the predictor's inverse depth of each point (depth_priors.h)
//   frame priors            the gauge of the first keyframe, held keyframes, the affine prior (frame_priors.h)
//   marginalization prior   what marginalized keyframes and points left on the others (marginalization_prior.h)
// Each factor evaluates its energy at a state of the window and, given the normal equations,
// adds its linearization there. The same call serves the optimizer (all points, all keyframes)
// and marginalization (the points the leaving keyframe hosts and the frame factors that involve
// it), so every term is kept through marginalization the same way.
//
// The energy is normalized (docs/photometric_residual.md, "Units"): photometric and virtual stereo residuals
// are divided by the image noise sigma_I (WindowOptions::residual_sigma), so that each prior's
// weight is its true information: the depth prior 1 / (sigma_d d)^2, a pose factor its
// measurement's information.
//
// A new term: a factor class in a file of its own here, and one line in the list that
// WindowedBundleAdjustment's constructor builds (vo/window.cc).
#pragma once

#include <vector>

#include "vo/schur_system.h"
#include "vo/window.h"

namespace d3vo {

struct PhotometricPass;

// What the factors see: a state of the window and the points that take part.
struct WindowFactorContext {
  const WindowOptions* options = nullptr;
  const std::vector<WindowKeyframe>* keyframes = nullptr;  // The state's keyframes.
  // Per keyframe, where its Jacobians are evaluated (the marginalization prior's linearization
  // point for keyframes it involves, with first-estimate Jacobians; the state itself otherwise).
  std::vector<const WindowKeyframe*> linearize_at;
  // The points that take part (the optimizer's point parameters, in order), their hosts'
  // keyframe indices and their inverse depths at this state.
  std::vector<const WindowPoint*> points;
  std::vector<int> hosts;
  const std::vector<double>* idepths = nullptr;
  int only_frame = -1;                     // >= 0: frame factors only where they involve this keyframe.
  PhotometricPass* photometric = nullptr;  // Required by the photometric factor.
};

class WindowFactor {
 public:
  virtual ~WindowFactor() = default;
  virtual const char* name() const = 0;
  // The factor's energy at the context's state; with `system`, its normal equations there too.
  virtual double Evaluate(const WindowFactorContext& c, SchurSystem* system) const = 0;
  // Keyframe `id` has been marginalized (its information now lives in the marginalization prior).
  virtual void RemoveKeyframe(int /*id*/) {}
};

// The tangent of `now` relative to `at` (left increment of cam_from_world; a, b differences).
Vec8 KeyframeDelta(const WindowKeyframe& now, const WindowKeyframe& at);

}  // namespace d3vo

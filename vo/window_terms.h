// The terms of the windowed bundle adjustment's energy as one list of factors (vo/window.h):
//   photometric blocks      every active point against every other keyframe (vo/photometric.h)
//   virtual stereo          each point against its host's virtual right image (vo/virtual_stereo.h)
//   pose factors            relative-pose measurements between keyframes (D3VO's E_pose)
//   depth priors            the predictor's inverse depth of each point
//   frame priors            the gauge of the first keyframe, held keyframes, the affine prior
//   marginalization prior   what marginalized keyframes and points left on the others
// Each factor evaluates its energy at a state of the window and, given the normal equations,
// adds its linearization there. The same call serves the optimizer (all points, all keyframes)
// and marginalization (the points the leaving keyframe hosts and the frame factors that involve
// it), so every term is kept through marginalization the same way.
//
// The energy is normalized (docs/photometric_residual.md, "Units"): photometric and virtual stereo residuals
// are divided by the image noise sigma_I (WindowOptions::residual_sigma), so that each prior's
// weight is its true information: the depth prior 1 / (sigma_d d)^2, a pose factor its
// measurement's information.
#pragma once

#include <cstdint>
#include <vector>

#include "vo/schur_system.h"
#include "vo/window.h"

namespace d3vo {

// Which photometric point-frame blocks take part, and the counts of a pass.
struct PhotometricPass {
  // In/out, per context point and keyframe (point-major): the pattern pixels that take part (0:
  // block unused). Empty: chosen at the evaluated state and written here. Otherwise fixed: a
  // pixel that has left its target costs what an outlier does, one that was outside at
  // linearization is ignored, so that energies of different states stay comparable.
  std::vector<uint8_t>* masks = nullptr;
  // With fixed masks (optional): receives the blocks chosen at the evaluated state; the normal
  // equations are then built over those (the next iteration's linearization in the same pass),
  // and decided_energy is their energy.
  std::vector<uint8_t>* decided_masks = nullptr;
  double decided_energy = 0.0;
  // A block whose RMS exceeds this (grey levels) is dropped as an outlier when blocks are chosen.
  double block_threshold = 0.0;
  std::vector<double>* block_rms = nullptr;  // Optional: the RMS of every observed block chosen over.
  int used_blocks = 0, dropped_blocks = 0;   // Out.
};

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

class PhotometricFactor : public WindowFactor {
 public:
  const char* name() const override { return "photometric"; }
  double Evaluate(const WindowFactorContext& c, SchurSystem* system) const override;
};

class VirtualStereoFactor : public WindowFactor {
 public:
  const char* name() const override { return "virtual_stereo"; }
  double Evaluate(const WindowFactorContext& c, SchurSystem* system) const override;
};

class PoseFactors : public WindowFactor {
 public:
  const char* name() const override { return "pose_factors"; }
  double Evaluate(const WindowFactorContext& c, SchurSystem* system) const override;
  void RemoveKeyframe(int id) override;
  void Add(const PoseFactor& factor) { factors_.push_back(factor); }
  const std::vector<PoseFactor>& factors() const { return factors_; }

 private:
  std::vector<PoseFactor> factors_;
};

class DepthPriors : public WindowFactor {
 public:
  const char* name() const override { return "depth_priors"; }
  double Evaluate(const WindowFactorContext& c, SchurSystem* system) const override;
};

// The gauge (the first keyframe stays where it started, until it is marginalized), the pose of
// held keyframes (WindowKeyframe::hold_weight) and the affine prior (WindowOptions::affine_prior_weight).
class FramePriors : public WindowFactor {
 public:
  const char* name() const override { return "frame_priors"; }
  double Evaluate(const WindowFactorContext& c, SchurSystem* system) const override;
  void RemoveKeyframe(int id) override;
  // Sets the gauge at keyframe `id`'s estimate, when there is none yet.
  void SetGaugeIfNone(const WindowKeyframe& keyframe);

 private:
  int gauge_id_ = -1;
  WindowKeyframe gauge_at_;
};

// The fixed quadratic g^T dx + dx^T H dx / 2 over the keyframes' tangents (8 each) around its
// linearization point (first estimates), re-centred exactly when the window changes.
class MarginalizationPrior : public WindowFactor {
 public:
  const char* name() const override { return "marginalization_prior"; }
  double Evaluate(const WindowFactorContext& c, SchurSystem* system) const override;
  // A keyframe joins the window: no information on it yet, linearized at its estimate.
  void AddKeyframe(const WindowKeyframe& keyframe);
  // After keyframe `index` was eliminated: the new prior `h`, `g` over the others (in order,
  // linearized at `keyframes`' estimates), re-centred exactly on the linearization points: the old
  // ones for the keyframes the old prior involved (with `first_estimates`), the estimates otherwise.
  void Replace(int index, const std::vector<WindowKeyframe>& keyframes, const MatX& h, const VecX& g,
               bool first_estimates);
  // Whether the prior involves keyframe k (its linearization point is then fixed).
  bool Involves(int k) const;
  const WindowKeyframe& linearization_point(int k) const { return at_[k]; }
  int num_keyframes() const { return static_cast<int>(at_.size()); }

 private:
  MatX h_;
  VecX g_;
  std::vector<WindowKeyframe> at_;
};

// The tangent of `now` relative to `at` (left increment of cam_from_world; a, b differences).
Vec8 KeyframeDelta(const WindowKeyframe& now, const WindowKeyframe& at);

}  // namespace d3vo

// The frame factors: the gauge, held keyframes and the affine prior.
#pragma once

#include "vo/factors/factor.h"

namespace d3vo {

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

}  // namespace d3vo

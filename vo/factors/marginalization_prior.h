// What marginalized keyframes and points left on the others: a fixed quadratic prior.
#pragma once

#include <vector>

#include "vo/factors/factor.h"

namespace d3vo {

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

}  // namespace d3vo

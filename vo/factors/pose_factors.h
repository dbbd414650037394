// D3VO's E_pose: relative-pose measurements between keyframes (PoseFactor, vo/window.h).
#pragma once

#include <vector>

#include "vo/factors/factor.h"

namespace d3vo {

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

}  // namespace d3vo

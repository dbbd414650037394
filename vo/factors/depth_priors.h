// The predictor's inverse depth of each point as its prior (1 / (sigma_d d)^2).
#pragma once

#include "vo/factors/factor.h"

namespace d3vo {

class DepthPriors : public WindowFactor {
 public:
  const char* name() const override { return "depth_priors"; }
  double Evaluate(const WindowFactorContext& c, SchurSystem* system) const override;
};

}  // namespace d3vo

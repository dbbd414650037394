// D3VO's virtual stereo term: each point against its host's virtual right image (vo/virtual_stereo.h).
#pragma once

#include "vo/factors/factor.h"

namespace d3vo {

class VirtualStereoFactor : public WindowFactor {
 public:
  const char* name() const override { return "virtual_stereo"; }
  double Evaluate(const WindowFactorContext& c, SchurSystem* system) const override;
};

}  // namespace d3vo

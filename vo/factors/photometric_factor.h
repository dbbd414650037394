// Every active point's pattern against every other keyframe of the window: the photometric energy
// (vo/photometric.h), the blocks that take part chosen per pass.
#pragma once

#include <cstdint>
#include <vector>

#include "vo/factors/factor.h"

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

class PhotometricFactor : public WindowFactor {
 public:
  const char* name() const override { return "photometric"; }
  double Evaluate(const WindowFactorContext& c, SchurSystem* system) const override;
};

}  // namespace d3vo

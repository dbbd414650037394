// splitmix64's finalizer: a well-mixed 64-bit function of a 64-bit value, for counter-based random
// draws (every draw a function of its seed and index, independent of thread count and order).
#pragma once

#include <cstdint>

namespace d3vo {

inline uint64_t SplitMix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

}  // namespace d3vo

// Procedural, tileable, mip-mapped colour textures for the synthetic renderer.
//
// Every pattern has image gradients at all scales (multi-octave noise on top of its structure),
// so direct methods find texture at every pyramid level. Lookups are trilinear: bilinear within
// the two mip levels that bracket the pixel's footprint, which keeps distant surfaces from aliasing.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace d3vo {

struct Rgb {
  float r = 0, g = 0, b = 0;
  Rgb() = default;
  Rgb(float r_, float g_, float b_) : r(r_), g(g_), b(b_) {}
  explicit Rgb(float v) : r(v), g(v), b(v) {}
  Rgb operator+(const Rgb& o) const { return {r + o.r, g + o.g, b + o.b}; }
  Rgb operator-(const Rgb& o) const { return {r - o.r, g - o.g, b - o.b}; }
  Rgb operator*(const Rgb& o) const { return {r * o.r, g * o.g, b * o.b}; }
  Rgb operator*(float s) const { return {r * s, g * s, b * s}; }
  Rgb& operator+=(const Rgb& o) {
    r += o.r, g += o.g, b += o.b;
    return *this;
  }
  // Rec. 601 luma, the grey value the grey cameras see.
  float Luma() const { return 0.299f * r + 0.587f * g + 0.114f * b; }
};
inline Rgb Mix(const Rgb& a, const Rgb& b, float t) { return a * (1.0f - t) + b * t; }

enum class Pattern {
  kAsphalt,
  kBricks,
  kTiles,
  kFoliage,
  kPlaster,
  kConcrete,
  kSmooth,  // Almost uniform: the low-texture phenomenon.
  kWood,
  kBark,
  kGrass,
  kCardboard,
  kPoster,
  kPaint,
  kMetal,
  kGlass,
  kVariation,  // Large-scale brightness variation in [0.6, 1.4], multiplied onto other patterns.
};
const char* PatternName(Pattern pattern);

class Texture {
 public:
  Texture() = default;
  // `size` must be a power of two; `rgb` holds size * size interleaved colours, tileable.
  Texture(int size, std::vector<float> rgb);

  int size() const { return levels_.empty() ? 0 : levels_.front().size; }
  int num_levels() const { return static_cast<int>(levels_.size()); }
  // Colour at texel coordinates (u, v) (wrapping; texel centres at integer + 0.5) for a pixel
  // footprint of `footprint` texels.
  Rgb Sample(float u, float v, float footprint) const;
  // Bilinear within the single nearest mip level: cheaper, for low-frequency textures.
  Rgb SampleCoarse(float u, float v, float footprint) const;
  // Texel of mip level `level` (tests).
  Rgb Texel(int level, int x, int y) const;

 private:
  struct Level {
    int size = 0;
    std::vector<float> rgb;
  };
  Rgb Bilinear(const Level& level, float u, float v) const;
  std::vector<Level> levels_;
};

// The pattern rendered into a `size` x `size` texture; `seed` varies colours and layout.
Texture MakeTexture(Pattern pattern, uint64_t seed, int size = 256);

}  // namespace d3vo

// Procedural, tileable, mip-mapped colour textures for the synthetic renderer.
//
// Every pattern has image gradients at all scales (multi-octave noise on top of its structure),
// so direct methods find texture at every pyramid level. Lookups are trilinear: bilinear within
// the two mip levels that bracket the pixel's footprint, which keeps distant surfaces from aliasing.
#pragma once

#include <algorithm>
#include <cmath>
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

// ---------------------------------------------------------------- inline lookups (hot in the renderer)

// floor() through an integer conversion: std::floor compiles to a slow sequence without SSE4.1,
// and these run several times per pixel. Valid for |x| < 2^31.
inline int FloorToInt(float x) {
  const int i = static_cast<int>(x);
  return i - (x < static_cast<float>(i));
}
inline double FloorFast(double x) {
  const long long i = static_cast<long long>(x);
  return static_cast<double>(i - (x < static_cast<double>(i)));
}

inline Rgb Texture::Bilinear(const Level& level, float u, float v) const {
  const float x = u - 0.5f, y = v - 0.5f;
  const int ix = FloorToInt(x), iy = FloorToInt(y);
  const float tx = x - static_cast<float>(ix), ty = y - static_cast<float>(iy);
  const int mask = level.size - 1;
  const int x0 = ix & mask, y0 = iy & mask;
  const int x1 = (x0 + 1) & mask, y1 = (y0 + 1) & mask;
  const float* r0 = &level.rgb[static_cast<size_t>(y0) * level.size * 3];
  const float* r1 = &level.rgb[static_cast<size_t>(y1) * level.size * 3];
  const float w00 = (1 - tx) * (1 - ty), w10 = tx * (1 - ty), w01 = (1 - tx) * ty, w11 = tx * ty;
  Rgb out;
  out.r = w00 * r0[x0 * 3] + w10 * r0[x1 * 3] + w01 * r1[x0 * 3] + w11 * r1[x1 * 3];
  out.g = w00 * r0[x0 * 3 + 1] + w10 * r0[x1 * 3 + 1] + w01 * r1[x0 * 3 + 1] + w11 * r1[x1 * 3 + 1];
  out.b = w00 * r0[x0 * 3 + 2] + w10 * r0[x1 * 3 + 2] + w01 * r1[x0 * 3 + 2] + w11 * r1[x1 * 3 + 2];
  return out;
}

// log2(x) for x >= 1, piecewise linear between powers of two (exact at them; error < 0.09).
inline float FastLog2(float x) {
  int e = 0;
  const float m = std::frexp(x, &e);  // x = m * 2^e, m in [0.5, 1).
  return static_cast<float>(e - 1) + (2.0f * m - 1.0f);
}

inline Rgb Texture::SampleCoarse(float u, float v, float footprint) const {
  const int last = num_levels() - 1;
  const int level = footprint > 1.0f ? std::min(static_cast<int>(FastLog2(footprint) + 0.5f), last) : 0;
  const float s = 1.0f / static_cast<float>(1 << level);
  return Bilinear(levels_[level], u * s, v * s);
}

inline Rgb Texture::Sample(float u, float v, float footprint) const {
  const int last = num_levels() - 1;
  const float lod = footprint > 1.0f ? std::min(FastLog2(footprint), static_cast<float>(last)) : 0.0f;
  const int l0 = std::min(static_cast<int>(lod), last);
  const float t = lod - static_cast<float>(l0);
  const float s0 = 1.0f / static_cast<float>(1 << l0);
  const Rgb a = Bilinear(levels_[l0], u * s0, v * s0);
  if (t <= 1e-3f || l0 == last) return a;
  const Rgb b = Bilinear(levels_[l0 + 1], u * s0 * 0.5f, v * s0 * 0.5f);
  return Mix(a, b, t);
}

// The pattern rendered into a `size` x `size` texture; `seed` varies colours and layout.
Texture MakeTexture(Pattern pattern, uint64_t seed, int size = 256);

}  // namespace d3vo

#include "tools/synth/texture.h"

#include <algorithm>
#include <cmath>

#include "common/error.h"
#include "common/random.h"

namespace d3vo {
namespace {

float Fade(float t) { return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f); }
float Smoothstep(float a, float b, float x) {
  const float t = std::clamp((x - a) / (b - a), 0.0f, 1.0f);
  return t * t * (3.0f - 2.0f * t);
}

// Value noise on a lattice of period x period cells over [0, period)^2, in [0, 1], tileable.
float LatticeNoise(float x, float y, int period, uint64_t seed) {
  const float fx = std::floor(x), fy = std::floor(y);
  const int ix = static_cast<int>(fx), iy = static_cast<int>(fy);
  const float tx = Fade(x - fx), ty = Fade(y - fy);
  const auto value = [&](int cx, int cy) {
    cx = ((cx % period) + period) % period;
    cy = ((cy % period) + period) % period;
    return static_cast<float>(Hash(seed, static_cast<uint64_t>(cx), static_cast<uint64_t>(cy)) >> 40) /
           static_cast<float>(1 << 24);
  };
  const float a = value(ix, iy), b = value(ix + 1, iy), c = value(ix, iy + 1), d = value(ix + 1, iy + 1);
  return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty;
}

// Fractal noise over a texture of `size` texels: `octaves` octaves starting at `cells` lattice
// cells across the texture, each with half the amplitude. Result in about [0, 1].
float Fbm(float x, float y, int size, int cells, int octaves, uint64_t seed, float gain = 0.5f) {
  float sum = 0, amplitude = 1, norm = 0;
  for (int o = 0; o < octaves && cells <= size; ++o) {
    const float scale = static_cast<float>(cells) / static_cast<float>(size);
    sum += amplitude * LatticeNoise(x * scale, y * scale, cells, Hash(seed, o));
    norm += amplitude;
    amplitude *= gain;
    cells *= 2;
  }
  return sum / norm;
}

float HashUnit(uint64_t seed, int a, int b) {
  return static_cast<float>(Hash(seed, static_cast<uint64_t>(a) * 7919u + 17u, static_cast<uint64_t>(b))) /
         static_cast<float>(UINT64_MAX);
}

Rgb Palette(uint64_t seed, std::initializer_list<Rgb> colours) {
  const std::vector<Rgb> list(colours);
  return list[Hash(seed, 99) % list.size()];
}

Rgb PatternTexel(Pattern pattern, uint64_t seed, int size, int x_index, int y_index) {
  const float x = static_cast<float>(x_index) + 0.5f, y = static_cast<float>(y_index) + 0.5f;
  const float grain = HashUnit(seed, x_index, y_index) - 0.5f;  // Per-texel, for the finest scale.
  switch (pattern) {
    case Pattern::kAsphalt: {
      const float n = Fbm(x, y, size, 8, 6, seed);
      const float stones = HashUnit(seed + 1, x_index, y_index) > 0.94f ? 0.12f : 0.0f;
      const float v = 0.26f + 0.16f * (n - 0.5f) + 0.07f * grain + stones;
      return Rgb(v, v, v * 1.03f);
    }
    case Pattern::kBricks: {
      const int brick_h = std::max(4, size / 16), brick_w = 2 * brick_h, mortar = std::max(1, brick_h / 8);
      const int row = y_index / brick_h;
      const int xs = x_index + (row % 2) * (brick_w / 2);
      const int col = xs / brick_w;
      const bool is_mortar = (y_index % brick_h) < mortar || (xs % brick_w) < mortar;
      const float n = Fbm(x, y, size, 16, 5, seed);
      if (is_mortar) return Rgb(0.62f + 0.1f * (n - 0.5f));
      const Rgb base = Palette(seed, {{0.55f, 0.25f, 0.18f}, {0.62f, 0.36f, 0.24f}, {0.48f, 0.30f, 0.26f}});
      const float brick = 0.75f + 0.5f * HashUnit(seed + 2, row, col);
      return base * (brick * (0.85f + 0.3f * n) + 0.15f * grain);
    }
    case Pattern::kTiles: {
      const int tile = std::max(8, size / 4), grout = std::max(1, tile / 20);
      const int tx = x_index / tile, ty = y_index / tile;
      const bool is_grout = (x_index % tile) < grout || (y_index % tile) < grout;
      const float n = Fbm(x, y, size, 16, 5, seed);
      if (is_grout) return Rgb(0.25f + 0.05f * n);
      const Rgb base = Palette(seed, {{0.78f, 0.74f, 0.66f}, {0.62f, 0.64f, 0.66f}, {0.55f, 0.62f, 0.72f}});
      const float t = 0.8f + 0.35f * HashUnit(seed + 3, tx, ty);
      return base * (t * (0.88f + 0.24f * n) + 0.06f * grain);
    }
    case Pattern::kFoliage: {
      const float n = Fbm(x, y, size, 8, 6, seed, 0.6f);
      const float leaves = Smoothstep(0.38f, 0.62f, n);
      const Rgb dark(0.05f, 0.13f, 0.04f), light(0.28f, 0.48f, 0.14f);
      return Mix(dark, light, leaves) * (1.0f + 0.15f * grain);
    }
    case Pattern::kPlaster: {
      const Rgb base = Palette(seed, {{0.85f, 0.80f, 0.68f},
                                      {0.75f, 0.78f, 0.80f},
                                      {0.82f, 0.70f, 0.62f},
                                      {0.70f, 0.74f, 0.62f},
                                      {0.88f, 0.86f, 0.82f}});
      const float n = Fbm(x, y, size, 4, 7, seed);
      return base * (0.82f + 0.36f * n + 0.06f * grain);
    }
    case Pattern::kConcrete: {
      const float n = Fbm(x, y, size, 4, 7, seed);
      const float stains = Smoothstep(0.55f, 0.8f, Fbm(x, y, size, 4, 3, seed + 7));
      const float v = 0.52f + 0.22f * (n - 0.5f) - 0.12f * stains + 0.05f * grain;
      return Rgb(v, v * 0.99f, v * 0.97f);
    }
    case Pattern::kSmooth: {
      const float n = Fbm(x, y, size, 2, 3, seed);
      const float v = 0.66f + 0.015f * (n - 0.5f);
      return Rgb(v, v, v * 0.98f);
    }
    case Pattern::kWood: {
      const float warp = Fbm(x, y, size, 4, 4, seed);
      const float rings = 0.5f + 0.5f * std::sin(6.2831853f * (8.0f * y / size + 3.0f * warp));
      const Rgb a(0.45f, 0.30f, 0.16f), b(0.62f, 0.45f, 0.26f);
      return Mix(a, b, rings) * (1.0f + 0.15f * grain);
    }
    case Pattern::kBark: {
      const float streak = Fbm(x * 8.0f, y * 0.5f, size * 8, 16, 5, seed);
      const float v = 0.2f + 0.25f * streak + 0.06f * grain;
      return Rgb(v * 1.1f, v * 0.85f, v * 0.6f);
    }
    case Pattern::kGrass: {
      const float n = Fbm(x, y, size, 8, 6, seed);
      const float patches = Fbm(x, y, size, 2, 2, seed + 5);
      const Rgb green(0.22f, 0.36f, 0.12f), dirt(0.40f, 0.33f, 0.22f);
      return Mix(green, dirt, Smoothstep(0.4f, 0.75f, patches)) * (0.75f + 0.5f * n + 0.2f * grain);
    }
    case Pattern::kCardboard: {
      const float n = Fbm(x, y, size, 8, 5, seed);
      const bool tape = std::abs(x - size * 0.5f) < size * 0.06f;
      const Rgb base = tape ? Rgb(0.72f, 0.64f, 0.46f) : Rgb(0.56f, 0.42f, 0.27f);
      return base * (0.88f + 0.24f * n + 0.06f * grain);
    }
    case Pattern::kPoster: {
      // Overlapping coloured rectangles and discs on a light background: many corners.
      Rgb colour(0.9f, 0.9f, 0.86f);
      Rng rng(seed);
      for (int k = 0; k < 14; ++k) {
        const float cx = rng.Uniform(0, size), cy = rng.Uniform(0, size);
        const float w = rng.Uniform(0.05, 0.3) * size, h = rng.Uniform(0.05, 0.3) * size;
        const Rgb c(rng.Uniform(0.05, 0.95), rng.Uniform(0.05, 0.95), rng.Uniform(0.05, 0.95));
        const bool disc = rng.Chance(0.4);
        const float dx = x - cx, dy = y - cy;
        const bool inside =
            disc ? dx * dx + dy * dy < 0.25f * w * w : std::abs(dx) < w * 0.5f && std::abs(dy) < h * 0.5f;
        if (inside) colour = c;
      }
      return colour * (0.95f + 0.1f * Fbm(x, y, size, 16, 4, seed + 1) + 0.04f * grain);
    }
    case Pattern::kPaint: {
      const float n = Fbm(x, y, size, 4, 5, seed);
      return Rgb(0.9f + 0.1f * n + 0.02f * grain);
    }
    case Pattern::kMetal: {
      const float brushed = Fbm(x * 0.25f, y * 4.0f, size, 8, 5, seed);
      return Rgb(0.45f + 0.3f * brushed + 0.04f * grain);
    }
    case Pattern::kGlass: {
      const float n = Fbm(x, y, size, 4, 6, seed) + 0.15f * grain;
      return Rgb(0.10f + 0.1f * n, 0.13f + 0.1f * n, 0.17f + 0.1f * n);
    }
    case Pattern::kVariation: {
      const float n = Fbm(x, y, size, 2, 4, seed);
      return Rgb(0.6f + 0.8f * n);
    }
  }
  return Rgb(0.5f);
}

}  // namespace

const char* PatternName(Pattern pattern) {
  switch (pattern) {
    case Pattern::kAsphalt:
      return "asphalt";
    case Pattern::kBricks:
      return "bricks";
    case Pattern::kTiles:
      return "tiles";
    case Pattern::kFoliage:
      return "foliage";
    case Pattern::kPlaster:
      return "plaster";
    case Pattern::kConcrete:
      return "concrete";
    case Pattern::kSmooth:
      return "smooth";
    case Pattern::kWood:
      return "wood";
    case Pattern::kBark:
      return "bark";
    case Pattern::kGrass:
      return "grass";
    case Pattern::kCardboard:
      return "cardboard";
    case Pattern::kPoster:
      return "poster";
    case Pattern::kPaint:
      return "paint";
    case Pattern::kMetal:
      return "metal";
    case Pattern::kGlass:
      return "glass";
    case Pattern::kVariation:
      return "variation";
  }
  return "?";
}

Texture::Texture(int size, std::vector<float> rgb) {
  D3VO_CHECK(size > 0 && (size & (size - 1)) == 0, "texture size " << size << " is not a power of two");
  D3VO_CHECK(rgb.size() == static_cast<size_t>(size) * size * 3, "texture data has " << rgb.size() << " values");
  levels_.push_back({size, std::move(rgb)});
  while (levels_.back().size > 1) {
    const Level& fine = levels_.back();
    Level coarse;
    coarse.size = fine.size / 2;
    coarse.rgb.resize(static_cast<size_t>(coarse.size) * coarse.size * 3);
    for (int y = 0; y < coarse.size; ++y) {
      for (int x = 0; x < coarse.size; ++x) {
        for (int c = 0; c < 3; ++c) {
          const auto at = [&](int xx, int yy) { return fine.rgb[(static_cast<size_t>(yy) * fine.size + xx) * 3 + c]; };
          coarse.rgb[(static_cast<size_t>(y) * coarse.size + x) * 3 + c] =
              0.25f * (at(2 * x, 2 * y) + at(2 * x + 1, 2 * y) + at(2 * x, 2 * y + 1) + at(2 * x + 1, 2 * y + 1));
        }
      }
    }
    levels_.push_back(std::move(coarse));
  }
}

Rgb Texture::Texel(int level, int x, int y) const {
  const Level& l = levels_.at(level);
  const int mask = l.size - 1;
  const float* p = &l.rgb[(static_cast<size_t>(y & mask) * l.size + (x & mask)) * 3];
  return Rgb(p[0], p[1], p[2]);
}

Texture MakeTexture(Pattern pattern, uint64_t seed, int size) {
  std::vector<float> rgb(static_cast<size_t>(size) * size * 3);
  for (int y = 0; y < size; ++y) {
    for (int x = 0; x < size; ++x) {
      Rgb c = PatternTexel(pattern, seed, size, x, y);
      float* p = &rgb[(static_cast<size_t>(y) * size + x) * 3];
      p[0] = std::clamp(c.r, 0.0f, pattern == Pattern::kVariation ? 2.0f : 1.0f);
      p[1] = std::clamp(c.g, 0.0f, pattern == Pattern::kVariation ? 2.0f : 1.0f);
      p[2] = std::clamp(c.b, 0.0f, pattern == Pattern::kVariation ? 2.0f : 1.0f);
    }
  }
  return Texture(size, std::move(rgb));
}

}  // namespace d3vo

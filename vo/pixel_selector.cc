#include "vo/pixel_selector.h"

#include <algorithm>
#include <cmath>

#include "common/config.h"
#include "common/error.h"
#include "common/random.h"
#include "vo/photometric.h"

namespace d3vo {
namespace {

// Per-pixel threshold on |grad I|: the region median plus an offset, smoothed over 3x3 regions.
std::vector<float> Thresholds(const GradientImage& image, const std::vector<float>& magnitude,
                              const PixelSelectorOptions& o) {
  const int w = image.width(), h = image.height(), rs = o.region_size;
  const int nx = (w + rs - 1) / rs, ny = (h + rs - 1) / rs;
  std::vector<float> median(static_cast<size_t>(nx) * ny);
  std::vector<float> values;
  for (int ry = 0; ry < ny; ++ry) {
    for (int rx = 0; rx < nx; ++rx) {
      values.clear();
      for (int y = ry * rs; y < std::min(h, (ry + 1) * rs); ++y) {
        for (int x = rx * rs; x < std::min(w, (rx + 1) * rs); ++x) {
          values.push_back(magnitude[static_cast<size_t>(y) * w + x]);
        }
      }
      const auto middle = values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2);
      std::nth_element(values.begin(), middle, values.end());
      median[static_cast<size_t>(ry) * nx + rx] = *middle;
    }
  }
  std::vector<float> smoothed(median.size());
  for (int ry = 0; ry < ny; ++ry) {
    for (int rx = 0; rx < nx; ++rx) {
      float sum = 0;
      int count = 0;
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const int x = rx + dx, y = ry + dy;
          if (x < 0 || y < 0 || x >= nx || y >= ny) continue;
          sum += median[static_cast<size_t>(y) * nx + x], ++count;
        }
      }
      smoothed[static_cast<size_t>(ry) * nx + rx] = sum / count + static_cast<float>(o.threshold_offset);
    }
  }
  std::vector<float> per_pixel(static_cast<size_t>(w) * h);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      per_pixel[static_cast<size_t>(y) * w + x] = smoothed[static_cast<size_t>(y / rs) * nx + x / rs];
    }
  }
  return per_pixel;
}

// One pass at block size `block`: returns the selected pixels.
std::vector<SelectedPixel> SelectWithBlock(const GradientImage& image, const std::vector<float>& magnitudes,
                                           const std::vector<float>& thresholds, const PixelSelectorOptions& o,
                                           int block) {
  const int w = image.width(), h = image.height();
  std::vector<SelectedPixel> out;
  // Which blocks of the finest size hold a pick: the coarser blocks nest them exactly.
  const int cells_x = (w + block - 1) / block, cells_y = (h + block - 1) / block;
  std::vector<char> taken(static_cast<size_t>(cells_x) * cells_y, 0);
  // Try the finest block size, then blocks of 2 and 4 times the size with lower thresholds.
  for (int level = 0; level < 3; ++level) {
    const int size = block << level;
    const float factor = static_cast<float>(std::pow(o.coarse_factor, level));
    for (int by = 0; by * size < h; ++by) {
      for (int bx = 0; bx * size < w; ++bx) {
        // Skip blocks that already hold a finer-level pick.
        bool has = false;
        for (int cy = by << level; cy < std::min((by + 1) << level, cells_y) && !has; ++cy) {
          for (int cx = bx << level; cx < std::min((bx + 1) << level, cells_x); ++cx) {
            if (taken[static_cast<size_t>(cy) * cells_x + cx]) {
              has = true;
              break;
            }
          }
        }
        if (has) continue;
        int best_x = -1, best_y = -1;
        float best = 0;
        const uint64_t hash =
            Mix64(o.seed ^ Mix64((static_cast<uint64_t>(level) << 40) ^ (static_cast<uint64_t>(by) << 20) ^ bx));
        const double angle = static_cast<double>(hash >> 11) * (6.283185307179586 / 9007199254740992.0);
        const float dx = static_cast<float>(std::cos(angle)), dy = static_cast<float>(std::sin(angle));
        for (int y = std::max(by * size, o.border); y < std::min((by + 1) * size, h - o.border); ++y) {
          for (int x = std::max(bx * size, o.border); x < std::min((bx + 1) * size, w - o.border); ++x) {
            const size_t i = static_cast<size_t>(y) * w + x;
            const float magnitude = magnitudes[i];
            if (magnitude < thresholds[i] * factor) continue;
            const float gx = image.at(x, y, 1), gy = image.at(x, y, 2);
            // Strongest along the block's direction, so that picks have varied gradient directions.
            const float along = std::abs(gx * dx + gy * dy) + 0.1f * magnitude;
            if (along > best) best = along, best_x = x, best_y = y;
          }
        }
        if (best_x < 0) continue;
        taken[static_cast<size_t>(best_y / block) * cells_x + best_x / block] = 1;
        SelectedPixel p;
        p.uv = Vec2(best_x, best_y);
        p.block_level = level;
        p.gradient = magnitudes[static_cast<size_t>(best_y) * w + best_x];
        out.push_back(p);
      }
    }
  }
  return out;
}

}  // namespace

void PixelSelectorOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "target_points", target_points, 10, 1000000);
  CheckRange(prefix, "region_size", region_size, 8, 512);
  CheckRange(prefix, "threshold_offset", threshold_offset, 0.0, 255.0);
  CheckRange(prefix, "coarse_factor", coarse_factor, 0.1, 1.0);
  CheckRange(prefix, "border", border, kPatternRadius + 2, 64);
}

std::vector<SelectedPixel> SelectPixels(const Frame& frame, const PixelSelectorOptions& options) {
  const GradientImage& image = frame.level(0);
  std::vector<float> magnitudes(static_cast<size_t>(image.width()) * image.height());
  for (int y = 0; y < image.height(); ++y) {
    const float* row = image.row(y);
    for (int x = 0; x < image.width(); ++x) {
      const float gx = row[3 * x + 1], gy = row[3 * x + 2];
      magnitudes[static_cast<size_t>(y) * image.width() + x] = std::sqrt(gx * gx + gy * gy);
    }
  }
  const std::vector<float> thresholds = Thresholds(image, magnitudes, options);
  const double area = static_cast<double>(image.width() - 2 * options.border) * (image.height() - 2 * options.border);
  // Blocks of size s give at most area / s^2 points; start there and adapt to the texture.
  int block = std::max(1, static_cast<int>(std::lround(std::sqrt(area / options.target_points))));
  std::vector<SelectedPixel> best;
  for (int attempt = 0; attempt < 4; ++attempt) {
    std::vector<SelectedPixel> picked = SelectWithBlock(image, magnitudes, thresholds, options, block);
    const double ratio = static_cast<double>(picked.size()) / options.target_points;
    if (best.empty() ||
        std::abs(std::log(std::max(ratio, 1e-3))) <
            std::abs(std::log(std::max(static_cast<double>(best.size()) / options.target_points, 1e-3)))) {
      best = std::move(picked);
    }
    if (ratio > 0.8 && ratio < 1.25) break;
    const int next = std::max(1, static_cast<int>(std::lround(block * std::sqrt(std::max(ratio, 0.05)))));
    if (next == block) break;
    block = next;
  }
  // Too many: keep a deterministic, spatially uniform subset.
  if (static_cast<int>(best.size()) > options.target_points) {
    std::vector<std::pair<uint64_t, size_t>> keys;
    for (size_t i = 0; i < best.size(); ++i) keys.push_back({Mix64(options.seed * 7919 + i), i});
    std::sort(keys.begin(), keys.end());
    keys.resize(options.target_points);
    std::vector<size_t> keep;
    for (const auto& k : keys) keep.push_back(k.second);
    std::sort(keep.begin(), keep.end());
    std::vector<SelectedPixel> subset;
    for (size_t i : keep) subset.push_back(best[i]);
    best = std::move(subset);
  }
  return best;
}

}  // namespace d3vo

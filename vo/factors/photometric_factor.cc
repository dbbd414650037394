#include "vo/factors/photometric_factor.h"

#include <algorithm>
#include <cmath>

#include "common/error.h"
#include "vo/photometric.h"

namespace d3vo {

namespace {

// One host-target pair: its geometry and relative brightness at the state (computed at first
// use), the maps from its relative parameters to the absolute ones at the linearization points,
// and the normal equations accumulated in the relative parameters over its blocks (converted to
// absolute ones once per pair, not once per residual).
struct PairCache {
  bool ready = false, used = false;
  SE3 target_from_host;
  Mat3 rotation;
  AffineBrightness affine;
  Mat8 m_host, m_target;
  Mat8 h = Mat8::Zero();  // Upper triangle.
  Vec8 g = Vec8::Zero();
};

// The residuals of one point's pattern in one target keyframe.
struct BlockResiduals {
  PixelResidual pixel[kPatternSize];
  bool ok[kPatternSize];
  int valid = 0;
  double squared = 0.0;
};

void EvaluateBlock(const WindowPoint& p, double idepth, const WindowKeyframe& target, const PairCache& pair,
                   bool jacobians, BlockResiduals* b) {
  for (int j = 0; j < kPatternSize; ++j) {
    b->ok[j] = EvaluatePixelResidual(target.frame->camera(0), target.frame->level(0), pair.rotation,
                                     pair.target_from_host.translation(), p.rays[j], idepth * p.idepth_ratio[j],
                                     p.host_intensity[j], pair.affine, jacobians, &b->pixel[j], 2.0);
    if (b->ok[j]) ++b->valid, b->squared += b->pixel[j].r * b->pixel[j].r;
  }
}

// The pixels of an observed block (at least half the pattern inside the target) whose RMS is
// within the threshold; 0 otherwise. Counts the pass's observed and dropped blocks.
uint8_t ChooseMask(const BlockResiduals& b, PhotometricPass* pass, double threshold) {
  if (b.valid < kPatternSize / 2) return 0;  // Mostly outside the target: not observed there.
  const double rms = std::sqrt(b.squared / b.valid);
  if (pass->block_rms) pass->block_rms->push_back(rms);
  if (rms > threshold) {
    ++pass->dropped_blocks;
    return 0;
  }
  uint8_t mask = 0;
  for (int j = 0; j < kPatternSize; ++j) mask |= b.ok[j] ? (1 << j) : 0;
  return mask;
}

double BlockEnergy(const WindowPoint& p, const BlockResiduals& b, uint8_t mask, double huber, double outlier_cost) {
  double e = 0.0;
  for (int j = 0; j < kPatternSize; ++j) {
    if (mask >> j & 1) e += p.weight[j] * (b.ok[j] ? HuberCost(b.pixel[j].r, huber) : outlier_cost);
  }
  return e;
}

// Adds a block's normal equations: its frame part to the pair's accumulation, its point part and
// point-frame coupling to the system.
void LinearizeBlock(const WindowPoint& p, const BlockResiduals& b, uint8_t mask, double huber, double inv_variance,
                    int point, int host, int target, PairCache* pair, SchurSystem* system) {
  Mat8 h_rel = Mat8::Zero();
  Vec8 g_rel = Vec8::Zero(), c_rel = Vec8::Zero();
  double h_point = 0.0, g_point = 0.0;
  Eigen::Matrix<double, 8, 1> j;
  for (int jj = 0; jj < kPatternSize; ++jj) {
    if (!(mask >> jj & 1) || !b.ok[jj]) continue;
    const PixelResidual& res = b.pixel[jj];
    const double w = inv_variance * p.weight[jj] * HuberWeight(res.r, huber);
    j.head<6>() = res.d_xi.transpose();
    j(6) = res.d_a;
    j(7) = res.d_b;
    const double jd = res.d_idepth * p.idepth_ratio[jj];
    AddOuterProductUpper<8>(&h_rel, j, w);
    g_rel += w * res.r * j;
    c_rel += w * jd * j;
    h_point += w * jd * jd;
    g_point += w * jd * res.r;
  }
  pair->h += h_rel;
  pair->g += g_rel;
  system->AddPointTerms(point, host, target, pair->m_host, pair->m_target, c_rel, h_point, g_point);
}

}  // namespace

// One function on purpose (about 95 lines): the loop over point-frame blocks (parallel over points)
// with each host-target pair's cache and accumulation, which the helpers above work on.
double PhotometricFactor::Evaluate(const WindowFactorContext& c, SchurSystem* system) const {
  D3VO_CHECK(c.photometric != nullptr && c.photometric->masks != nullptr, "photometric factor without a pass");
  const WindowOptions& options = *c.options;
  const std::vector<WindowKeyframe>& keyframes = *c.keyframes;
  PhotometricPass* pass = c.photometric;
  const int nk = static_cast<int>(keyframes.size());
  const int np = static_cast<int>(c.points.size());
  const bool decide = pass->masks->empty();
  std::vector<uint8_t>* decided = decide ? pass->masks : pass->decided_masks;
  const std::vector<uint8_t>* fixed = decide ? nullptr : pass->masks;
  if (decided) decided->assign(static_cast<size_t>(np) * nk, 0);
  const double threshold = pass->block_threshold > 0 ? pass->block_threshold : options.outlier_threshold;
  const double outlier_cost = HuberCost(options.outlier_threshold, options.huber);
  const double inv_variance = 1.0 / (options.residual_sigma * options.residual_sigma);
  std::vector<PairCache> pairs(static_cast<size_t>(nk) * nk);
  double fixed_energy = 0.0, decided_energy = 0.0;
  BlockResiduals b;
  auto pair_of = [&](int h, int t) -> PairCache& {
    PairCache& pair = pairs[static_cast<size_t>(h) * nk + t];
    if (!pair.ready) {
      pair.target_from_host = keyframes[t].cam_from_world * keyframes[h].cam_from_world.inverse();
      pair.rotation = pair.target_from_host.rotation().matrix();
      pair.affine =
          AffineBrightness::Relative(keyframes[h].a, keyframes[h].b, keyframes[t].a, keyframes[t].b).WithScale();
      pair.ready = true;
    }
    return pair;
  };
  // Target-major order: the lookups of consecutive points fall close together in one target image
  // (the images of a window do not fit in the cache together).
  for (int t = 0; t < nk; ++t) {
    const GradientImage& image = keyframes[t].frame->level(0);
    const PinholeCamera& camera = keyframes[t].frame->camera(0);
    // The target pixels a block reads (its pattern's bilinear footprint) are requested a few
    // blocks ahead: the points' projections hop across an image larger than the cache.
    auto prefetch = [&](int k) {
      if (k >= np || c.hosts[k] == t) return;
      if (!decided && (*fixed)[static_cast<size_t>(k) * nk + t] == 0) return;  // Not evaluated.
      const PairCache& pair = pair_of(c.hosts[k], t);
      const Vec3 y = pair.rotation * c.points[k]->rays[4] + (*c.idepths)[k] * pair.target_from_host.translation();
      if (!(y.z() > 1e-9)) return;
      const double pu = camera.fx() * y.x() / y.z() + camera.cx(), pv = camera.fy() * y.y() / y.z() + camera.cy();
      if (!(pu >= 3 && pv >= 3 && pu < image.width() - 4 && pv < image.height() - 4)) return;
      const int u = static_cast<int>(pu), v = static_cast<int>(pv);
      for (int dy = -2; dy <= 3; ++dy) {
        const float* row = image.row(v + dy) + 3 * (u - 2);
        __builtin_prefetch(row);
        __builtin_prefetch(row + 17);
      }
    };
    constexpr int kAhead = 6;
    for (int k = 0; k < kAhead; ++k) prefetch(k);
    for (int i = 0; i < np; ++i) {
      prefetch(i + kAhead);
      const int h = c.hosts[i];
      if (t == h) continue;
      const size_t block = static_cast<size_t>(i) * nk + t;
      const uint8_t fixed_mask = fixed ? (*fixed)[block] : 0;
      if (!decided && fixed_mask == 0) continue;
      const WindowPoint& p = *c.points[i];
      PairCache& pair = pair_of(h, t);
      b.valid = 0, b.squared = 0.0;
      EvaluateBlock(p, (*c.idepths)[i], keyframes[t], pair, system != nullptr, &b);
      uint8_t new_mask = 0;
      if (decided) (*decided)[block] = new_mask = ChooseMask(b, pass, threshold);
      if (fixed) fixed_energy += BlockEnergy(p, b, fixed_mask, options.huber, outlier_cost);
      if (decided) decided_energy += BlockEnergy(p, b, new_mask, options.huber, outlier_cost);
      const uint8_t mask = decided ? new_mask : fixed_mask;
      if (mask == 0) continue;
      ++pass->used_blocks;
      if (!system) continue;
      if (!pair.used) {
        pair.used = true;
        const WindowKeyframe& lh = *c.linearize_at[h];
        const WindowKeyframe& lt = *c.linearize_at[t];
        RelativeParameterMaps((lt.cam_from_world * lh.cam_from_world.inverse()).Adjoint(), lt.a - lh.a, lh.b,
                              &pair.m_host, &pair.m_target);
      }
      LinearizeBlock(p, b, mask, options.huber, inv_variance, i, h, t, &pair, system);
    }
  }
  if (system) {
    for (int h = 0; h < nk; ++h) {
      for (int t = 0; t < nk; ++t) {
        const PairCache& pair = pairs[static_cast<size_t>(h) * nk + t];
        if (!pair.used) continue;
        const Mat8 full = pair.h.selfadjointView<Eigen::Upper>();
        system->AddRelativePairBlock(h, t, pair.m_host, pair.m_target, full, pair.g);
      }
    }
  }
  pass->decided_energy = inv_variance * decided_energy;
  return inv_variance * (decide ? decided_energy : fixed_energy);
}

}  // namespace d3vo

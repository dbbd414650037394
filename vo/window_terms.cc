#include "vo/window_terms.h"

#include <algorithm>
#include <cmath>

#include "common/error.h"
#include "vo/photometric.h"

namespace d3vo {

Vec8 KeyframeDelta(const WindowKeyframe& now, const WindowKeyframe& at) {
  Vec8 d;
  d.head<6>() = (now.cam_from_world * at.cam_from_world.inverse()).Log();
  d(6) = now.a - at.a;
  d(7) = now.b - at.b;
  return d;
}

// ---------------------------------------------------------------------------------------------
// Photometric blocks.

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

// ---------------------------------------------------------------------------------------------
// Point factors.

double VirtualStereoFactor::Evaluate(const WindowFactorContext& c, SchurSystem* system) const {
  const WindowOptions& options = *c.options;
  const double lambda = options.virtual_stereo_weight / (options.residual_sigma * options.residual_sigma);
  if (!(lambda > 0)) return 0.0;
  const double outlier_cost = HuberCost(options.outlier_threshold, options.huber);
  double energy = 0.0;
  for (size_t i = 0; i < c.points.size(); ++i) {
    const WindowPoint& p = *c.points[i];
    const VirtualStereoImage* v = (*c.keyframes)[c.hosts[i]].virtual_stereo.get();
    if (v == nullptr) continue;
    const double idepth = (*c.idepths)[i];
    double h = 0.0, g = 0.0;
    for (int j = 0; j < kPatternSize; ++j) {
      const Vec2 q = p.uv + Vec2(kPattern[j][0], kPattern[j][1]);
      double r = 0.0, jd = 0.0;
      const double w = lambda * p.weight[j];
      if (!EvaluateVirtualStereoResidual(*v, q, idepth * p.idepth_ratio[j], p.host_intensity[j], &r,
                                         system ? &jd : nullptr)) {
        energy += w * outlier_cost;  // As a photometric pixel that left its target.
        continue;
      }
      energy += w * HuberCost(r, options.huber);
      if (!system) continue;
      jd *= p.idepth_ratio[j];
      const double wh = w * HuberWeight(r, options.huber);
      h += wh * jd * jd;
      g += wh * jd * r;
    }
    if (system) system->AddPointOnly(static_cast<int>(i), h, g);
  }
  return energy;
}

double DepthPriors::Evaluate(const WindowFactorContext& c, SchurSystem* system) const {
  const WindowOptions& options = *c.options;
  if (!(options.depth_prior_weight > 0)) return 0.0;
  double energy = 0.0;
  for (size_t i = 0; i < c.points.size(); ++i) {
    const double prior = c.points[i]->idepth_prior;
    if (!(prior > 0)) continue;
    const double sigma = options.depth_prior_sigma * prior;
    const double w = options.depth_prior_weight / (sigma * sigma);
    const double r = (*c.idepths)[i] - prior;
    energy += 0.5 * w * r * r;
    if (system) system->AddPointPrior(static_cast<int>(i), r, w);
  }
  return energy;
}

// ---------------------------------------------------------------------------------------------
// Frame factors.

double PoseFactors::Evaluate(const WindowFactorContext& c, SchurSystem* system) const {
  const WindowOptions& options = *c.options;
  if (!(options.pose_factor_weight > 0) || factors_.empty()) return 0.0;
  const std::vector<WindowKeyframe>& keyframes = *c.keyframes;
  const double scale = options.pose_factor_weight;
  double energy = 0.0;
  for (const PoseFactor& f : factors_) {
    int first = -1, second = -1;
    for (int k = 0; k < static_cast<int>(keyframes.size()); ++k) {
      if (keyframes[k].id == f.first_id) first = k;
      if (keyframes[k].id == f.second_id) second = k;
    }
    if (first < 0 || second < 0) continue;
    if (c.only_frame >= 0 && first != c.only_frame && second != c.only_frame) continue;
    const SE3 relative = keyframes[second].cam_from_world * keyframes[first].cam_from_world.inverse();
    const Vec6 e = (relative * f.second_from_first.inverse()).Log();
    const Mat6 lambda = scale * f.information;
    energy += 0.5 * e.dot(lambda * e);
    if (!system) continue;
    // e(relative') ~ e + J_l(e)^-1 d(relative), and d(relative) = M_second d(second) + M_first
    // d(first) as for the photometric pairs (at the linearization points).
    const WindowKeyframe& lf = *c.linearize_at[first];
    const WindowKeyframe& ls = *c.linearize_at[second];
    Mat8 m_first, m_second;
    RelativeParameterMaps((ls.cam_from_world * lf.cam_from_world.inverse()).Adjoint(), 0.0, 0.0, &m_first, &m_second);
    m_first.bottomRows<2>().setZero(), m_second.bottomRows<2>().setZero();
    const Mat6 j = SE3::LeftJacobian(e).inverse();
    Mat8 h_rel = Mat8::Zero();
    Vec8 g_rel = Vec8::Zero();
    h_rel.topLeftCorner<6, 6>() = j.transpose() * lambda * j;
    g_rel.head<6>() = j.transpose() * lambda * e;
    system->AddRelativePairBlock(first, second, m_first, m_second, h_rel, g_rel);
  }
  return energy;
}

void PoseFactors::RemoveKeyframe(int id) {
  factors_.erase(std::remove_if(factors_.begin(), factors_.end(),
                                [&](const PoseFactor& f) { return f.first_id == id || f.second_id == id; }),
                 factors_.end());
}

void FramePriors::SetGaugeIfNone(const WindowKeyframe& keyframe) {
  if (gauge_id_ >= 0) return;
  gauge_id_ = keyframe.id;
  gauge_at_ = keyframe;
}

void FramePriors::RemoveKeyframe(int id) {
  if (id == gauge_id_) gauge_id_ = -1;
}

double FramePriors::Evaluate(const WindowFactorContext& c, SchurSystem* system) const {
  const WindowOptions& options = *c.options;
  const std::vector<WindowKeyframe>& keyframes = *c.keyframes;
  double energy = 0.0;
  for (int k = 0; k < static_cast<int>(keyframes.size()); ++k) {
    if (c.only_frame >= 0 && k != c.only_frame) continue;
    const WindowKeyframe& kf = keyframes[k];
    if (kf.id == gauge_id_ && options.gauge_weight > 0) {
      const Vec8 d = KeyframeDelta(kf, gauge_at_);
      energy += 0.5 * options.gauge_weight * d.squaredNorm();
      if (system) system->AddFrameDiagonalPrior(k, Vec8::Constant(options.gauge_weight), d);
    }
    if (kf.hold_weight > 0) {
      WindowKeyframe at = kf;
      at.cam_from_world = kf.hold_pose;
      const Vec8 d = KeyframeDelta(kf, at);  // Affine part 0: only the pose is held.
      Vec8 w = Vec8::Zero();
      w.head<6>().setConstant(kf.hold_weight);
      energy += 0.5 * kf.hold_weight * d.head<6>().squaredNorm();
      if (system) system->AddFrameDiagonalPrior(k, w, d);
    }
    if (options.affine_prior_weight > 0) {
      Vec8 w = Vec8::Zero();
      w(6) = options.affine_prior_weight, w(7) = options.affine_prior_weight * 1e-4;
      Vec8 d = Vec8::Zero();
      d(6) = kf.a, d(7) = kf.b;
      energy += 0.5 * (w(6) * d(6) * d(6) + w(7) * d(7) * d(7));
      if (system) system->AddFrameDiagonalPrior(k, w, d);
    }
  }
  return energy;
}

// ---------------------------------------------------------------------------------------------
// The marginalization prior.

void MarginalizationPrior::AddKeyframe(const WindowKeyframe& keyframe) {
  at_.push_back(keyframe);
  const int n = kFrameParams * static_cast<int>(at_.size());
  MatX h = MatX::Zero(n, n);
  VecX g = VecX::Zero(n);
  if (h_.size() > 0) {
    h.topLeftCorner(h_.rows(), h_.cols()) = h_;
    g.head(g_.size()) = g_;
  }
  h_ = std::move(h), g_ = std::move(g);
}

bool MarginalizationPrior::Involves(int k) const {
  if (h_.rows() < kFrameParams * (k + 1)) return false;
  return h_.block<kFrameParams, kFrameParams>(kFrameParams * k, kFrameParams * k).cwiseAbs().maxCoeff() > 0;
}

void MarginalizationPrior::Replace(int index, const std::vector<WindowKeyframe>& keyframes, const MatX& h,
                                   const VecX& g, bool first_estimates) {
  std::vector<WindowKeyframe> at;
  VecX centre(h.rows());
  for (int k = 0; k < static_cast<int>(keyframes.size()); ++k) {
    if (k == index) continue;
    at.push_back(first_estimates && Involves(k) ? at_[k] : keyframes[k]);
    centre.segment<8>(kFrameParams * (static_cast<int>(at.size()) - 1)) = KeyframeDelta(keyframes[k], at.back());
  }
  h_ = h;
  g_ = g - h * centre;
  at_ = std::move(at);
}

double MarginalizationPrior::Evaluate(const WindowFactorContext& c, SchurSystem* system) const {
  if (h_.size() == 0 || h_.isZero(0)) return 0.0;
  const std::vector<WindowKeyframe>& keyframes = *c.keyframes;
  const int nk = static_cast<int>(keyframes.size());
  D3VO_CHECK(nk == num_keyframes(), "marginalization prior over " << num_keyframes() << " keyframes, window " << nk);
  VecX dx(kFrameParams * nk);
  for (int k = 0; k < nk; ++k) dx.segment<8>(kFrameParams * k) = KeyframeDelta(keyframes[k], at_[k]);
  if (system) system->AddFramePrior(h_, g_ + h_ * dx);
  return g_.dot(dx) + 0.5 * dx.dot(h_ * dx);
}

}  // namespace d3vo

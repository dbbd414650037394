#include "vo/window.h"

#include <algorithm>
#include <cmath>

#include "common/config.h"
#include "common/error.h"

namespace d3vo {
namespace {

Vec8 KeyframeDelta(const WindowKeyframe& now, const WindowKeyframe& at) {
  Vec8 d;
  d.head<6>() = (now.cam_from_world * at.cam_from_world.inverse()).Log();
  d(6) = now.a - at.a;
  d(7) = now.b - at.b;
  return d;
}

}  // namespace

void WindowOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "max_keyframes", max_keyframes, 2, 50);
  CheckRange(prefix, "iterations", iterations, 0, 1000);
  CheckRange(prefix, "lambda", lambda, 0.0, 1e6);
  CheckRange(prefix, "min_relative_decrease", min_relative_decrease, 0.0, 1.0);
  CheckRange(prefix, "huber", huber, 0.1, 255.0);
  CheckRange(prefix, "outlier_threshold", outlier_threshold, 1.0, 1000.0);
  CheckRange(prefix, "outlier_factor", outlier_factor, 0.0, 100.0);
  CheckRange(prefix, "outlier_min", outlier_min, 0.0, 1000.0);
  CheckRange(prefix, "gradient_weight", gradient_weight, 0.0, 1e4);
  CheckRange(prefix, "virtual_stereo_weight", virtual_stereo_weight, 0.0, 1e6);
  CheckRange(prefix, "depth_prior_weight", depth_prior_weight, 0.0, 1e12);
  CheckRange(prefix, "depth_prior_sigma", depth_prior_sigma, 1e-6, 10.0);
  CheckRange(prefix, "pose_factor_weight", pose_factor_weight, 0.0, 1e6);
  CheckRange(prefix, "residual_sigma", residual_sigma, 0.01, 255.0);
  CheckRange(prefix, "gauge_weight", gauge_weight, 0.0, 1e15);
  CheckRange(prefix, "affine_prior_weight", affine_prior_weight, 0.0, 1e15);
  CheckRange(prefix, "min_good_residuals", min_good_residuals, 0, 100);
}

WindowedBundleAdjustment::WindowedBundleAdjustment(const WindowOptions& options) : options_(options) {
  options_.Check("window");
}

int WindowedBundleAdjustment::KeyframeIndex(int id) const {
  for (size_t k = 0; k < keyframes_.size(); ++k) {
    if (keyframes_[k].id == id) return static_cast<int>(k);
  }
  return -1;
}

int WindowedBundleAdjustment::num_active_points() const {
  return static_cast<int>(std::count_if(points_.begin(), points_.end(),
                                        [](const WindowPoint& p) { return p.state == PointState::kActive; }));
}

void WindowedBundleAdjustment::HoldKeyframe(int id, double weight) {
  const int k = KeyframeIndex(id);
  D3VO_CHECK(k >= 0, "keyframe " << id << " is not in the window");
  D3VO_CHECK(weight >= 0, "hold weight " << weight);
  keyframes_[k].hold_weight = weight;
  keyframes_[k].hold_pose = keyframes_[k].cam_from_world;
}

void WindowedBundleAdjustment::AddKeyframe(std::shared_ptr<const Frame> frame, int id, const SE3& cam_from_world,
                                           double a, double b) {
  D3VO_CHECK(frame != nullptr, "no frame");
  D3VO_CHECK(KeyframeIndex(id) < 0, "keyframe " << id << " is already in the window");
  WindowKeyframe kf;
  kf.id = id;
  kf.frame = std::move(frame);
  kf.cam_from_world = cam_from_world;
  kf.a = a, kf.b = b;
  keyframes_.push_back(kf);
  prior_at_.push_back(kf);
  const int n = kFrameParams * static_cast<int>(keyframes_.size());
  MatX h = MatX::Zero(n, n);
  VecX g = VecX::Zero(n);
  if (prior_h_.size() > 0) {
    h.topLeftCorner(prior_h_.rows(), prior_h_.cols()) = prior_h_;
    g.head(prior_g_.size()) = prior_g_;
  }
  prior_h_ = h, prior_g_ = g;
  if (gauge_id_ < 0 && keyframes_.size() == 1) {
    gauge_id_ = id, gauge_pose_ = cam_from_world, gauge_a_ = a, gauge_b_ = b;
  }
}

void WindowedBundleAdjustment::SetVirtualStereo(int id, std::shared_ptr<const VirtualStereoImage> image) {
  const int k = KeyframeIndex(id);
  D3VO_CHECK(k >= 0, "keyframe " << id << " is not in the window");
  D3VO_CHECK(!image || (image->image.width() == keyframes_[k].frame->camera(0).width() &&
                        image->image.height() == keyframes_[k].frame->camera(0).height()),
             "the virtual right image of keyframe " << id << " is not the image's size");
  keyframes_[k].virtual_stereo = std::move(image);
}

bool WindowedBundleAdjustment::AddPoint(int host_id, const Vec2& uv, double idepth, double idepth_prior,
                                        const GreyImage* predicted_depth, const GreyImage* uncertainty) {
  const int k = KeyframeIndex(host_id);
  D3VO_CHECK(k >= 0, "host keyframe " << host_id << " is not in the window");
  const Frame& frame = *keyframes_[k].frame;
  WindowPoint p;
  p.host_id = host_id;
  p.uv = uv;
  p.idepth = idepth;
  p.idepth_prior = idepth_prior;
  for (int j = 0; j < kPatternSize; ++j) {
    const Vec2 q = uv + Vec2(kPattern[j][0], kPattern[j][1]);
    Vec3f sample;
    if (!SampleIntensityAndGradient(frame.level(0), q.x(), q.y(), &sample)) return false;
    p.rays[j] = frame.camera(0).Ray(q);
    p.host_intensity[j] = sample[0];
    p.weight[j] = options_.gradient_weight > 0
                      ? static_cast<float>(GradientWeight(sample[1], sample[2], options_.gradient_weight))
                      : 1.0f;
    if (options_.uncertainty_alpha > 0 && uncertainty != nullptr && !uncertainty->empty()) {
      const int x = std::clamp(static_cast<int>(std::lround(q.x())), 0, uncertainty->width() - 1);
      const int y = std::clamp(static_cast<int>(std::lround(q.y())), 0, uncertainty->height() - 1);
      p.weight[j] = static_cast<float>(UncertaintyWeight(uncertainty->at(x, y), options_.uncertainty_alpha));
    }
  }
  p.idepth_ratio.fill(1.0f);
  if (predicted_depth != nullptr) {
    const float centre = predicted_depth->at(static_cast<int>(uv.x()), static_cast<int>(uv.y()));
    for (int j = 0; j < kPatternSize && centre > 0; ++j) {
      const float z =
          predicted_depth->at(static_cast<int>(uv.x()) + kPattern[j][0], static_cast<int>(uv.y()) + kPattern[j][1]);
      // Keep the shape only within a smooth surface (depth edges: one depth, as DSO).
      if (z > 0 && std::abs(z - centre) < 0.2f * centre) p.idepth_ratio[j] = centre / z;
    }
  }
  p.valid_pixels = kPatternSize;
  points_.push_back(p);
  return true;
}

double WindowedBundleAdjustment::Evaluate(const std::vector<WindowKeyframe>& keyframes,
                                          const std::vector<double>& idepths, SchurSystem* system,
                                          std::vector<uint8_t>* pixel_masks, int* used_blocks, int* dropped_blocks,
                                          std::vector<double>* block_rms, std::vector<uint8_t>* decided_masks,
                                          double* decided_energy) const {
  // pixel_masks: per active point and keyframe, which pattern pixels take part (0: block unused).
  // Filled when empty; with a fixed set, a pixel that has left the target costs what an outlier
  // does, and one that was outside at linearization is ignored, so energies stay comparable.
  // With a fixed set, `decided_masks` (optional) receives the blocks chosen at this state, and the
  // normal equations are built over those (the next iteration's linearization in the same pass).
  const int nk = static_cast<int>(keyframes.size());
  const bool decide = pixel_masks->empty();
  std::vector<uint8_t>* decided = decide ? pixel_masks : decided_masks;
  const std::vector<uint8_t>* fixed = decide ? nullptr : pixel_masks;
  double fixed_energy = 0.0, new_energy = 0.0;
  int active = 0;
  std::vector<int> index_of(points_.size(), -1), host_index(points_.size(), -1);
  for (size_t i = 0; i < points_.size(); ++i) {
    if (points_[i].state != PointState::kActive) continue;
    index_of[i] = active++;
    for (int k = 0; k < nk; ++k) {
      if (keyframes[k].id == points_[i].host_id) host_index[i] = k;
    }
  }
  if (decided) decided->assign(static_cast<size_t>(active) * nk, 0);
  PixelResidual res[kPatternSize];
  bool ok[kPatternSize];
  const size_t pairs = static_cast<size_t>(nk) * nk;
  std::vector<Mat8> pair_h(system ? pairs : 0, Mat8::Zero()), pair_m_host(system ? pairs : 0),
      pair_m_target(system ? pairs : 0);
  std::vector<Vec8> pair_g(system ? pairs : 0, Vec8::Zero());
  std::vector<char> pair_used(pairs, 0);
  struct PairGeometry {
    bool ready = false;
    SE3 t_th;
    Mat3 r;
    AffineBrightness rel;
  };
  std::vector<PairGeometry> pair_geometry(pairs);
  const double outlier_cost = HuberCost(options_.outlier_threshold, options_.huber);
  // Linearization points of the keyframes in the prior (the state's own elsewhere).
  std::vector<const WindowKeyframe*> system_at(nk, nullptr);
  if (system && options_.first_estimate_jacobians && nk == static_cast<int>(prior_at_.size())) {
    for (int k = 0; k < nk; ++k) {
      if (InPrior(k)) system_at[k] = &prior_at_[k];
    }
  }
  // Target-major order: the lookups of consecutive points fall close together in one target image
  // (the images of a window do not fit in the cache together).
  for (int t = 0; t < nk; ++t) {
    for (size_t i = 0; i < points_.size(); ++i) {
      const int pi = index_of[i];
      if (pi < 0) continue;
      const WindowPoint& p = points_[i];
      const int h = host_index[i];
      if (t == h) continue;
      const WindowKeyframe& host = keyframes[h];
      const double idepth = idepths[pi];
      const size_t block = static_cast<size_t>(pi) * nk + t;
      const uint8_t fixed_mask = fixed ? (*fixed)[block] : 0;
      if (!decided && fixed_mask == 0) continue;
      const WindowKeyframe& target = keyframes[t];
      const size_t pair = static_cast<size_t>(h) * nk + t;
      PairGeometry& geometry = pair_geometry[pair];
      if (!geometry.ready) {
        geometry.t_th = target.cam_from_world * host.cam_from_world.inverse();
        geometry.r = geometry.t_th.rotation().matrix();
        geometry.rel = AffineBrightness::Relative(host.a, host.b, target.a, target.b).WithScale();
        geometry.ready = true;
      }
      const SE3& t_th = geometry.t_th;
      const Mat3& r = geometry.r;
      const AffineBrightness& rel = geometry.rel;
      int valid = 0;
      double squared = 0.0;
      for (int j = 0; j < kPatternSize; ++j) {
        ok[j] = EvaluatePixelResidual(target.frame->camera(0), target.frame->level(0), r, t_th.translation(), p.rays[j],
                                      idepth * p.idepth_ratio[j], p.host_intensity[j], rel, system != nullptr, &res[j],
                                      2.0);
        if (ok[j]) ++valid, squared += res[j].r * res[j].r;
      }
      uint8_t new_mask = 0;
      if (decided) {
        const double rms = valid > 0 ? std::sqrt(squared / valid) : 0.0;
        const double threshold = block_threshold_ > 0 ? block_threshold_ : options_.outlier_threshold;
        if (valid < kPatternSize / 2) {
          // Mostly outside the target: not observed there.
        } else if (block_rms) {
          block_rms->push_back(rms);
        }
        if (valid >= kPatternSize / 2 && rms > threshold && dropped_blocks) ++*dropped_blocks;
        if (valid >= kPatternSize / 2 && rms <= threshold) {
          for (int j = 0; j < kPatternSize; ++j) new_mask |= ok[j] ? (1 << j) : 0;
        }
        (*decided)[block] = new_mask;
      }
      const auto block_energy = [&](uint8_t mask) {
        double e = 0.0;
        for (int j = 0; j < kPatternSize; ++j) {
          if (mask >> j & 1) e += p.weight[j] * (ok[j] ? HuberCost(res[j].r, options_.huber) : outlier_cost);
        }
        return e;
      };
      if (fixed) fixed_energy += block_energy(fixed_mask);
      if (decided) new_energy += block_energy(new_mask);
      const uint8_t mask = decided ? new_mask : fixed_mask;
      if (mask == 0) continue;
      if (used_blocks) ++*used_blocks;
      if (!system) continue;
      // Accumulate in the pair's relative parameters; converted to absolute ones once per pair.
      Mat8 h_rel = Mat8::Zero();
      Vec8 g_rel = Vec8::Zero(), c_rel = Vec8::Zero();
      double h_point = 0.0, g_point = 0.0;
      Eigen::Matrix<double, 8, 1> j;
      for (int jj = 0; jj < kPatternSize; ++jj) {
        if (!(mask >> jj & 1) || !ok[jj]) continue;
        const double w = p.weight[jj] * HuberWeight(res[jj].r, options_.huber);
        j.head<6>() = res[jj].d_xi.transpose();
        j(6) = res[jj].d_a;
        j(7) = res[jj].d_b;
        const double jd = res[jj].d_idepth * p.idepth_ratio[jj];
        AddOuterProductUpper<8>(&h_rel, j, w);
        g_rel += w * res[jj].r * j;
        c_rel += w * jd * j;
        h_point += w * jd * jd;
        g_point += w * jd * res[jj].r;
      }
      if (!pair_used[pair]) {
        pair_used[pair] = 1;
        const WindowKeyframe& lh = system_at[h] ? *system_at[h] : host;
        const WindowKeyframe& lt = system_at[t] ? *system_at[t] : target;
        RelativeParameterMaps((lt.cam_from_world * lh.cam_from_world.inverse()).Adjoint(), lt.a - lh.a, lh.b,
                              &pair_m_host[pair], &pair_m_target[pair]);
      }
      pair_h[pair] += h_rel;
      pair_g[pair] += g_rel;
      system->AddPointTerms(pi, h, t, pair_m_host[pair], pair_m_target[pair], c_rel, h_point, g_point);
    }
  }
  if (system) {
    for (int h = 0; h < nk; ++h) {
      for (int t = 0; t < nk; ++t) {
        const size_t pair = static_cast<size_t>(h) * nk + t;
        if (!pair_used[pair]) continue;
        const Mat8 full = pair_h[pair].selfadjointView<Eigen::Upper>();
        system->AddRelativePairBlock(h, t, pair_m_host[pair], pair_m_target[pair], full, pair_g[pair]);
      }
    }
  }
  if (decided_energy) *decided_energy = new_energy;
  return decide ? new_energy : fixed_energy;
}

Vec8 WindowedBundleAdjustment::PriorDelta(const std::vector<WindowKeyframe>& keyframes, int k) const {
  return KeyframeDelta(keyframes[k], prior_at_[k]);
}

void WindowedBundleAdjustment::AddPoseFactor(const PoseFactor& factor) {
  D3VO_CHECK(KeyframeIndex(factor.first_id) >= 0 && KeyframeIndex(factor.second_id) >= 0,
             "pose factor between keyframes " << factor.first_id << " and " << factor.second_id
                                              << ": both must be in the window");
  D3VO_CHECK(factor.first_id != factor.second_id, "pose factor of keyframe " << factor.first_id << " with itself");
  D3VO_CHECK(factor.information.allFinite(), "pose factor with a non-finite information");
  pose_factors_.push_back(factor);
}

double WindowedBundleAdjustment::PoseFactorEnergy() const { return PoseFactorTerm(keyframes_, nullptr); }

double WindowedBundleAdjustment::PoseFactorTerm(const std::vector<WindowKeyframe>& keyframes, SchurSystem* system,
                                                int only_frame) const {
  if (!(options_.pose_factor_weight > 0) || pose_factors_.empty()) return 0.0;
  const double scale = options_.pose_factor_weight * options_.residual_sigma * options_.residual_sigma;
  const bool fej = options_.first_estimate_jacobians && keyframes.size() == prior_at_.size();
  double energy = 0.0;
  for (const PoseFactor& f : pose_factors_) {
    int first = -1, second = -1;
    for (int k = 0; k < static_cast<int>(keyframes.size()); ++k) {
      if (keyframes[k].id == f.first_id) first = k;
      if (keyframes[k].id == f.second_id) second = k;
    }
    if (first < 0 || second < 0) continue;
    if (only_frame >= 0 && first != only_frame && second != only_frame) continue;
    const SE3 relative = keyframes[second].cam_from_world * keyframes[first].cam_from_world.inverse();
    const Vec6 e = (relative * f.second_from_first.inverse()).Log();
    const Mat6 lambda = scale * f.information;
    energy += 0.5 * e.dot(lambda * e);
    if (!system) continue;
    // e(relative') ~ e + J_l(e)^-1 d(relative), and d(relative) = M_second d(second) + M_first
    // d(first) as for the photometric pairs (first-estimate points for keyframes in the prior).
    const WindowKeyframe& lf = fej && InPrior(first) ? prior_at_[first] : keyframes[first];
    const WindowKeyframe& ls = fej && InPrior(second) ? prior_at_[second] : keyframes[second];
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

double WindowedBundleAdjustment::PriorEnergy(const std::vector<WindowKeyframe>& keyframes,
                                             const std::vector<double>& idepths, SchurSystem* system,
                                             int only_frame) const {
  double energy = 0.0;
  energy += VirtualStereoTerm(keyframes, idepths, system);
  energy += PoseFactorTerm(keyframes, system, only_frame);
  // Inverse-depth priors from the predictor.
  int pi = 0;
  for (const WindowPoint& p : points_) {
    if (p.state != PointState::kActive) continue;
    if (options_.depth_prior_weight > 0 && p.idepth_prior > 0) {
      const double sigma = options_.depth_prior_sigma * p.idepth_prior;
      const double w = options_.depth_prior_weight / (sigma * sigma);
      const double r = idepths[pi] - p.idepth_prior;
      energy += 0.5 * w * r * r;
      if (system) system->AddPointPrior(pi, r, w);
    }
    ++pi;
  }
  const int nk = static_cast<int>(keyframes.size());
  for (int k = 0; k < nk; ++k) {
    if (only_frame >= 0 && k != only_frame) continue;
    // The gauge: the first keyframe stays where it started.
    if (keyframes[k].id == gauge_id_ && options_.gauge_weight > 0) {
      WindowKeyframe at = keyframes[k];
      at.cam_from_world = gauge_pose_, at.a = gauge_a_, at.b = gauge_b_;
      const Vec8 d = KeyframeDelta(keyframes[k], at);
      energy += 0.5 * options_.gauge_weight * d.squaredNorm();
      if (system) system->AddFrameDiagonalPrior(k, Vec8::Constant(options_.gauge_weight), d);
    }
    if (keyframes[k].hold_weight > 0) {
      WindowKeyframe at = keyframes[k];
      at.cam_from_world = keyframes[k].hold_pose;
      const Vec8 d = KeyframeDelta(keyframes[k], at);  // Affine part 0: only the pose is held.
      Vec8 w = Vec8::Zero();
      w.head<6>().setConstant(keyframes[k].hold_weight);
      energy += 0.5 * keyframes[k].hold_weight * d.head<6>().squaredNorm();
      if (system) system->AddFrameDiagonalPrior(k, w, d);
    }
    if (options_.affine_prior_weight > 0) {
      Vec8 w = Vec8::Zero();
      w(6) = options_.affine_prior_weight, w(7) = options_.affine_prior_weight * 1e-4;
      Vec8 d = Vec8::Zero();
      d(6) = keyframes[k].a, d(7) = keyframes[k].b;
      energy += 0.5 * (w(6) * d(6) * d(6) + w(7) * d(7) * d(7));
      if (system) system->AddFrameDiagonalPrior(k, w, d);
    }
  }
  // The marginalization prior: g^T dx + dx^T H dx / 2 around its linearization point.
  if (prior_h_.size() > 0 && !prior_h_.isZero(0)) {
    VecX dx(kFrameParams * nk);
    for (int k = 0; k < nk; ++k) dx.segment<8>(kFrameParams * k) = PriorDelta(keyframes, k);
    energy += prior_g_.dot(dx) + 0.5 * dx.dot(prior_h_ * dx);
    if (system) system->AddFramePrior(prior_h_, prior_g_ + prior_h_ * dx);
  }
  return energy;
}

double WindowedBundleAdjustment::VirtualStereoTerm(const std::vector<WindowKeyframe>& keyframes,
                                                   const std::vector<double>& idepths, SchurSystem* system) const {
  const double lambda = options_.virtual_stereo_weight;
  if (!(lambda > 0)) return 0.0;
  const double outlier_cost = HuberCost(options_.outlier_threshold, options_.huber);
  double energy = 0.0;
  int pi = 0;
  for (const WindowPoint& p : points_) {
    if (p.state != PointState::kActive) continue;
    const int point = pi++;
    const VirtualStereoImage* v = nullptr;
    for (const WindowKeyframe& kf : keyframes) {
      if (kf.id == p.host_id) v = kf.virtual_stereo.get();
    }
    if (v == nullptr) continue;
    double h = 0.0, g = 0.0;
    for (int j = 0; j < kPatternSize; ++j) {
      const Vec2 q = p.uv + Vec2(kPattern[j][0], kPattern[j][1]);
      double r = 0.0, jd = 0.0;
      const double w = lambda * p.weight[j];
      if (!EvaluateVirtualStereoResidual(*v, q, idepths[point] * p.idepth_ratio[j], p.host_intensity[j], &r,
                                         system ? &jd : nullptr)) {
        energy += w * outlier_cost;  // As a photometric pixel that left its target.
        continue;
      }
      energy += w * HuberCost(r, options_.huber);
      if (!system) continue;
      jd *= p.idepth_ratio[j];
      const double wh = w * HuberWeight(r, options_.huber);
      h += wh * jd * jd;
      g += wh * jd * r;
    }
    if (system) system->AddPointOnly(point, h, g);
  }
  return energy;
}

double WindowedBundleAdjustment::VirtualStereoEnergy() const {
  return VirtualStereoTerm(keyframes_, ActiveIdepths(), nullptr);
}

double WindowedBundleAdjustment::EnergyAfterPoint(int point, double delta) const {
  std::vector<double> idepths = ActiveIdepths();
  D3VO_CHECK(point >= 0 && point < static_cast<int>(idepths.size()), "active point " << point << " of " << idepths.size());
  idepths[static_cast<size_t>(point)] += delta;
  return EnergyWithCurrentBlocks(keyframes_, idepths);
}

double WindowedBundleAdjustment::Energy() const {
  const std::vector<double> idepths = ActiveIdepths();
  std::vector<uint8_t> blocks;
  return Evaluate(keyframes_, idepths, nullptr, &blocks, nullptr, nullptr) + PriorEnergy(keyframes_, idepths, nullptr);
}

std::vector<double> WindowedBundleAdjustment::ActiveIdepths() const {
  std::vector<double> idepths;
  for (const WindowPoint& p : points_) {
    if (p.state == PointState::kActive) idepths.push_back(p.idepth);
  }
  return idepths;
}

bool WindowedBundleAdjustment::InPrior(int k) const {
  if (prior_h_.rows() < kFrameParams * (k + 1)) return false;
  return prior_h_.block<kFrameParams, kFrameParams>(kFrameParams * k, kFrameParams * k).cwiseAbs().maxCoeff() > 0;
}

const WindowKeyframe& WindowedBundleAdjustment::LinearizationPoint(int k) const {
  return options_.first_estimate_jacobians && InPrior(k) ? prior_at_[k] : keyframes_[k];
}

void WindowedBundleAdjustment::MoveKeyframe(int k, const Vec8& delta) {
  D3VO_CHECK(k >= 0 && k < static_cast<int>(keyframes_.size()), "keyframe index " << k << " of " << keyframes_.size());
  keyframes_[k].cam_from_world = SE3::Exp(Vec6(delta.head<6>())) * keyframes_[k].cam_from_world;
  keyframes_[k].a += delta(6);
  keyframes_[k].b += delta(7);
}

void WindowedBundleAdjustment::NormalEquations(MatX* h, VecX* g) const {
  const std::vector<double> idepths = ActiveIdepths();
  SchurSystem system(static_cast<int>(keyframes_.size()), static_cast<int>(idepths.size()));
  std::vector<uint8_t> blocks;
  Evaluate(keyframes_, idepths, &system, &blocks, nullptr, nullptr);
  PriorEnergy(keyframes_, idepths, &system);
  system.Dense(h, g);
}

VecX WindowedBundleAdjustment::Gradient() const {
  const std::vector<double> idepths = ActiveIdepths();
  SchurSystem system(static_cast<int>(keyframes_.size()), static_cast<int>(idepths.size()));
  std::vector<uint8_t> blocks;
  Evaluate(keyframes_, idepths, &system, &blocks, nullptr, nullptr);
  PriorEnergy(keyframes_, idepths, &system);
  MatX h;
  VecX g;
  system.Dense(&h, &g);
  return g;
}

double WindowedBundleAdjustment::EnergyWithCurrentBlocks(const std::vector<WindowKeyframe>& keyframes,
                                                         const std::vector<double>& idepths) const {
  std::vector<uint8_t> blocks;
  Evaluate(keyframes_, ActiveIdepths(), nullptr, &blocks, nullptr, nullptr);  // The blocks of the current state.
  return Evaluate(keyframes, idepths, nullptr, &blocks, nullptr, nullptr) + PriorEnergy(keyframes, idepths, nullptr);
}

double WindowedBundleAdjustment::EnergyAfter(int k, const Vec8& delta) const {
  std::vector<WindowKeyframe> moved = keyframes_;
  moved[k].cam_from_world = SE3::Exp(Vec6(delta.head<6>())) * moved[k].cam_from_world;
  moved[k].a += delta(6);
  moved[k].b += delta(7);
  return EnergyWithCurrentBlocks(moved, ActiveIdepths());
}

WindowSummary WindowedBundleAdjustment::Optimize() {
  WindowSummary summary;
  std::vector<double> idepths = ActiveIdepths();
  const int nk = static_cast<int>(keyframes_.size());
  summary.active_points = static_cast<int>(idepths.size());
  if (nk < 2 || idepths.empty()) return summary;
  double lambda = options_.lambda;
  std::vector<uint8_t> blocks;
  // The adaptive block threshold of this optimization, from the blocks at the current state.
  {
    block_threshold_ = 0.0;
    std::vector<double> rms;
    Evaluate(keyframes_, idepths, nullptr, &blocks, nullptr, nullptr, &rms);
    blocks.clear();
    if (!rms.empty() && options_.outlier_factor > 0) {
      std::nth_element(rms.begin(), rms.begin() + rms.size() / 2, rms.end());
      block_threshold_ =
          std::clamp(options_.outlier_factor * rms[rms.size() / 2], options_.outlier_min, options_.outlier_threshold);
    }
  }
  // Each candidate is evaluated and, in the same pass, linearized over the blocks chosen at it:
  // accepted, that is the next iteration's system.
  auto system = std::make_unique<SchurSystem>(nk, static_cast<int>(idepths.size()));
  blocks.clear();
  int used = 0, dropped = 0;
  double energy = Evaluate(keyframes_, idepths, system.get(), &blocks, &used, &dropped) +
                  PriorEnergy(keyframes_, idepths, system.get());
  summary.initial_cost = summary.final_cost = energy;
  summary.residual_blocks = used, summary.dropped_blocks = dropped;
  bool have_system = true;
  for (int it = 0; it < options_.iterations; ++it) {
    ++summary.iterations;
    if (!have_system) {
      system = std::make_unique<SchurSystem>(nk, static_cast<int>(idepths.size()));
      blocks.clear();
      energy = Evaluate(keyframes_, idepths, system.get(), &blocks, nullptr, nullptr) +
               PriorEnergy(keyframes_, idepths, system.get());
    }
    bool accepted = false, converged = false;
    for (int attempt = 0; attempt < 4 && !accepted; ++attempt) {
      VecX frame_step, point_step;
      if (!system->Solve(lambda, &frame_step, &point_step)) {
        lambda *= 10;
        continue;
      }
      std::vector<WindowKeyframe> candidate = keyframes_;
      for (int k = 0; k < nk; ++k) {
        const Vec8 s = frame_step.segment<8>(kFrameParams * k);
        candidate[k].cam_from_world = SE3::Exp(Vec6(s.head<6>())) * candidate[k].cam_from_world;
        candidate[k].a += s(6);
        candidate[k].b += s(7);
      }
      std::vector<double> candidate_idepths = idepths;
      for (size_t i = 0; i < idepths.size(); ++i) {
        candidate_idepths[i] = std::max(1e-5, idepths[i] + point_step(static_cast<Eigen::Index>(i)));
      }
      // The first attempt usually succeeds: linearize it in the same pass (not after the last
      // iteration); retries, mostly rejected, are evaluated only.
      const bool linearize = attempt == 0 && it + 1 < options_.iterations;
      auto next_system = linearize ? std::make_unique<SchurSystem>(nk, static_cast<int>(idepths.size())) : nullptr;
      std::vector<uint8_t> next_blocks;
      double next_decided = 0.0;
      const double photometric = Evaluate(candidate, candidate_idepths, next_system.get(), &blocks, nullptr, nullptr,
                                          nullptr, &next_blocks, &next_decided);
      const double prior = PriorEnergy(candidate, candidate_idepths, next_system.get());
      const double next = photometric + prior;
      if (next < energy) {
        keyframes_ = candidate;
        idepths = candidate_idepths;
        summary.final_cost = next;
        ++summary.accepted;
        lambda = std::max(lambda * 0.5, 1e-8);
        accepted = true;
        converged = energy - next < options_.min_relative_decrease * energy;
        have_system = linearize;
        system = std::move(next_system);
        blocks = std::move(next_blocks);
        energy = next_decided + prior;
      } else {
        lambda *= 4;
      }
    }
    if (!accepted || converged) break;
  }
  // Write back; points seen nowhere any more (blocks chosen at the final state) become outliers.
  const std::vector<uint8_t>& final_blocks = blocks;
  int pi = 0;
  for (WindowPoint& p : points_) {
    if (p.state != PointState::kActive) continue;
    p.idepth = idepths[pi];
    int good = 0;
    for (int k = 0; k < nk; ++k) good += final_blocks[static_cast<size_t>(pi) * nk + k] != 0;
    if (good < options_.min_good_residuals) {
      p.state = PointState::kOutlier;
      ++summary.new_outliers;
    }
    ++pi;
  }
  return summary;
}

WindowKeyframe WindowedBundleAdjustment::MarginalizeOldest(std::vector<WindowPoint>* marginalized_points) {
  return MarginalizeKeyframe(0, marginalized_points);
}

WindowKeyframe WindowedBundleAdjustment::MarginalizeKeyframe(int index, std::vector<WindowPoint>* marginalized_points) {
  D3VO_CHECK(index >= 0 && index < static_cast<int>(keyframes_.size()),
             "keyframe index " << index << " of " << keyframes_.size());
  const int nk = static_cast<int>(keyframes_.size());
  const int old_id = keyframes_[index].id;
  // The system of what leaves: the points hosted in the keyframe (with their residuals into
  // every other keyframe and their depth priors) and all priors.
  std::vector<WindowPoint> kept_points, leaving;
  for (const WindowPoint& p : points_) {
    if (p.host_id == old_id && p.state == PointState::kActive) {
      leaving.push_back(p);
    } else if (p.host_id != old_id) {
      kept_points.push_back(p);
    }
  }
  points_ = leaving;
  std::vector<double> idepths;
  for (const WindowPoint& p : points_) idepths.push_back(p.idepth);
  SchurSystem system(nk, static_cast<int>(idepths.size()));
  std::vector<uint8_t> blocks;
  Evaluate(keyframes_, idepths, &system, &blocks, nullptr, nullptr);
  // Only the priors that involve what leaves (frame priors of the keyframe, the leaving
  // points' depth priors, the previous marginalization prior); the others keep applying as they are.
  PriorEnergy(keyframes_, idepths, &system, index);
  MatX h;
  VecX g;
  system.MarginalizeFrame(index, &h, &g);
  points_ = kept_points;
  if (marginalized_points) {
    for (WindowPoint p : leaving) {
      p.state = PointState::kMarginalized;
      marginalized_points->push_back(p);
    }
  }
  // The new prior is linearized where the old one was for the keyframes it involved (first
  // estimates), at the current estimates for the others; g moves to that point exactly.
  std::vector<WindowKeyframe> at;
  VecX centre(h.rows());
  for (int k = 0; k < nk; ++k) {
    if (k == index) continue;
    at.push_back(LinearizationPoint(k));
    centre.segment<8>(kFrameParams * (static_cast<int>(at.size()) - 1)) = KeyframeDelta(keyframes_[k], at.back());
  }
  const WindowKeyframe removed = keyframes_[index];
  keyframes_.erase(keyframes_.begin() + index);
  prior_h_ = h;
  prior_g_ = g - h * centre;
  prior_at_ = at;
  if (old_id == gauge_id_) gauge_id_ = -1;  // Its information now lives in the prior.
  // So does that of the pose factors it was part of.
  pose_factors_.erase(std::remove_if(pose_factors_.begin(), pose_factors_.end(),
                                     [&](const PoseFactor& f) { return f.first_id == old_id || f.second_id == old_id; }),
                      pose_factors_.end());
  return removed;
}

}  // namespace d3vo

namespace d3vo {

int WindowedBundleAdjustment::ChooseKeyframeToMarginalize(double min_visible_share, double max_exposure_change) const {
  const int nk = static_cast<int>(keyframes_.size());
  if (nk <= 2) return 0;
  // DSO's first rules: a keyframe whose points are hardly visible in the newest one any more, or
  // whose exposure is far from the newest one's, goes first (the oldest such).
  const WindowKeyframe& newest_kf = keyframes_.back();
  const PinholeCamera& cam = newest_kf.frame->camera(0);
  for (int i = 0; i < nk - 2; ++i) {
    if (std::abs(keyframes_[i].a - newest_kf.a) > max_exposure_change) return i;
    const SE3 newest_from_host = newest_kf.cam_from_world * keyframes_[i].cam_from_world.inverse();
    int hosted = 0, visible = 0;
    for (const WindowPoint& p : points_) {
      if (p.host_id != keyframes_[i].id) continue;
      ++hosted;
      if (p.state != PointState::kActive) continue;
      const Vec3 x = newest_from_host * (p.rays[kPatternSize / 2] / std::max(p.idepth, 1e-9));
      Vec2 uv;
      visible += cam.Project(x, &uv) && cam.InImage(uv, kPatternRadius + 1);
    }
    if (hosted > 0 && visible < min_visible_share * hosted) return i;
  }
  // DSO's distance score: keep keyframes spread out and close to the newest one.
  //   s(i) = sqrt(d(i, newest)) * sum over j (not i, not newest) of 1 / (d(i, j) + eps).
  std::vector<Vec3> centre(nk);
  for (int k = 0; k < nk; ++k) centre[k] = keyframes_[k].cam_from_world.inverse().translation();
  const int newest = nk - 1;
  double mean_step = 0;
  for (int k = 1; k < nk; ++k) mean_step += (centre[k] - centre[k - 1]).norm() / (nk - 1);
  const double eps = 1e-4 + 1e-2 * mean_step;
  int best = 0;
  double best_score = -1;
  for (int i = 0; i < newest - 1; ++i) {  // Never the newest two.
    double sum = 0;
    for (int j = 0; j < newest; ++j) {
      if (j != i) sum += 1.0 / ((centre[i] - centre[j]).norm() + eps);
    }
    const double score = std::sqrt((centre[i] - centre[newest]).norm() + eps) * sum;
    if (score > best_score) best_score = score, best = i;
  }
  return best;
}

}  // namespace d3vo

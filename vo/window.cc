#include "vo/window.h"

#include <algorithm>
#include <cmath>

#include "common/config.h"
#include "common/error.h"
#include "vo/factors/depth_priors.h"
#include "vo/factors/factor.h"
#include "vo/factors/frame_priors.h"
#include "vo/factors/marginalization_prior.h"
#include "vo/factors/photometric_factor.h"
#include "vo/factors/pose_factors.h"
#include "vo/factors/virtual_stereo_factor.h"

namespace d3vo {

void WindowOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "max_keyframes", max_keyframes, 2, 50);
  CheckRange(prefix, "iterations", iterations, 0, 1000);
  CheckRange(prefix, "lambda", lambda, 0.0, 1e6);
  CheckRange(prefix, "min_relative_decrease", min_relative_decrease, 0.0, 1.0);
  CheckRange(prefix, "outlier_threshold", outlier_threshold, 1.0, 1000.0);
  CheckRange(prefix, "outlier_factor", outlier_factor, 0.0, 100.0);
  CheckRange(prefix, "outlier_min", outlier_min, 0.0, 1000.0);
  CheckRange(prefix, "virtual_stereo_weight", virtual_stereo_weight, 0.0, 1e6);
  CheckRange(prefix, "depth_prior_weight", depth_prior_weight, 0.0, 1e12);
  CheckRange(prefix, "depth_prior_sigma", depth_prior_sigma, 1e-6, 10.0);
  CheckRange(prefix, "pose_factor_weight", pose_factor_weight, 0.0, 1e6);
  CheckRange(prefix, "gauge_weight", gauge_weight, 0.0, 1e15);
  CheckRange(prefix, "affine_prior_weight", affine_prior_weight, 0.0, 1e15);
  CheckRange(prefix, "min_good_residuals", min_good_residuals, 0, 100);
}

WindowedBundleAdjustment::WindowedBundleAdjustment(const WindowOptions& options) : options_(options) {
  options_.Check("window");
  // The order of the list is the order the energies are summed in.
  factors_.push_back(std::make_unique<PhotometricFactor>());
  factors_.push_back(std::make_unique<VirtualStereoFactor>());
  auto pose_factors = std::make_unique<PoseFactors>();
  pose_factors_ = pose_factors.get();
  factors_.push_back(std::move(pose_factors));
  factors_.push_back(std::make_unique<DepthPriors>());
  auto frame_priors = std::make_unique<FramePriors>();
  frame_priors_ = frame_priors.get();
  factors_.push_back(std::move(frame_priors));
  auto prior = std::make_unique<MarginalizationPrior>();
  prior_ = prior.get();
  factors_.push_back(std::move(prior));
}

WindowedBundleAdjustment::~WindowedBundleAdjustment() = default;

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
  prior_->AddKeyframe(kf);
  if (keyframes_.size() == 1) frame_priors_->SetGaugeIfNone(kf);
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

WindowFactorContext WindowedBundleAdjustment::Context(const std::vector<WindowKeyframe>& keyframes,
                                                      const std::vector<double>& idepths, PhotometricPass* pass,
                                                      const std::vector<const WindowPoint*>* points,
                                                      int only_frame) const {
  WindowFactorContext c;
  c.options = &options_;
  c.keyframes = &keyframes;
  c.idepths = &idepths;
  c.photometric = pass;
  c.only_frame = only_frame;
  if (points) {
    c.points = *points;
  } else {
    for (const WindowPoint& p : points_) {
      if (p.state == PointState::kActive) c.points.push_back(&p);
    }
  }
  D3VO_CHECK(c.points.size() == idepths.size(), c.points.size() << " points, " << idepths.size() << " inverse depths");
  const int nk = static_cast<int>(keyframes.size());
  c.hosts.reserve(c.points.size());
  for (const WindowPoint* p : c.points) {
    int host = -1;
    for (int k = 0; k < nk; ++k) {
      if (keyframes[k].id == p->host_id) host = k;
    }
    D3VO_CHECK(host >= 0, "host keyframe " << p->host_id << " is not in the window");
    c.hosts.push_back(host);
  }
  // First-estimate Jacobians: keyframes in the prior are linearized where the prior is.
  const bool fej = options_.first_estimate_jacobians && nk == prior_->num_keyframes();
  for (int k = 0; k < nk; ++k) {
    c.linearize_at.push_back(fej && prior_->Involves(k) ? &prior_->linearization_point(k) : &keyframes[k]);
  }
  return c;
}

double WindowedBundleAdjustment::EvaluateFactors(const WindowFactorContext& c, SchurSystem* system, double* priors,
                                                 std::vector<double>* per_factor) const {
  const double photometric = factors_.front()->Evaluate(c, system);
  if (per_factor) per_factor->assign(1, photometric);
  double rest = 0.0;
  for (size_t i = 1; i < factors_.size(); ++i) {
    const double e = factors_[i]->Evaluate(c, system);
    rest += e;
    if (per_factor) per_factor->push_back(e);
  }
  if (priors) *priors = rest;
  return photometric + rest;
}

void WindowedBundleAdjustment::AddPoseFactor(const PoseFactor& factor) {
  D3VO_CHECK(KeyframeIndex(factor.first_id) >= 0 && KeyframeIndex(factor.second_id) >= 0,
             "pose factor between keyframes " << factor.first_id << " and " << factor.second_id
                                              << ": both must be in the window");
  D3VO_CHECK(factor.first_id != factor.second_id, "pose factor of keyframe " << factor.first_id << " with itself");
  D3VO_CHECK(factor.information.allFinite(), "pose factor with a non-finite information");
  pose_factors_->Add(factor);
}

const std::vector<PoseFactor>& WindowedBundleAdjustment::pose_factors() const { return pose_factors_->factors(); }

std::vector<std::pair<std::string, double>> WindowedBundleAdjustment::EnergyTerms() const {
  const std::vector<double> idepths = ActiveIdepths();
  std::vector<uint8_t> blocks;
  PhotometricPass pass = Pass(&blocks);
  std::vector<double> energies;
  EvaluateFactors(Context(keyframes_, idepths, &pass), nullptr, nullptr, &energies);
  std::vector<std::pair<std::string, double>> terms;
  for (size_t i = 0; i < factors_.size(); ++i) terms.emplace_back(factors_[i]->name(), energies[i]);
  return terms;
}

double WindowedBundleAdjustment::FactorEnergy(const std::string& name) const {
  for (const std::unique_ptr<WindowFactor>& f : factors_) {
    if (f->name() != name) continue;
    const std::vector<double> idepths = ActiveIdepths();
    std::vector<uint8_t> blocks;
    PhotometricPass pass = Pass(&blocks);
    return f->Evaluate(Context(keyframes_, idepths, &pass), nullptr);
  }
  D3VO_CHECK(false, "no factor named " << name);
  return 0.0;
}

PhotometricPass WindowedBundleAdjustment::Pass(std::vector<uint8_t>* masks) const {
  PhotometricPass pass;
  pass.masks = masks;
  pass.block_threshold = block_threshold_;
  return pass;
}

double WindowedBundleAdjustment::PoseFactorEnergy() const { return FactorEnergy("pose_factors"); }

double WindowedBundleAdjustment::VirtualStereoEnergy() const { return FactorEnergy("virtual_stereo"); }

double WindowedBundleAdjustment::EnergyAfterPoint(int point, double delta) const {
  std::vector<double> idepths = ActiveIdepths();
  D3VO_CHECK(point >= 0 && point < static_cast<int>(idepths.size()),
             "active point " << point << " of " << idepths.size());
  idepths[static_cast<size_t>(point)] += delta;
  return EnergyWithCurrentBlocks(keyframes_, idepths);
}

double WindowedBundleAdjustment::Energy() const {
  const std::vector<double> idepths = ActiveIdepths();
  std::vector<uint8_t> blocks;
  PhotometricPass pass = Pass(&blocks);
  return EvaluateFactors(Context(keyframes_, idepths, &pass), nullptr);
}

std::vector<double> WindowedBundleAdjustment::ActiveIdepths() const {
  std::vector<double> idepths;
  for (const WindowPoint& p : points_) {
    if (p.state == PointState::kActive) idepths.push_back(p.idepth);
  }
  return idepths;
}

bool WindowedBundleAdjustment::InPrior(int k) const { return prior_->Involves(k); }

const WindowKeyframe& WindowedBundleAdjustment::LinearizationPoint(int k) const {
  return options_.first_estimate_jacobians && InPrior(k) ? prior_->linearization_point(k) : keyframes_[k];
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
  PhotometricPass pass = Pass(&blocks);
  EvaluateFactors(Context(keyframes_, idepths, &pass), &system);
  system.Dense(h, g);
}

VecX WindowedBundleAdjustment::Gradient() const {
  MatX h;
  VecX g;
  NormalEquations(&h, &g);
  return g;
}

double WindowedBundleAdjustment::EnergyWithCurrentBlocks(const std::vector<WindowKeyframe>& keyframes,
                                                         const std::vector<double>& idepths) const {
  std::vector<uint8_t> blocks;
  PhotometricPass choose = Pass(&blocks);  // The blocks of the current state.
  const std::vector<double> current = ActiveIdepths();
  factors_.front()->Evaluate(Context(keyframes_, current, &choose), nullptr);
  PhotometricPass pass = Pass(&blocks);
  return EvaluateFactors(Context(keyframes, idepths, &pass), nullptr);
}

double WindowedBundleAdjustment::EnergyAfter(int k, const Vec8& delta) const {
  std::vector<WindowKeyframe> moved = keyframes_;
  moved[k].cam_from_world = SE3::Exp(Vec6(delta.head<6>())) * moved[k].cam_from_world;
  moved[k].a += delta(6);
  moved[k].b += delta(7);
  return EnergyWithCurrentBlocks(moved, ActiveIdepths());
}

void WindowedBundleAdjustment::SetBlockThreshold(const std::vector<double>& idepths) {
  block_threshold_ = 0.0;
  std::vector<uint8_t> blocks;
  std::vector<double> rms;
  PhotometricPass pass = Pass(&blocks);  // block_threshold_ 0: the cap.
  pass.block_rms = &rms;
  factors_.front()->Evaluate(Context(keyframes_, idepths, &pass), nullptr);
  if (!rms.empty() && options_.outlier_factor > 0) {
    std::nth_element(rms.begin(), rms.begin() + rms.size() / 2, rms.end());
    block_threshold_ =
        std::clamp(options_.outlier_factor * rms[rms.size() / 2], options_.outlier_min, options_.outlier_threshold);
  }
}

void WindowedBundleAdjustment::Step(const VecX& frame_step, const VecX& point_step,
                                    std::vector<WindowKeyframe>* keyframes, std::vector<double>* idepths) {
  for (int k = 0; k < static_cast<int>(keyframes->size()); ++k) {
    const Vec8 s = frame_step.segment<8>(kFrameParams * k);
    WindowKeyframe& kf = (*keyframes)[k];
    kf.cam_from_world = SE3::Exp(Vec6(s.head<6>())) * kf.cam_from_world;
    kf.a += s(6);
    kf.b += s(7);
  }
  for (size_t i = 0; i < idepths->size(); ++i) {
    (*idepths)[i] = std::max(1e-5, (*idepths)[i] + point_step(static_cast<Eigen::Index>(i)));
  }
}

int WindowedBundleAdjustment::WriteBack(const std::vector<double>& idepths, const std::vector<uint8_t>& blocks) {
  const int nk = static_cast<int>(keyframes_.size());
  int outliers = 0, pi = 0;
  for (WindowPoint& p : points_) {
    if (p.state != PointState::kActive) continue;
    p.idepth = idepths[pi];
    int good = 0;
    for (int k = 0; k < nk; ++k) good += blocks[static_cast<size_t>(pi) * nk + k] != 0;
    if (good < options_.min_good_residuals) {
      p.state = PointState::kOutlier;
      ++outliers;
    }
    ++pi;
  }
  return outliers;
}

WindowSummary WindowedBundleAdjustment::Optimize() {
  WindowSummary summary;
  std::vector<double> idepths = ActiveIdepths();
  const int nk = static_cast<int>(keyframes_.size());
  summary.active_points = static_cast<int>(idepths.size());
  if (nk < 2 || idepths.empty()) return summary;
  double lambda = options_.lambda;
  std::vector<uint8_t> blocks;
  SetBlockThreshold(idepths);
  // Each candidate is evaluated and, in the same pass, linearized over the blocks chosen at it:
  // accepted, that is the next iteration's system.
  const auto linearize_here = [&](SchurSystem* system, PhotometricPass* pass) {
    blocks.clear();
    *pass = Pass(&blocks);
    return EvaluateFactors(Context(keyframes_, idepths, pass), system);
  };
  auto system = std::make_unique<SchurSystem>(nk, static_cast<int>(idepths.size()));
  PhotometricPass first;
  double energy = linearize_here(system.get(), &first);
  summary.initial_cost = summary.final_cost = energy;
  summary.residual_blocks = first.used_blocks, summary.dropped_blocks = first.dropped_blocks;
  bool have_system = true;
  for (int it = 0; it < options_.iterations; ++it) {
    ++summary.iterations;
    if (!have_system) {
      system = std::make_unique<SchurSystem>(nk, static_cast<int>(idepths.size()));
      PhotometricPass pass;
      energy = linearize_here(system.get(), &pass);
    }
    bool accepted = false, converged = false;
    for (int attempt = 0; attempt < 4 && !accepted; ++attempt) {
      VecX frame_step, point_step;
      if (!system->Solve(lambda, &frame_step, &point_step)) {
        lambda *= 10;
        continue;
      }
      std::vector<WindowKeyframe> candidate = keyframes_;
      std::vector<double> candidate_idepths = idepths;
      Step(frame_step, point_step, &candidate, &candidate_idepths);
      // The first attempt usually succeeds: linearize it in the same pass (not after the last
      // iteration); retries, mostly rejected, are evaluated only.
      const bool linearize = attempt == 0 && it + 1 < options_.iterations;
      auto next_system = linearize ? std::make_unique<SchurSystem>(nk, static_cast<int>(idepths.size())) : nullptr;
      std::vector<uint8_t> next_blocks;
      PhotometricPass pass = Pass(&blocks);
      pass.decided_masks = &next_blocks;
      double prior = 0.0;
      const double next = EvaluateFactors(Context(candidate, candidate_idepths, &pass), next_system.get(), &prior);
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
        energy = pass.decided_energy + prior;
      } else {
        lambda *= 4;
      }
    }
    if (!accepted || converged) break;
  }
  summary.new_outliers = WriteBack(idepths, blocks);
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
  // The system of what leaves: the factors of the points hosted in the keyframe (their residuals
  // into every other keyframe, their depth priors, their virtual stereo terms) and the frame
  // factors that involve the keyframe, with the previous marginalization prior. The residuals of
  // other points in the keyframe are dropped; the other factors keep applying as they are.
  std::vector<const WindowPoint*> leaving;
  std::vector<double> idepths;
  for (const WindowPoint& p : points_) {
    if (p.host_id == old_id && p.state == PointState::kActive) leaving.push_back(&p), idepths.push_back(p.idepth);
  }
  SchurSystem system(nk, static_cast<int>(idepths.size()));
  std::vector<uint8_t> blocks;
  PhotometricPass pass = Pass(&blocks);
  EvaluateFactors(Context(keyframes_, idepths, &pass, &leaving, index), &system);
  MatX h;
  VecX g;
  system.MarginalizeFrame(index, &h, &g);
  if (marginalized_points) {
    for (const WindowPoint* p : leaving) {
      marginalized_points->push_back(*p);
      marginalized_points->back().state = PointState::kMarginalized;
    }
  }
  points_.erase(
      std::remove_if(points_.begin(), points_.end(), [&](const WindowPoint& p) { return p.host_id == old_id; }),
      points_.end());
  prior_->Replace(index, keyframes_, h, g, options_.first_estimate_jacobians);
  const WindowKeyframe removed = keyframes_[index];
  keyframes_.erase(keyframes_.begin() + index);
  // Its information (gauge, pose factors) now lives in the prior.
  for (const std::unique_ptr<WindowFactor>& f : factors_) f->RemoveKeyframe(old_id);
  return removed;
}

}  // namespace d3vo

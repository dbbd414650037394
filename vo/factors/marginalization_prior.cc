#include "vo/factors/marginalization_prior.h"

#include "common/error.h"

namespace d3vo {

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

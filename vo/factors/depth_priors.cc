#include "vo/factors/depth_priors.h"

namespace d3vo {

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

}  // namespace d3vo

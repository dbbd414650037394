#include "vo/factors/virtual_stereo_factor.h"

#include <cmath>

#include "vo/photometric.h"

namespace d3vo {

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

}  // namespace d3vo

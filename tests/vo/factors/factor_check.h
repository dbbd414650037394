// What every factor's test checks the same way: the window's gradient against central differences
// of its energy, and the diagonal of its normal equations against second differences, over the
// keyframe parameters (8 each: the left increment of cam_from_world, a, b) and the active points'
// inverse depths. Each test builds a window where the factor under test is the energy or a known
// part of it; the smooth-image windows here make every term smooth enough to difference.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <string>

#include "tests/vo/analytic_image.h"
#include "vo/window.h"

namespace d3vo::testing {

// The energy of the factor named `name` (WindowFactor::name) at the window's state.
inline double FactorEnergy(const WindowedBundleAdjustment& ba, const std::string& name) {
  for (const auto& [factor, energy] : ba.EnergyTerms()) {
    if (factor == name) return energy;
  }
  ADD_FAILURE() << "no factor named " << name;
  return 0.0;
}

inline PinholeCamera SmoothCamera() { return PinholeCamera(180, 175, 99.5, 74.5, 200, 150); }

// An image the window's sampling reproduces exactly: intensities bilinear in x and y, so that the
// bilinear interpolation between pixels is the function itself and the central-difference image
// gradients are its derivatives. On AnalyticImage's sinusoids the window's gradients (central
// differences, interpolated) and the slope that differences of the energy see (that of the
// interpolated intensities) differ by a few percent where the slope changes fast, which hides a
// Jacobian error of that size; here the two agree to float rounding.
inline GreyImage BilinearImage(int w, int h, double phase) {
  GreyImage image(w, h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      image.at(x, y) = static_cast<float>(40 + 0.6 * x + 0.3 * y + 20 * phase + 0.001 * (x - 100) * (y - 75) * phase);
  return image;
}

// Keyframe `i` of a smooth-image window: the analytic image (or the bilinear one) at phase 0.3 i, a
// pose a few centimetres and a tenth of a degree per index from the identity, a = 0.02 i, b = 1.5 i.
inline void AddSmoothKeyframe(WindowedBundleAdjustment* ba, int i, bool bilinear = false) {
  const GreyImage image = bilinear ? BilinearImage(200, 150, 0.3 * i) : AnalyticImage(200, 150, 0.3 * i);
  auto frame = std::make_shared<Frame>(i, 0.1 * i, image, CameraPyramid(SmoothCamera(), 1));
  const SE3 pose = SE3::Exp((Vec6() << 0.02 * i, -0.01 * i, 0.03 * i, 0.002 * i, -0.001 * i, 0.001 * i).finished());
  ba->AddKeyframe(frame, i, pose, 0.02 * i, 1.5 * i);
}

// A 7 x 5 grid of points hosted in keyframe `host`, inverse depths 0.31..0.38, prior 0.25.
inline void AddSmoothPoints(WindowedBundleAdjustment* ba, int host) {
  for (int y = 50; y < 100; y += 12)
    for (int x = 60; x < 140; x += 12) ba->AddPoint(host, Vec2(x, y), 0.25 + 0.001 * x, 0.25);
}

// Gradient() against (E(+eps) - E(-eps)) / 2 eps of every keyframe parameter (`eps`, and 1000 eps
// for b, whose scale is grey levels; an eps under about 1e-4 moves the photometric residuals by
// less than the float images resolve), within `relative` of the difference plus `absolute` of the
// largest keyframe gradient.
inline void ExpectKeyframeGradient(const WindowedBundleAdjustment& ba, double eps, double relative, double absolute) {
  const VecX g = ba.Gradient();
  const int nk = static_cast<int>(ba.keyframes().size());
  const double largest = g.head(8 * nk).cwiseAbs().maxCoeff();
  for (int kf = 0; kf < nk; ++kf) {
    for (int p = 0; p < 8; ++p) {
      const double step = p == 7 ? 1e3 * eps : eps;
      Vec8 d = Vec8::Zero();
      d(p) = step;
      const double numeric = (ba.EnergyAfter(kf, d) - ba.EnergyAfter(kf, -d)) / (2 * step);
      EXPECT_NEAR(g(8 * kf + p), numeric, relative * std::abs(numeric) + absolute * largest)
          << "keyframe " << kf << " parameter " << p;
    }
  }
}

// The same over the active points' inverse depths (after the keyframes' entries).
inline void ExpectPointGradient(const WindowedBundleAdjustment& ba, double eps, double relative, double absolute) {
  const VecX g = ba.Gradient();
  const int offset = 8 * static_cast<int>(ba.keyframes().size()), points = ba.num_active_points();
  ASSERT_EQ(g.size(), offset + points);
  double largest = 0;
  for (int p = 0; p < points; ++p) largest = std::max(largest, std::abs(g(offset + p)));
  for (int p = 0; p < points; ++p) {
    const double numeric = (ba.EnergyAfterPoint(p, eps) - ba.EnergyAfterPoint(p, -eps)) / (2 * eps);
    EXPECT_NEAR(g(offset + p), numeric, relative * std::abs(numeric) + absolute * largest) << "point " << p;
  }
}

// The normal equations' diagonal against (E(+h) + E(-h) - 2 E) / h^2: exact for residuals linear
// in the parameter (the priors), Gauss-Newton's J^T W J up to terms of the residual's order
// otherwise. Keyframe parameters `first`..`last` (0..7), then every point when `points`.
inline void ExpectCurvature(const WindowedBundleAdjustment& ba, double step, double relative, int first = 0,
                            int last = 7, bool points = true) {
  MatX h;
  VecX g;
  ba.NormalEquations(&h, &g);
  const double e0 = ba.Energy();
  const int nk = static_cast<int>(ba.keyframes().size());
  for (int kf = 0; kf < nk; ++kf) {
    for (int p = first; p <= last; ++p) {
      Vec8 d = Vec8::Zero();
      d(p) = step;
      const double curvature = (ba.EnergyAfter(kf, d) + ba.EnergyAfter(kf, -d) - 2 * e0) / (step * step);
      EXPECT_NEAR(h(8 * kf + p, 8 * kf + p), curvature, relative * std::abs(curvature) + 1e-9)
          << "keyframe " << kf << " parameter " << p;
    }
  }
  if (!points) return;
  for (int p = 0; p < ba.num_active_points(); ++p) {
    const double curvature = (ba.EnergyAfterPoint(p, step) + ba.EnergyAfterPoint(p, -step) - 2 * e0) / (step * step);
    EXPECT_NEAR(h(8 * nk + p, 8 * nk + p), curvature, relative * std::abs(curvature) + 1e-9) << "point " << p;
  }
}

}  // namespace d3vo::testing

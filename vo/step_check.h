// Frames whose tracked step cannot be trusted, reported without changing any pose.
//
// On a plain wall or corner the tracker can converge, with status ok, to a step several times the
// true one; the trajectory then carries that offset while every later frame tracks well again
// (docs/results/2026-12-21-blind-stretch.md: 4 of 20 difficult rooms with the exact depth). Such a
// step is both longer than the steps before it and tracked at a higher photometric error. Neither
// alone says much (a car speeds up, lighting changes), and acting on a false alarm cascades (a
// frame given the constant-velocity pose passes a wrong velocity on), so this check only marks the
// frame: FrameStats::trusted = false with the reason, counted in the run's summary.
#pragma once

#include <deque>
#include <string>

namespace d3vo {

struct StepCheckOptions {
  // A step is untrusted when it is longer than step_ratio x the median of the last `steps` tracked
  // steps and by more than min_excess metres, and tracked at an RMSE above rmse_ratio x the median
  // of the last `rmses` tracked frames' RMSEs. step_ratio 0: off. Chosen on the twenty difficult
  // rooms 701-720 with the exact depth and with stereo (every drive that failed without a flagged
  // frame got one, no frame that tracked well did) and checked on road drives with trained models
  // (no frame flagged): docs/results/2026-12-21-blind-stretch.md.
  double step_ratio = 2.0;
  double min_excess = 0.05;
  double rmse_ratio = 1.3;
  int steps = 5;
  int rmses = 10;

  template <class V>
  void VisitFields(V& v) {
    v("step_ratio", step_ratio);
    v("min_excess", min_excess);
    v("rmse_ratio", rmse_ratio);
    v("steps", steps);
    v("rmses", rmses);
  }
  void Check(const std::string& prefix) const;
};

class StepCheck {
 public:
  explicit StepCheck(const StepCheckOptions& options) : options_(options) {}
  // A tracked frame's step length (metres, from the previous frame) and tracking RMSE: "" when it
  // can be trusted (or too few frames came before to say), else why not. The frame then joins the
  // history either way (a run of long steps is flagged at its start, not throughout).
  std::string Add(double step, double rmse);
  // Whether `step` is longer than `ratio` (<= 0: step_ratio) x the median of the last tracked steps
  // and by more than min_excess (Add's step rule, whatever the RMSE), without adding it.
  bool LongStep(double step, double ratio = 0.0) const;

 private:
  StepCheckOptions options_;
  std::deque<double> steps_, rmses_;
};

}  // namespace d3vo

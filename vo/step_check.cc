#include "vo/step_check.h"

#include <algorithm>
#include <sstream>
#include <vector>

#include "common/config.h"

namespace d3vo {
namespace {

double Median(const std::deque<double>& values) {
  std::vector<double> v(values.begin(), values.end());
  const auto middle = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), middle, v.end());
  return *middle;
}

}  // namespace

void StepCheckOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "step_ratio", step_ratio, 0.0, 1e6);
  CheckRange(prefix, "min_excess", min_excess, 0.0, 1e6);
  CheckRange(prefix, "rmse_ratio", rmse_ratio, 0.0, 1e6);
  CheckRange(prefix, "steps", steps, 1, 1000);
  CheckRange(prefix, "rmses", rmses, 1, 1000);
}

bool StepCheck::LongStep(double step, double ratio) const {
  if (!(options_.step_ratio > 0) || steps_.size() < 2 || rmses_.empty()) return false;
  const double typical_step = Median(steps_);
  const double times = ratio > 0 ? ratio : options_.step_ratio;
  return step > times * typical_step && step - typical_step > options_.min_excess;
}

std::string StepCheck::Add(double step, double rmse) {
  std::string why;
  if (LongStep(step)) {
    const double typical_step = Median(steps_), typical_rmse = Median(rmses_);
    if (rmse > options_.rmse_ratio * typical_rmse) {
      std::ostringstream out;
      out << "step " << step << " m against " << typical_step << " m over the last " << steps_.size()
          << " frames, at RMSE " << rmse << " against " << typical_rmse;
      why = out.str();
    }
  }
  steps_.push_back(step);
  rmses_.push_back(rmse);
  while (static_cast<int>(steps_.size()) > options_.steps) steps_.pop_front();
  while (static_cast<int>(rmses_.size()) > options_.rmses) rmses_.pop_front();
  return why;
}

}  // namespace d3vo

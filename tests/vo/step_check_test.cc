#include "vo/step_check.h"

#include <gtest/gtest.h>

#include "common/config.h"
#include "tests/test_util.h"
#include "vo/system.h"

namespace d3vo {
namespace {

// Steps of about `base` metres (a room's 5 cm by default) at RMSE 7-7.3, then one frame as given.
std::string AfterSteadySteps(double step, double rmse, const StepCheckOptions& options = {}, double base = 0.05) {
  StepCheck check(options);
  for (int i = 0; i < 12; ++i) {
    EXPECT_EQ(check.Add(base * (1 + 0.04 * (i % 3)), 7.0 + 0.3 * (i % 2)), "") << i;
  }
  return check.Add(step, rmse);
}

// The blind stretch's failure (room 701: 0.13-0.20 m per frame where the camera moved 5-6 cm,
// at RMSE 10-15 against 6-9) is flagged; a long step at the usual error, or the usual step at a
// high error, is not.
TEST(StepCheck, FlagsALongStepTrackedAtAHighError) {
  const std::string why = AfterSteadySteps(0.16, 11.0);
  EXPECT_NE(why.find("step 0.16 m against 0.052 m over the last 5 frames"), std::string::npos) << why;
  EXPECT_NE(why.find("at RMSE 11 against 7.3"), std::string::npos) << why;
  EXPECT_EQ(AfterSteadySteps(0.16, 8.0), "");   // A car speeding up, a person walking faster.
  EXPECT_EQ(AfterSteadySteps(0.05, 20.0), "");  // A lighting change.
  EXPECT_EQ(AfterSteadySteps(0.09, 11.0), "");  // Under twice the steps.
  // Slow motion: 2 cm steps, one of 6 cm is 3x as long but only 4 cm more (min_excess 5 cm).
  EXPECT_EQ(AfterSteadySteps(0.06, 11.0, {}, 0.02), "");
  EXPECT_NE(AfterSteadySteps(0.08, 11.0, {}, 0.02), "");
  StepCheckOptions off;
  off.step_ratio = 0;
  EXPECT_EQ(AfterSteadySteps(0.16, 11.0, off), "");
}

// On a road the steps are a metre: the same ratios hold, the absolute floor does not matter.
TEST(StepCheck, ScalesWithTheSteps) {
  StepCheck check{StepCheckOptions{}};
  for (int i = 0; i < 6; ++i) EXPECT_EQ(check.Add(1.0, 9.0), "");
  EXPECT_EQ(check.Add(1.9, 12.0), "");  // Under 2x.
  EXPECT_NE(check.Add(2.5, 12.5), "");
}

// Nothing is said before two steps are known, and a run of long steps is flagged at its start: once
// the history holds them they are the usual steps.
TEST(StepCheck, NeedsAHistoryAndFlagsTheOnset) {
  StepCheck check{StepCheckOptions{}};
  EXPECT_EQ(check.Add(0.05, 7.0), "");
  EXPECT_EQ(check.Add(0.5, 20.0), "");  // One step known: no judgement.
  StepCheck run{StepCheckOptions{}};
  for (int i = 0; i < 5; ++i) run.Add(0.05, 7.0);
  int flagged = 0;
  for (int i = 0; i < 10; ++i) flagged += !run.Add(0.2, 12.0).empty();
  EXPECT_GE(flagged, 1);
  EXPECT_LE(flagged, 3);
}

// LongStep is Add's step rule alone, whatever the RMSE, and adds nothing.
TEST(StepCheck, ALongStepIsTheStepRuleAlone) {
  StepCheck check{StepCheckOptions{}};
  check.Add(0.05, 7.0);
  EXPECT_FALSE(check.LongStep(1.0));  // One step known: no judgement.
  for (int i = 0; i < 5; ++i) check.Add(0.05, 7.0);
  EXPECT_TRUE(check.LongStep(0.2));   // A low RMSE does not matter (a turn onto a plain wall).
  EXPECT_FALSE(check.LongStep(0.09));  // Under twice the steps.
  EXPECT_TRUE(check.LongStep(0.2));   // Judging added nothing.
  EXPECT_FALSE(check.LongStep(0.19, 4.0));  // Its own ratio: under 4x the steps.
  EXPECT_TRUE(check.LongStep(0.21, 4.0));
  EXPECT_NE(check.Add(0.2, 12.0), "");
  StepCheck slow{StepCheckOptions{}};
  for (int i = 0; i < 6; ++i) slow.Add(0.02, 7.0);
  EXPECT_FALSE(slow.LongStep(0.06));  // 3x, but only 4 cm more (min_excess 5 cm).
  EXPECT_TRUE(slow.LongStep(0.08));
  StepCheckOptions off;
  off.step_ratio = 0;
  StepCheck none{off};
  for (int i = 0; i < 6; ++i) none.Add(0.05, 7.0);
  EXPECT_FALSE(none.LongStep(5.0));
}

}  // namespace
}  // namespace d3vo

namespace d3vo {
namespace {

// The options name their closed choices and cross-check the quantities two sections share.
TEST(VoOptions, ChoicesAreNamesAndSharedQuantitiesAgree) {
  const VoOptions defaults;
  const Json json = OptionsToJson(defaults);
  EXPECT_EQ(json["marginalize"], "distance");
  EXPECT_EQ(json["threading"], "single");
  EXPECT_EQ(json["track_against"], "prediction");
  EXPECT_EQ(json["calibrate_pose_information"], "auto");
  const VoOptions split = ResolveOptions<VoOptions>("", {"threading=split", "track_against=both"});
  EXPECT_EQ(split.threading, Threading::kSplit);
  EXPECT_EQ(split.track_against, TrackAgainst::kBoth);
  EXPECT_THROW_WITH(ResolveOptions<VoOptions>("", {"marginalize=newest"}), ConfigError,
                    "'marginalize' = 'newest' must be one of distance|oldest");
  EXPECT_THROW_WITH(ResolveOptions<VoOptions>("", {"pyramid_levels=3", "tracker.levels=4"}), ConfigError,
                    "'tracker.levels' = 4 (pyramid_levels 3) must be at most pyramid_levels");
  EXPECT_NO_THROW(ResolveOptions<VoOptions>("", {"pyramid_levels=3", "tracker.levels=3"}));
  EXPECT_THROW_WITH(ResolveOptions<VoOptions>("", {"step_check.step_ratio=-1"}), ConfigError, "step_check.step_ratio");
}

}  // namespace
}  // namespace d3vo

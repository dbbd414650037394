#include "common/logging.h"

#include <gtest/gtest.h>

#include "common/error.h"

namespace d3vo {
namespace {

TEST(ProgressBar, RendersCountRateAndEta) {
  SetLogLevel(LogLevel::kSilent);
  ProgressBar bar("frames", 200);
  bar.Advance(50);
  const std::string line = bar.Render();
  EXPECT_NE(line.find("frames ["), std::string::npos) << line;
  EXPECT_NE(line.find("] 50/200"), std::string::npos) << line;
  EXPECT_NE(line.find("/s"), std::string::npos) << line;
  EXPECT_NE(line.find("ETA"), std::string::npos) << line;
  bar.SetStatus("loss 0.123");
  EXPECT_NE(bar.Render().find("loss 0.123"), std::string::npos);
  bar.Advance(150);
  EXPECT_NE(bar.Render().find(" in "), std::string::npos);
  bar.Finish();
  SetLogLevel(LogLevel::kInfo);
}

TEST(Logging, FormatDurationAndLevels) {
  EXPECT_EQ(FormatDuration(0), "0:00");
  EXPECT_EQ(FormatDuration(75), "1:15");
  EXPECT_EQ(FormatDuration(3725), "1:02:05");
  EXPECT_EQ(ParseLogLevel("warning"), LogLevel::kWarning);
  EXPECT_THROW(ParseLogLevel("loud"), ConfigError);
}

TEST(Errors, ThrowCarriesSourceLocationAndStaysOnInRelease) {
  try {
    D3VO_CHECK_AS(DataError, 1 + 1 == 3, "arithmetic " << 42);
    FAIL() << "no exception";
  } catch (const DataError& e) {
    const std::string what = e.what();
    EXPECT_EQ(what.find("[tests/common/logging_test.cc:"), 0u) << what;
    EXPECT_NE(what.find("arithmetic 42"), std::string::npos);
  }
  EXPECT_THROW(D3VO_CHECK(false, "invariant"), InternalError);
  // Every d3vo error is a d3vo::Error.
  EXPECT_THROW(D3VO_THROW(CalibrationError, "x"), Error);
}

}  // namespace
}  // namespace d3vo

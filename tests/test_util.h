// Shared helpers for d3vo tests: temporary folders, seeded randomness, matchers, sample data.
#pragma once

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <filesystem>
#include <random>
#include <string>

namespace d3vo::testing {

// A fresh folder under the system temp dir, removed with everything in it on destruction.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::string& path() const { return path_; }
  std::string File(const std::string& name) const { return (std::filesystem::path(path_) / name).string(); }
  // Writes `contents` to path()/name (creating folders) and returns the full path.
  std::string Write(const std::string& name, const std::string& contents) const;

 private:
  std::string path_;
};

// The real sample data folder (../shared/data relative to the project root).
std::string SampleDataDir();
// The project's configs/ folder.
std::string ConfigDir();
// True when the environment variable CI is "true": there every test dependency is installed, so
// a missing one is a failure, not a skip (a broken path must not turn tests into silent skips).
bool InCi();
// Skips the calling test (with a message) when the sample data is not present; fails under CI.
#define D3VO_REQUIRE_SAMPLE_DATA()                                                                       \
  do {                                                                                                   \
    if (!std::filesystem::is_directory(::d3vo::testing::SampleDataDir())) {                              \
      if (::d3vo::testing::InCi()) FAIL() << "CI=true but the sample data is missing at "                \
                                         << ::d3vo::testing::SampleDataDir();                            \
      GTEST_SKIP() << "sample data not found at " << ::d3vo::testing::SampleDataDir();                   \
    }                                                                                                    \
  } while (false)

// A generator seeded from the test's full name, so each test is reproducible on its own.
std::mt19937_64 SeededRng();

template <class A, class B>
::testing::AssertionResult MatrixNear(const Eigen::MatrixBase<A>& actual, const Eigen::MatrixBase<B>& expected,
                                      double tolerance) {
  if (actual.rows() != expected.rows() || actual.cols() != expected.cols()) {
    return ::testing::AssertionFailure() << "size " << actual.rows() << "x" << actual.cols() << " vs "
                                         << expected.rows() << "x" << expected.cols();
  }
  const double error = (actual - expected).template lpNorm<Eigen::Infinity>();
  if (error <= tolerance) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "max abs difference " << error << " > " << tolerance << "\nactual:\n"
                                       << actual << "\nexpected:\n"
                                       << expected;
}

}  // namespace d3vo::testing

#define EXPECT_MATRIX_NEAR(actual, expected, tol) EXPECT_TRUE(::d3vo::testing::MatrixNear(actual, expected, tol))

// Expects `statement` to throw `ErrorType` whose message contains `substring`.
#define EXPECT_THROW_WITH(statement, ErrorType, substring)                                             \
  do {                                                                                                 \
    try {                                                                                              \
      statement;                                                                                       \
      ADD_FAILURE() << "expected " #ErrorType " containing \"" << (substring) << "\", nothing thrown"; \
    } catch (const ErrorType& e) {                                                                     \
      EXPECT_NE(std::string(e.what()).find(substring), std::string::npos)                              \
          << "message: " << e.what() << "\nexpected to contain: " << (substring);                      \
    }                                                                                                  \
  } while (false)

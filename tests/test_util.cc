#include "tests/test_util.h"

#include <cstdlib>

#include <unistd.h>

#include <fstream>
#include <functional>

namespace d3vo::testing {
namespace fs = std::filesystem;

TempDir::TempDir() {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = info ? std::string(info->test_suite_name()) + "." + info->name() : "d3vo";
  for (char& c : name) {
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.') c = '_';
  }
  static int counter = 0;
  path_ = (fs::temp_directory_path() /
           ("d3vo_test_" + name + "_" + std::to_string(getpid()) + "_" + std::to_string(counter++)))
              .string();
  fs::remove_all(path_);
  fs::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ignored;
  fs::remove_all(path_, ignored);
}

std::string TempDir::Write(const std::string& name, const std::string& contents) const {
  const fs::path file = fs::path(path_) / name;
  fs::create_directories(file.parent_path());
  std::ofstream(file, std::ios::binary) << contents;
  return file.string();
}

std::string SampleDataDir() { return D3VO_SAMPLE_DATA_DIR; }
std::string ConfigDir() { return D3VO_CONFIG_DIR; }

bool InCi() {
  const char* ci = std::getenv("CI");
  return ci != nullptr && std::string(ci) == "true";
}

std::mt19937_64 SeededRng() {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string name = info ? std::string(info->test_suite_name()) + "." + info->name() : "";
  return std::mt19937_64(std::hash<std::string>{}(name));
}

}  // namespace d3vo::testing

#include "common/config.h"

#include <gtest/gtest.h>

#include "common/checked_constraints.h"
#include "common/error.h"
#include "tests/test_util.h"

namespace d3vo {
namespace {

struct PyramidOptions {
  int levels = 4;
  std::vector<double> weights = {1, 0.5};
  template <class V>
  void VisitFields(V& v) {
    v("levels", levels);
    v("weights", weights);
  }
  void Check(const std::string& prefix) const { CheckRange(prefix, "levels", levels, 1, 6); }
};

enum class Device { kCpu, kCuda };
constexpr std::array<EnumChoice<Device>, 2> EnumChoices(Device) {
  return {{{Device::kCpu, "cpu"}, {Device::kCuda, "cuda"}}};
}

struct ExampleOptions {
  double huber = 9.0;
  bool use_uncertainty = true;
  Device device = Device::kCpu;
  PyramidOptions pyramid;
  template <class V>
  void VisitFields(V& v) {
    v("huber", huber);
    v("use_uncertainty", use_uncertainty);
    v("device", device);
    v("pyramid", pyramid);
  }
  void Check(const std::string& prefix) const {
    CheckRange(prefix, "huber", huber, 0.0, 100.0);
    pyramid.Check(prefix.empty() ? "pyramid" : prefix + ".pyramid");
  }
};

TEST(Config, WritesNestedDefaults) {
  const Json json = OptionsToJson(ExampleOptions{});
  EXPECT_EQ(json.dump(),
            R"({"huber":9.0,"use_uncertainty":true,"device":"cpu","pyramid":{"levels":4,"weights":[1.0,0.5]}})");
}

TEST(Config, FileThenOverridesThenCheck) {
  testing::TempDir dir;
  const std::string file = dir.Write("c.json", R"({"huber": 4.5, "pyramid": {"levels": 3}})");
  const ExampleOptions options = ResolveOptions<ExampleOptions>(file, {"pyramid.levels=5", "device=cuda"});
  EXPECT_EQ(options.huber, 4.5);
  EXPECT_EQ(options.pyramid.levels, 5);
  EXPECT_EQ(options.device, Device::kCuda);
  EXPECT_EQ(options.pyramid.weights, (std::vector<double>{1, 0.5}));
  EXPECT_TRUE(options.use_uncertainty);
  // Round trip through the resolved JSON.
  ExampleOptions copy;
  OptionsFromJson(OptionsToJson(options), &copy);
  EXPECT_EQ(OptionsToJson(copy), OptionsToJson(options));
}

TEST(Config, UnknownKeysNameTheirPath) {
  testing::TempDir dir;
  const std::string file = dir.Write("c.json", R"({"pyramid": {"levles": 3}})");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>(file, {}), ConfigError, "unknown config key 'pyramid.levles'");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>(file, {}), ConfigError, "known keys here: levels, weights");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>("", {"tracker.iterations=3"}), ConfigError,
                    "unknown config key 'tracker'");
}

TEST(Config, WrongTypesAndRangesNameTheKey) {
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>("", {"huber=\"big\""}), ConfigError,
                    "'huber' must be a number, got the string \"big\"");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>("", {"pyramid.levels=2.5"}), ConfigError,
                    "'pyramid.levels' must be an integer");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>("", {"use_uncertainty=1"}), ConfigError, "must be true or false");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>("", {"pyramid.weights=[1,\"x\"]"}), ConfigError,
                    "'pyramid.weights[1]' must be a number");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>("", {"pyramid=3"}), ConfigError, "'pyramid' must be an object");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>("", {"pyramid.levels=9"}), ConfigError,
                    "'pyramid.levels' = 9 must be in [1, 6]");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>("", {"device=tpu"}), ConfigError,
                    "config key 'device' = 'tpu' must be one of cpu|cuda");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>("", {"device=2"}), ConfigError,
                    "'device' must be one of cpu|cuda, got");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>("", {"huber"}), ConfigError, "has no '='");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>("", {"huber.x=1"}), ConfigError, "not a section");
}

TEST(Config, SyntaxErrorsNameFileLineAndColumn) {
  testing::TempDir dir;
  const std::string file = dir.Write("broken.json", "{\n  \"huber\": 3,\n  \"device\": cpu\n}\n");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>(file, {}), ConfigError, "broken.json line 3");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>(dir.File("absent.json"), {}), IoError, "does not exist");
  const std::string array = dir.Write("array.json", "[1, 2]");
  EXPECT_THROW_WITH(ResolveOptions<ExampleOptions>(array, {}), ConfigError, "must be an object");
}

// An enum field is read and written by its names, and the options reference learns its choices.
TEST(Config, EnumsAreTheirNames) {
  EXPECT_STREQ(EnumName(Device::kCuda), "cuda");
  EXPECT_EQ(EnumFromName<Device>("cpu"), Device::kCpu);
  EXPECT_FALSE(EnumFromName<Device>("CPU").has_value());
  EXPECT_EQ(EnumChoiceList<Device>(), "cpu|cuda");
  EXPECT_STREQ(EnumName(static_cast<Device>(7)), "?");
  const ExampleOptions options = ResolveOptions<ExampleOptions>("", {"device=cuda"});
  EXPECT_EQ(OptionsToJson(options)["device"], "cuda");
  EXPECT_EQ(CheckedConstraints().at("device"), "one of cpu|cuda");
}

TEST(Config, BareWordsAreStrings) {
  Json json = OptionsToJson(ExampleOptions{});
  ApplyOverride("device=cuda", &json);
  EXPECT_EQ(json["device"], "cuda");
  ApplyOverride("huber=1e-3", &json);
  EXPECT_EQ(json["huber"], 1e-3);
}

}  // namespace
}  // namespace d3vo

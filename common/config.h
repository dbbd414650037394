// JSON configuration for option structs.
//
// An option struct lists its fields once, in a member template
//
//   struct TrackerOptions {
//     int max_iterations = 10;  // LM iterations per pyramid level.
//     double huber_pixels = 9;  // Huber threshold on the intensity residual.
//     template <class V> void VisitFields(V& v) {
//       v("max_iterations", max_iterations);
//       v("huber_pixels", huber_pixels);
//     }
//     void Check(const std::string& prefix) const;  // Throws ConfigError naming prefix + field.
//   };
//
// and that one list drives reading (unknown keys and wrong types are errors naming the full key
// path), writing the resolved config, and `--set key.path=value` overrides. Nested option structs
// are fields too. Supported field types: bool, int, long, double, std::string, std::vector<double>,
// std::vector<int>, std::vector<std::string>, structs with VisitFields, and enums with choices:
//
// A closed set of choices is an enum. Beside it, in its namespace, a function found by
// argument-dependent lookup names each value:
//
//   enum class Threading { kSingle, kSplit };
//   constexpr std::array<EnumChoice<Threading>, 2> EnumChoices(Threading) {
//     return {{{Threading::kSingle, "single"}, {Threading::kSplit, "split"}}};
//   }
//
// The field is then read and written as its name; any other text is a ConfigError that names the
// key and lists the choices, and the options reference says "one of single|split".
#pragma once

#include <array>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "common/error.h"

namespace d3vo {

using Json = nlohmann::ordered_json;

template <class E>
using EnumChoice = std::pair<E, const char*>;

// The name of an enum value (its EnumChoices entry; "?" for a value outside them).
template <class E>
const char* EnumName(E value) {
  for (const auto& [v, name] : EnumChoices(E{})) {
    if (v == value) return name;
  }
  return "?";
}

// The value named `name`, if it is one of the choices.
template <class E>
std::optional<E> EnumFromName(const std::string& name) {
  for (const auto& [v, n] : EnumChoices(E{})) {
    if (name == n) return v;
  }
  return std::nullopt;
}

// "single|split".
template <class E>
std::string EnumChoiceList() {
  std::string list;
  for (const auto& choice : EnumChoices(E{})) list += (list.empty() ? "" : "|") + std::string(choice.second);
  return list;
}

// Records "one of LIST" as what `key` must be (the options reference) and throws ConfigError when
// `ok` is false.
void CheckEnumValue(bool ok, const std::string& key, const std::string& value, const std::string& list);

namespace config_internal {

struct DetectVisitor {
  template <class F>
  void operator()(const char*, F&) {}
};
template <class T, class = void>
struct HasVisitFields : std::false_type {};
template <class T>
struct HasVisitFields<T, std::void_t<decltype(std::declval<T&>().VisitFields(std::declval<DetectVisitor&>()))>>
    : std::true_type {};

std::string JoinKey(const std::string& prefix, const std::string& key);
std::string TypeName(const Json& value);
[[noreturn]] void ThrowWrongType(const std::string& key, const char* expected, const Json& value);

template <class T>
Json ToJsonValue(const T& value);

class Writer {
 public:
  explicit Writer(Json* out) : out_(out) {}
  template <class F>
  void operator()(const char* key, const F& field) {
    (*out_)[key] = ToJsonValue(field);
  }

 private:
  Json* out_;
};

template <class T>
Json ToJsonValue(const T& value) {
  if constexpr (HasVisitFields<T>::value) {
    Json object = Json::object();
    Writer writer(&object);
    const_cast<T&>(value).VisitFields(writer);  // VisitFields does not modify through a Writer.
    return object;
  } else if constexpr (std::is_enum_v<T>) {
    return Json(EnumName(value));
  } else {
    return Json(value);
  }
}

template <class T>
void FromJsonValue(const Json& value, const std::string& key, T* field);

class Reader {
 public:
  Reader(const Json& object, std::string prefix) : object_(object), prefix_(std::move(prefix)) {}
  template <class F>
  void operator()(const char* key, F& field) {
    known_.push_back(key);
    const auto it = object_.find(key);
    if (it != object_.end()) FromJsonValue(*it, JoinKey(prefix_, key), &field);
  }
  // Throws ConfigError for the first key of the object that no field claimed.
  void CheckNoUnknownKeys() const;

 private:
  const Json& object_;
  std::string prefix_;
  std::vector<std::string> known_;
};

template <class T>
void FromJsonValue(const Json& value, const std::string& key, T* field) {
  if constexpr (HasVisitFields<T>::value) {
    if (!value.is_object()) ThrowWrongType(key, "an object (a section of options)", value);
    Reader reader(value, key);
    field->VisitFields(reader);
    reader.CheckNoUnknownKeys();
  } else if constexpr (std::is_enum_v<T>) {
    const std::string list = EnumChoiceList<T>();
    if (!value.is_string()) ThrowWrongType(key, ("one of " + list).c_str(), value);
    const std::optional<T> parsed = EnumFromName<T>(value.get<std::string>());
    CheckEnumValue(parsed.has_value(), key, value.get<std::string>(), list);
    *field = *parsed;
  } else if constexpr (std::is_same_v<T, bool>) {
    if (!value.is_boolean()) ThrowWrongType(key, "true or false", value);
    *field = value.get<bool>();
  } else if constexpr (std::is_integral_v<T> && std::is_unsigned_v<T>) {
    if (!value.is_number_integer()) ThrowWrongType(key, "an integer", value);
    if (value.is_number_unsigned()) {
      const auto v = value.get<unsigned long long>();
      if (v > static_cast<unsigned long long>(std::numeric_limits<T>::max())) {
        D3VO_THROW(ConfigError, "config key '" << key << "' = " << v << " does not fit its integer type");
      }
      *field = static_cast<T>(v);
    } else {
      D3VO_THROW(ConfigError, "config key '" << key << "' = " << value.get<long long>() << " must not be negative");
    }
  } else if constexpr (std::is_integral_v<T>) {
    if (!value.is_number_integer()) ThrowWrongType(key, "an integer", value);
    const auto v = value.get<long long>();
    if (v < static_cast<long long>(std::numeric_limits<T>::min()) ||
        v > static_cast<long long>(std::numeric_limits<T>::max())) {
      D3VO_THROW(ConfigError, "config key '" << key << "' = " << v << " does not fit its integer type");
    }
    *field = static_cast<T>(v);
  } else if constexpr (std::is_floating_point_v<T>) {
    if (!value.is_number()) ThrowWrongType(key, "a number", value);
    *field = value.get<T>();
  } else if constexpr (std::is_same_v<T, std::string>) {
    if (!value.is_string()) ThrowWrongType(key, "a string", value);
    *field = value.get<std::string>();
  } else {
    // std::vector<...>
    if (!value.is_array()) ThrowWrongType(key, "an array", value);
    T result;
    for (size_t i = 0; i < value.size(); ++i) {
      typename T::value_type element;
      FromJsonValue(value[i], key + "[" + std::to_string(i) + "]", &element);
      result.push_back(element);
    }
    *field = std::move(result);
  }
}

}  // namespace config_internal

// The options as JSON, nested like the structs.
template <class T>
Json OptionsToJson(const T& options) {
  return config_internal::ToJsonValue(options);
}

// Reads `json` into `options`; keys not present keep their current values. Throws ConfigError on
// an unknown key, a wrong type, or a value out of range for an integer field, naming the key path.
template <class T>
void OptionsFromJson(const Json& json, T* options, const std::string& prefix = "") {
  if (prefix.empty()) {
    if (!json.is_object()) config_internal::ThrowWrongType("(top level)", "an object", json);
    config_internal::Reader reader(json, "");
    options->VisitFields(reader);
    reader.CheckNoUnknownKeys();
  } else {
    config_internal::FromJsonValue(json, prefix, options);
  }
}

// `json` as text; bytes that are not valid UTF-8 (e.g. in a path) become U+FFFD instead of failing.
inline std::string DumpJson(const Json& json, int indent = -1) {
  return json.dump(indent, ' ', false, Json::error_handler_t::replace);
}

// Parses a JSON file; a syntax error is a ConfigError naming the file, line and column.
Json LoadJsonFile(const std::string& path);

// Merges `overlay` into `base`: objects merge key by key, anything else replaces.
void MergeJson(const Json& overlay, Json* base);

// Applies "key.path=value" to `json`. The value is read as JSON when it parses as JSON (numbers,
// true/false, quoted strings, arrays) and as a plain string otherwise. Throws ConfigError when the
// text has no '=', the key is empty, or a path component is not an object.
void ApplyOverride(const std::string& assignment, Json* json);

// `json` (an object) as "key.path=value" overrides, one per leaf (arrays are leaves), in key order:
// a config fragment applied through ApplyOverride.
std::vector<std::string> JsonToOverrides(const Json& json, const std::string& prefix = "");

// The resolved options: defaults, then the config file (if any), then each override in order;
// then options.Check(""). Throws ConfigError naming the key of any problem.
template <class T>
T ResolveOptions(const std::string& config_file, const std::vector<std::string>& overrides) {
  T options;
  Json json = OptionsToJson(options);
  if (!config_file.empty()) {
    try {
      const Json file = LoadJsonFile(config_file);
      if (!file.is_object()) config_internal::ThrowWrongType("(top level)", "an object", file);
      MergeJson(file, &json);
      OptionsFromJson(json, &options);
    } catch (const ConfigError& e) {
      throw ConfigError(std::string(e.what()) + " (in config file " + config_file + ")");
    }
  }
  for (const std::string& assignment : overrides) {
    try {
      ApplyOverride(assignment, &json);
      OptionsFromJson(json, &options);
    } catch (const ConfigError& e) {
      throw ConfigError(std::string(e.what()) + " (in --set " + assignment + ")");
    }
  }
  if (config_file.empty() && overrides.empty()) OptionsFromJson(json, &options);  // Records the enums' choices.
  options.Check("");
  return options;
}

// Range checks for Check() implementations; the messages name prefix + key, the value and the range.
void CheckOption(bool ok, const std::string& prefix, const char* key, const std::string& value,
                 const std::string& expected);
template <class T>
void CheckRange(const std::string& prefix, const char* key, T value, T min, T max) {
  CheckOption(value >= min && value <= max, prefix, key, Json(value).dump(),
              "in [" + Json(min).dump() + ", " + Json(max).dump() + "]");
}
void CheckOneOf(const std::string& prefix, const char* key, const std::string& value,
                const std::vector<std::string>& allowed);
// A network input size: empty (the model's own) or [width, height], positive multiples of 32.
void CheckModelInputSize(const std::string& prefix, const char* key, const std::vector<int>& size);

}  // namespace d3vo

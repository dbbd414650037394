#include "common/config.h"

#include <map>
#include <sstream>

#include "common/checked_constraints.h"
#include "common/files.h"

namespace d3vo {
namespace config_internal {

std::string JoinKey(const std::string& prefix, const std::string& key) {
  return prefix.empty() ? key : prefix + "." + key;
}

std::string TypeName(const Json& value) {
  if (value.is_object()) return "an object";
  if (value.is_array()) return "an array";
  if (value.is_string()) return "the string " + value.dump();
  if (value.is_boolean()) return value.get<bool>() ? "true" : "false";
  if (value.is_null()) return "null";
  return "the number " + value.dump();
}

void ThrowWrongType(const std::string& key, const char* expected, const Json& value) {
  D3VO_THROW(ConfigError, "config key '" << key << "' must be " << expected << ", got " << TypeName(value));
}

void Reader::CheckNoUnknownKeys() const {
  for (auto it = object_.begin(); it != object_.end(); ++it) {
    bool known = false;
    for (const std::string& k : known_) known = known || k == it.key();
    if (known) continue;
    std::ostringstream list;
    for (size_t i = 0; i < known_.size(); ++i) list << (i ? ", " : "") << known_[i];
    D3VO_THROW(ConfigError, "unknown config key '" << JoinKey(prefix_, it.key()) << "'"
                                                   << (known_.empty() ? std::string(" (this section has no keys)")
                                                                      : " (known keys here: " + list.str() + ")"));
  }
}

}  // namespace config_internal

Json LoadJsonFile(const std::string& path) {
  const std::string text = ReadTextFile(path);
  try {
    return Json::parse(text, nullptr, true, /*ignore_comments=*/true);
  } catch (const Json::parse_error& e) {
    // Translate the byte offset into a line and column.
    const size_t offset = std::min<size_t>(e.byte, text.size());
    int line = 1, column = 1;
    for (size_t i = 0; i + 1 < offset; ++i) {
      if (text[i] == '\n') {
        ++line;
        column = 1;
      } else {
        ++column;
      }
    }
    D3VO_THROW(ConfigError, "config file " << path << " line " << line << " column " << column
                                           << " is not valid JSON: " << e.what());
  } catch (const Json::out_of_range& e) {
    // nlohmann's message names the number ("number overflow parsing '1e400'"); find its key.
    std::string key;
    const std::string what = e.what();
    const size_t quote = what.find('\'');
    if (quote != std::string::npos) {
      const std::string number = what.substr(quote + 1, what.find('\'', quote + 1) - quote - 1);
      const size_t at = text.find(number);
      const size_t colon = at == std::string::npos ? std::string::npos : text.rfind(':', at);
      const size_t close = colon == std::string::npos ? std::string::npos : text.rfind('"', colon);
      const size_t open = close == std::string::npos || close == 0 ? std::string::npos : text.rfind('"', close - 1);
      if (open != std::string::npos) key = text.substr(open + 1, close - open - 1);
    }
    D3VO_THROW(ConfigError, "config file " << path << ": " << (key.empty() ? "a number" : "key '" + key + "'")
                                           << " is out of range (" << what << ")");
  }
}

void MergeJson(const Json& overlay, Json* base) {
  if (overlay.is_object() && base->is_object()) {
    for (auto it = overlay.begin(); it != overlay.end(); ++it) {
      if (base->contains(it.key())) {
        MergeJson(it.value(), &(*base)[it.key()]);
      } else {
        (*base)[it.key()] = it.value();
      }
    }
  } else {
    *base = overlay;
  }
}

std::vector<std::string> JsonToOverrides(const Json& json, const std::string& prefix) {
  D3VO_CHECK_AS(ConfigError, json.is_object(),
                (prefix.empty() ? std::string("(top level)") : prefix)
                    << " is " << config_internal::TypeName(json) << ", expected an object");
  std::vector<std::string> out;
  for (const auto& [key, value] : json.items()) {
    const std::string path = config_internal::JoinKey(prefix, key);
    if (value.is_object()) {
      const std::vector<std::string> inner = JsonToOverrides(value, path);
      out.insert(out.end(), inner.begin(), inner.end());
    } else {
      out.push_back(path + "=" + value.dump());
    }
  }
  return out;
}

void ApplyOverride(const std::string& assignment, Json* json) {
  const size_t eq = assignment.find('=');
  D3VO_CHECK_AS(ConfigError, eq != std::string::npos,
                "override '" << assignment << "' has no '=' (expected key.path=value)");
  const std::string key = Trim(assignment.substr(0, eq));
  const std::string text = assignment.substr(eq + 1);
  D3VO_CHECK_AS(ConfigError, !key.empty(),
                "override '" << assignment << "' has an empty key (expected key.path=value)");
  Json value;
  try {
    value = Json::parse(text);
  } catch (const Json::parse_error&) {
    value = text;  // A bare word such as cuda or /data/kitti.
  } catch (const Json::out_of_range& e) {
    D3VO_THROW(ConfigError, "override '" << key << "=" << text << "': the number is out of range ("
                                         << "a double holds at most ~1.8e308)");
  }
  Json* node = json;
  std::string walked;
  size_t start = 0;
  while (true) {
    const size_t dot = key.find('.', start);
    const std::string part = key.substr(start, dot == std::string::npos ? std::string::npos : dot - start);
    D3VO_CHECK_AS(ConfigError, !part.empty(), "override key '" << key << "' has an empty component");
    walked = config_internal::JoinKey(walked, part);
    D3VO_CHECK_AS(ConfigError, node->is_object(),
                  "override key '" << key << "': '" << walked << "' is inside a value that is not a section");
    if (dot == std::string::npos) {
      (*node)[part] = value;
      return;
    }
    Json& child = (*node)[part];
    if (child.is_null()) child = Json::object();  // An unknown section: reported by the reader.
    node = &child;
    start = dot + 1;
  }
}

namespace {
thread_local std::map<std::string, std::string> checked_constraints;
}  // namespace

const std::map<std::string, std::string>& CheckedConstraints() { return checked_constraints; }

void CheckOption(bool ok, const std::string& prefix, const char* key, const std::string& value,
                 const std::string& expected) {
  std::string& said = checked_constraints[config_internal::JoinKey(prefix, key)];
  if (said.find(expected) == std::string::npos) said += (said.empty() ? "" : "; ") + expected;
  D3VO_CHECK_AS(ConfigError, ok,
                "config key '" << config_internal::JoinKey(prefix, key) << "' = " << value << " must be " << expected);
}

void CheckOneOf(const std::string& prefix, const char* key, const std::string& value,
                const std::vector<std::string>& allowed) {
  bool ok = false;
  std::string list;
  for (const std::string& a : allowed) {
    ok = ok || a == value;
    list += (list.empty() ? "" : "|") + a;
  }
  CheckOption(ok, prefix, key, "'" + value + "'", "one of " + list);
}

void CheckEnumValue(bool ok, const std::string& key, const std::string& value, const std::string& list) {
  CheckOption(ok, "", key.c_str(), "'" + value + "'", "one of " + list);
}

void CheckModelInputSize(const std::string& prefix, const char* key, const std::vector<int>& size) {
  const bool ok = size.empty() || (size.size() == 2 && size[0] > 0 && size[1] > 0 && size[0] % 32 == 0 &&
                                   size[1] % 32 == 0 && size[0] <= 8192 && size[1] <= 8192);
  CheckOption(ok, prefix, key, Json(size).dump(),
              "[] (the model's own size) or [width, height], positive multiples of 32 up to 8192");
}

}  // namespace d3vo

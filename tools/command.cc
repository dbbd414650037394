#include "tools/command.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <map>
#include <sstream>

#include "common/checked_constraints.h"
#include "common/error.h"
#include "common/files.h"
#include "common/logging.h"

#ifndef D3VO_VERSION
#define D3VO_VERSION "unknown"
#endif

namespace d3vo {
namespace fs = std::filesystem;

Json CommonFlags::ToJson() const {
  return Json{{"threads", threads}, {"device", device}, {"seed", seed}, {"verbose", verbose}};
}

CLI::Validator FiniteNumber(double min, double max) {
  return CLI::Validator(
      [min, max](std::string& text) -> std::string {
        char* end = nullptr;
        const double v = std::strtod(text.c_str(), &end);
        if (text.empty() || *end != '\0' || !std::isfinite(v) || v < min || v > max) {
          std::ostringstream message;
          message << "'" << text << "' is not a finite number in [" << min << ", " << max << "]";
          return message.str();
        }
        return "";
      },
      "NUMBER");
}

void AddCommonFlags(CLI::App* app, CommonFlags* flags) {
  app->add_option("--config", flags->config, "JSON config file (nested like the options; see configs/)")
      ->check(CLI::ExistingFile);
  app->add_option("--set", flags->sets, "Override one option: --set key.path=value (repeatable)")
      ->allow_extra_args(false);
  app->add_option("--out", flags->out, "Output folder");
  app->add_flag("--force", flags->force, "Allow writing into a non-empty output folder");
  app->add_option("--threads", flags->threads, "Worker threads (0 = all cores)")
      ->check(CLI::Range(0, 1024))
      ->default_val(0);
  app->add_option("--device", flags->device, "Compute device for the networks")
      ->check(CLI::IsMember({"cpu", "cuda"}))
      ->default_val("cpu");
  app->add_option("--seed", flags->seed, "Random seed (0 .. 18446744073709551615)")
      ->check(CLI::Validator(
          [](std::string& text) -> std::string {
            errno = 0;
            char* end = nullptr;
            const bool digits = !text.empty() && text.find_first_not_of("0123456789") == std::string::npos;
            std::strtoull(text.c_str(), &end, 10);
            if (!digits || errno == ERANGE || *end != '\0') {
              return "--seed '" + text + "' is not an integer in 0 .. 18446744073709551615";
            }
            return "";
          },
          "SEED"))
      ->default_val(1);
  app->add_flag("--verbose,-v", flags->verbose, "Print debug messages");
  app->add_flag("--print-config", flags->print_config,
                "Print the resolved options (a --config file for this command) and exit");
  app->add_flag("--print-options", flags->print_options,
                "Print every option with its value and what it must be (markdown) and exit");
}

namespace {

// The leaves of `json` as (key path, value) rows.
void Flatten(const Json& json, const std::string& prefix, std::vector<std::pair<std::string, Json>>* rows) {
  if (json.is_object() && !json.empty()) {
    for (const auto& [key, value] : json.items()) Flatten(value, prefix.empty() ? key : prefix + "." + key, rows);
    return;
  }
  rows->emplace_back(prefix, json);
}

// What a value without a check may be: its JSON kind.
std::string KindOf(const Json& value) {
  if (value.is_boolean()) return "true or false";
  if (value.is_number_integer()) return "an integer";
  if (value.is_number()) return "a number";
  if (value.is_string()) return "a string";
  if (value.is_array()) return "a list";
  return "any value";
}

std::string MarkdownCell(std::string text) {
  std::string out;
  for (char c : text) out += c == '|' ? std::string("\\|") : std::string(1, c);
  return out;
}

}  // namespace

bool PrintOptions(const CommonFlags& flags, const Json& options) {
  if (flags.print_config) {
    std::cout << DumpJson(options, 2) << "\n";
    return true;
  }
  if (!flags.print_options) return false;
  std::vector<std::pair<std::string, Json>> rows;
  Flatten(options, "", &rows);
  const std::map<std::string, std::string>& constraints = CheckedConstraints();
  std::cout << "| key | default | must be |\n|---|---|---|\n";
  for (const auto& [key, value] : rows) {
    if (key.empty()) continue;  // A command without options.
    const auto it = constraints.find(key);
    std::cout << "| `" << key << "` | `" << MarkdownCell(value.dump()) << "` | "
              << (it == constraints.end() ? KindOf(value)
                                          : MarkdownCell(it->second))
              << " |\n";
  }
  if (rows.empty() || (rows.size() == 1 && rows[0].first.empty())) std::cout << "| (no options) | | |\n";
  return true;
}

void RefuseUnusedFlags(const CommonFlags& flags, const std::string& command, bool uses_seed, bool uses_threads) {
  D3VO_CHECK_AS(ConfigError, uses_seed || !flags.seed_given,
                "--seed has no effect on `d3vo " << command << "` (nothing random happens there)");
  D3VO_CHECK_AS(ConfigError, uses_threads || !flags.threads_given,
                "--threads has no effect on `d3vo " << command << "` (it runs in one thread)");
}

void PrepareOutputFolder(const CommonFlags& flags) {
  D3VO_CHECK_AS(ConfigError, !flags.out.empty(), "this command needs --out DIR (where its results go)");
  std::error_code ec;
  if (fs::exists(flags.out, ec)) {
    D3VO_CHECK_AS(IoError, fs::is_directory(flags.out, ec), "--out " << flags.out << " exists and is not a folder");
    D3VO_CHECK_AS(
        IoError, flags.force || fs::is_empty(flags.out, ec),
        "--out " << flags.out << " already holds files; choose another folder or pass --force to write into it");
  }
  CreateDirectories(flags.out);
}

void WriteResolvedConfig(const CommonFlags& flags, const std::string& command, const Json& options) {
  const fs::path out(flags.out);
  WriteFileAtomically((out / "config.json").string(), DumpJson(options, 2) + "\n");
  const Json run{{"command", command}, {"version", D3VO_VERSION}, {"flags", flags.ToJson()}};
  WriteFileAtomically((out / "run.json").string(), DumpJson(run, 2) + "\n");
}

std::string DefaultModel(const std::string& command) {
  const char* env = std::getenv("D3VO_MODEL");
  const bool from_env = env != nullptr && *env != '\0';
  const std::string path = from_env ? env : (fs::path(D3VO_SOURCE_MODEL_DIR) / kDefaultModelName).string();
  std::error_code ec;
  D3VO_CHECK_AS(IoError, fs::is_regular_file(path, ec),
                command << ": no --model given and the default model " << path << " is not there"
                        << (from_env ? " (named by D3VO_MODEL)" : "")
                        << "; pass --model MODEL.d3vo (d3vo train + d3vo export make one) or set D3VO_MODEL");
  D3VO_LOG(Info) << command << ": no --model given: the default model " << path;
  return path;
}

}  // namespace d3vo

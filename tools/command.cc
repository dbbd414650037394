#include "tools/command.h"

#include <filesystem>

#include "common/error.h"
#include "common/files.h"

#ifndef D3VO_VERSION
#define D3VO_VERSION "unknown"
#endif

namespace d3vo {
namespace fs = std::filesystem;

Json CommonFlags::ToJson() const {
  return Json{{"threads", threads}, {"device", device}, {"seed", seed}, {"verbose", verbose}};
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
  app->add_option("--seed", flags->seed, "Random seed")->default_val(1);
  app->add_flag("--verbose,-v", flags->verbose, "Print debug messages");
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
  WriteFileAtomically((out / "config.json").string(), options.dump(2) + "\n");
  const Json run{{"command", command}, {"version", D3VO_VERSION}, {"flags", flags.ToJson()}};
  WriteFileAtomically((out / "run.json").string(), run.dump(2) + "\n");
}

}  // namespace d3vo

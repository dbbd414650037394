// The pieces every `d3vo` subcommand shares: the common flags, config resolution, the output
// folder and the resolved-config record.
#pragma once

#include <CLI/CLI.hpp>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "common/config.h"

namespace d3vo {

// Exit code of a run that finished but failed (e.g. `vo` lost most frames): its outputs are written.
constexpr int kExitRunFailed = 5;

// Flags every subcommand takes.
struct CommonFlags {
  std::string config;             // --config FILE.json
  std::vector<std::string> sets;  // --set key.path=value (repeatable)
  std::string out;                // --out DIR
  int threads = 0;                // --threads N (0: all cores)
  std::string device = "cpu";     // --device cpu|cuda
  uint64_t seed = 1;              // --seed
  bool verbose = false;           // --verbose
  bool force = false;             // --force: allow writing into a non-empty --out folder
  bool print_config = false;      // --print-config: print the resolved options and exit
  bool print_options = false;     // --print-options: print the options reference and exit
  bool seed_given = false;        // --seed / --threads were on the command line (set by main).
  bool threads_given = false;

  // {"threads": ..., "device": ..., "seed": ..., "verbose": ...}: recorded with every run.
  Json ToJson() const;
};

// A subcommand: its name, one-line summary, how it adds its own flags, and how it runs.
struct Command {
  std::string name;
  std::string summary;
  // Adds the command's own flags; may be empty.
  std::function<void(CLI::App*)> add_flags;
  // Runs the command and returns its exit code. Throws d3vo::Error on failure.
  std::function<int(const CommonFlags&)> run;
};

// The commands that need libtorch run in the d3vo-torch binary (tools/torch_binary.h); `d3vo`
// itself lists them with these summaries.
inline constexpr char kTrainSummary[] = "Train DepthNet and PoseNet on stereo video";
inline constexpr char kExportSummary[] = "Export a checkpoint as a model file";
inline constexpr char kInferSummary[] = "Predict depth and uncertainty maps for images";
inline constexpr char kEvalDepthSummary[] = "Evaluate predicted depth against ground truth";
inline constexpr char kBenchSummary[] =
    "Benchmark the stages on this machine (render, train, train_dist, infer, vo, vo_full) against their baselines";
inline constexpr char kDemoSummary[] =
    "D3VO end to end on a rendered test drive: the default model's depth, VO in full / dd / dso, a summary";

// A CLI11 check: the flag's value is a finite number in [min, max] (CLI::Range lets NaN through).
CLI::Validator FiniteNumber(double min, double max);

// Adds the common flags to `app`.
void AddCommonFlags(CLI::App* app, CommonFlags* flags);

// "key=<value as JSON>": an override for a command flag, with strings quoted and escaped.
// A string that is not UTF-8 (a path, say) goes as a bare word: JSON cannot carry its bytes, and
// ApplyOverride takes any text that does not parse as JSON as the string itself.
inline std::string Override(const std::string& key, const Json& value) {
  try {
    return key + "=" + value.dump();
  } catch (const Json::type_error&) {
    if (value.is_string()) return key + "=" + value.get<std::string>();
    throw;
  }
}

// Options of a command that has none: any config key is unknown.
struct NoOptions {
  template <class V>
  void VisitFields(V&) {}
  void Check(const std::string&) const {}
};

// Resolves the command's options from --config and --set (plus `extra_overrides` from the
// command's own flags, applied last).
template <class Options>
Options ResolveCommandOptions(const CommonFlags& flags, const std::vector<std::string>& extra_overrides = {}) {
  std::vector<std::string> overrides = flags.sets;
  overrides.insert(overrides.end(), extra_overrides.begin(), extra_overrides.end());
  return ResolveOptions<Options>(flags.config, overrides);
}

// --print-config: prints the resolved options as JSON (a --config file for the command);
// --print-options: the options reference, one markdown row per key (its value here, what it must
// be, from the options' Check()). Either returns true: the command then exits 0 without
// running. Call right after resolving, before anything is read or written.
bool PrintOptions(const CommonFlags& flags, const Json& options);

// Throws ConfigError when --seed / --threads were given to a command they do nothing in.
void RefuseUnusedFlags(const CommonFlags& flags, const std::string& command, bool uses_seed, bool uses_threads);

// Creates the --out folder. An existing non-empty folder is an IoError unless --force is given
// (so nothing earlier is silently overwritten).
void PrepareOutputFolder(const CommonFlags& flags);

// Writes <out>/config.json (the resolved options: a valid --config file for the same command) and
// <out>/run.json ({"command", "version", "flags": the shared flags}).
void WriteResolvedConfig(const CommonFlags& flags, const std::string& command, const Json& options);

// `d3vo synth`'s own flags; empty / -1 means "not given" (the config decides).
struct SynthFlags {
  std::string scene, variant, layout, phenomena;
  int frames = -1;
};
// Renders a synthetic sequence into flags.out (the synth command, also used by the demo).
int RunSynth(const CommonFlags& flags, const SynthFlags& synth);

// Runs the VO on a dataset folder into flags.out (the vo command, also used by the demo);
// `extra_sets` are --set overrides applied after the user's.
// `mode`: "" (as configured), an ablation mode of D3VO's terms (VoModeNames: the file
// configs/modes/NAME.json) or the path of such a JSON file (a `d3vo vo` config fragment), applied
// after --config and before --set (which can change any of its values).
int RunVo(const CommonFlags& flags, const std::string& dataset, const std::vector<std::string>& extra_sets,
          const std::string& mode = "");
// dso (no D3VO term: the predictor's depth initializes points and is their prior), dd (+ virtual
// stereo), dd+dp (+ the predicted pose), dd+du (+ the uncertainty weights), full (all).
std::vector<std::string> VoModeNames();
// The folder of the mode files: $D3VO_CONFIG_DIR/modes when set, else this source tree's configs/modes.
std::string VoModeFolder();
// The option values a mode (a name or a .json path) stands for, as --set assignments.
std::vector<std::string> VoModeOverrides(const std::string& mode);

// The model file `infer`, `eval-depth` and `vo` use when --model is not given and a model is needed:
// $D3VO_MODEL when set, else models/d3vo_road.d3vo of this source tree (models/README.md: what it
// was trained on and what it measured). Logs which file `command` uses; throws IoError naming the
// file and how to give another when it is not there.
std::string DefaultModel(const std::string& command);
constexpr const char* kDefaultModelName = "d3vo_road.d3vo";

// The commands of this build, in the order `d3vo --help` lists them.
std::vector<Command> AllCommands();

// Runs `d3vo ARGS` in this process (args[0] is the command): the command's own flag parsing and
// run, as main does; returns its exit code and throws what it throws (a flag it does not take is a
// ConfigError). What `d3vo demo` runs its steps with.
int RunCommandLine(const std::vector<std::string>& args);

// Individual commands (tools/*_command.cc).
Command InfoCommand();
Command SynthCommand();
Command VoCommand();
Command TrainCommand();
Command ExportCommand();
Command InferCommand();
Command EvalDepthCommand();
Command DemoCommand();
Command EvalOdomCommand();
Command ReportCommand();
Command BenchCommand();

// Writes the report on `inputs` into flags.out (the report command, also used by the demo).
int WriteReport(const CommonFlags& flags, const std::vector<std::string>& inputs,
                const std::vector<std::string>& extra_sets = {});

}  // namespace d3vo

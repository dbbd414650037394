// `d3vo train DATA --out RUN` (self-supervised DepthNet + PoseNet from stereo video) and
// `d3vo export RUN --out MODEL.d3vo` (one model file).
#include <cstdlib>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <memory>

#include "common/error.h"
#include "common/files.h"
#include "common/logging.h"
#include "tools/command.h"
#include "tools/launch.h"
#include "tools/plot.h"
#include "train/trainer.h"

namespace d3vo {
namespace fs = std::filesystem;
namespace {

struct TrainCommandOptions {
  TrainOptions train;
  template <class V>
  void VisitFields(V& v) {
    v("train", train);
  }
  void Check(const std::string& prefix) const { train.Check(prefix.empty() ? "train" : prefix + ".train"); }
};

struct TrainFlags {
  std::string data;
  std::string loss;    // Preset name, "" = as configured.
  std::string resume;  // Run folder to continue.
  std::string init;    // Model file to start from (train.init).
  // Data-parallel: --nproc N local ranks, or this process as one rank of a job (the environment's
  // RANK / WORLD_SIZE / MASTER_ADDR / MASTER_PORT / LOCAL_RANK where a flag is not given).
  int nproc = 0;
  int rank = -1;
  int world_size = 0;
  std::string master_addr;
  int master_port = 0;
};

// The rank flags, completed from the environment (as torchrun and mpirun-style launchers set it).
DistributedRun DistributedFromFlags(const TrainFlags& flags) {
  const auto env = [](const char* name) -> std::string {
    const char* v = std::getenv(name);
    return v == nullptr ? std::string() : std::string(v);
  };
  const auto number = [&](const char* name, const std::string& text) {
    try {
      size_t used = 0;
      const int value = std::stoi(text, &used);
      if (used == text.size()) return value;
    } catch (const std::exception&) {
    }
    D3VO_THROW(ConfigError, "the environment variable " << name << "='" << text << "' is not an integer");
  };
  DistributedRun d;
  d.rank = flags.rank >= 0 ? flags.rank : (env("RANK").empty() ? 0 : number("RANK", env("RANK")));
  d.world_size =
      flags.world_size > 0 ? flags.world_size : (env("WORLD_SIZE").empty() ? 1 : number("WORLD_SIZE", env("WORLD_SIZE")));
  d.master_addr = !flags.master_addr.empty() ? flags.master_addr
                                             : (env("MASTER_ADDR").empty() ? "127.0.0.1" : env("MASTER_ADDR"));
  d.master_port = flags.master_port > 0 ? flags.master_port
                                        : (env("MASTER_PORT").empty() ? 29500 : number("MASTER_PORT", env("MASTER_PORT")));
  d.local_rank = env("LOCAL_RANK").empty() ? 0 : number("LOCAL_RANK", env("LOCAL_RANK"));
  D3VO_CHECK_AS(ConfigError, d.world_size >= 1 && d.rank >= 0 && d.rank < d.world_size,
                "rank " << d.rank << " does not fit a world size of " << d.world_size
                        << " (--rank 0 .. --world-size - 1)");
  return d;
}

std::vector<Json> ReadJsonLines(const std::string& path) {
  std::vector<Json> lines;
  std::error_code ec;
  if (!fs::exists(path, ec)) return lines;
  for (const TextLine& line : ReadTextLines(path)) {
    try {
      lines.push_back(Json::parse(line.text));
    } catch (const std::exception&) {
      break;
    }
  }
  return lines;
}

// loss_curve.png: the training loss (a running mean over 1% of the steps), the validation loss and,
// where the data has ground truth, the validation abs_rel (loss_curve_abs_rel.png).
void WriteLossCurves(const std::string& out) {
  const std::vector<Json> train = ReadJsonLines((fs::path(out) / "train.jsonl").string());
  const std::vector<Json> val = ReadJsonLines((fs::path(out) / "val.jsonl").string());
  if (train.empty()) return;
  PlotSpec loss;
  loss.title = "Training loss (running mean) and validation loss";
  loss.x_label = "step";
  loss.y_label = "loss";
  PlotSeries running = Series("train (photometric reprojection)", {31, 119, 180});
  // abs_rel is plotted against training time (train.jsonl's elapsed_s at the validated step, which
  // counts on across --resume): what a user weighs a longer run by.
  std::map<long, double> minutes_at_step;
  const size_t window = std::max<size_t>(1, train.size() / 100);
  double sum = 0;
  for (size_t i = 0; i < train.size(); ++i) {
    sum += train[i]["loss"]["reprojection"].get<double>();
    if (i >= window) sum -= train[i - window]["loss"]["reprojection"].get<double>();
    running.x.push_back(train[i]["step"].get<double>());
    running.y.push_back(sum / static_cast<double>(std::min(i + 1, window)));
    if (train[i].contains("elapsed_s")) {
      minutes_at_step[train[i]["step"].get<long>()] = train[i]["elapsed_s"].get<double>() / 60.0;
    }
  }
  loss.series.push_back(running);
  PlotSeries validation = Series("validation (photometric reprojection)", {214, 39, 40});
  PlotSeries abs_rel = Series("validation abs_rel (metric)", {44, 160, 44});
  for (const Json& v : val) {
    validation.x.push_back(v["step"].get<double>());
    validation.y.push_back(v["reprojection"].get<double>());
    const auto at = minutes_at_step.find(v["step"].get<long>());
    if (v.contains("depth") && at != minutes_at_step.end()) {
      abs_rel.x.push_back(at->second);
      abs_rel.y.push_back(v["depth"]["abs_rel"].get<double>());
    }
  }
  if (!validation.x.empty()) loss.series.push_back(validation);
  WritePlot(loss, (fs::path(out) / "loss_curve").string());
  if (!abs_rel.x.empty()) {
    PlotSpec depth;
    depth.title = "Validation depth error against ground truth (metric, no median scaling)";
    depth.x_label = "training time (minutes)";
    depth.y_label = "abs_rel";
    depth.series.push_back(abs_rel);
    WritePlot(depth, (fs::path(out) / "loss_curve_abs_rel").string());
  }
}

int RunTrain(const CommonFlags& flags, const TrainFlags& train_flags) {
  CommonFlags f = flags;
  std::vector<std::string> overrides;
  TrainRun run;
  D3VO_CHECK_AS(ConfigError, train_flags.nproc <= 1 || (train_flags.rank < 0 && train_flags.world_size == 0),
                "--nproc starts its ranks itself; --rank and --world-size join a job started otherwise (not both)");
  run.dist = DistributedFromFlags(train_flags);
  // A rank other than 0 takes the job from rank 0 (options, seed, data, the resumed step): it needs
  // no run folder of its own, and on another machine there may be none.
  const bool follower = run.dist.rank != 0 && train_flags.nproc <= 1;
  if (!train_flags.resume.empty() && follower) {
    run.resume = true;
    run.data = train_flags.data;
  } else if (!train_flags.resume.empty()) {
    // The recorded options, then the user's --config and --set (e.g. more steps).
    const CheckpointInfo info = ReadCheckpointInfo((fs::path(train_flags.resume) / "checkpoint.pt").string());
    const Json recorded = OptionsToJson(info.options);  // Outlives the loop.
    for (const auto& [key, value] : recorded.items()) {
      overrides.push_back(Override("train." + key, value));
    }
    D3VO_CHECK_AS(ConfigError, f.out.empty() || fs::path(f.out) == fs::path(train_flags.resume),
                  "--resume continues in its own folder; leave out --out");
    f.out = train_flags.resume;
    run.data = train_flags.data.empty() ? info.data : train_flags.data;
    // The seed decides the sample order and augmentation of every step: another one would make the
    // resumed run a different run under the same name.
    D3VO_CHECK_AS(ConfigError, !flags.seed_given || flags.seed == info.seed,
                  "--resume continues " << train_flags.resume << " with its own seed " << info.seed << "; --seed "
                                        << flags.seed << " would change its sample order (leave --seed out, or "
                                        << "start a new run)");
    run.seed = info.seed;
    run.resume = true;
  } else {
    run.data = train_flags.data;
    run.seed = flags.seed;
  }
  if (!train_flags.loss.empty()) {
    // A preset switches the terms on and off; the weights and the rest come from the defaults, the
    // --config file and --set (so that `--config configs/train_kitti.json --loss baseline` keeps the
    // file's smoothness).
    const Json preset = OptionsToJson(LossOptions::Preset(train_flags.loss));  // Outlives the loop.
    for (const char* key : LossOptions::PresetSwitches()) {
      overrides.push_back(Override(std::string("train.loss.") + key, preset.at(key)));
    }
  }
  if (!train_flags.init.empty()) {
    D3VO_CHECK_AS(ConfigError, train_flags.resume.empty(),
                  "--init starts a new run from a model; --resume continues one from its checkpoint (not both)");
    RequireFile(train_flags.init, "--init model file");
    overrides.push_back(Override("train.init", train_flags.init));
  }
  overrides.insert(overrides.end(), flags.sets.begin(), flags.sets.end());
  const TrainCommandOptions options = ResolveOptions<TrainCommandOptions>(flags.config, overrides);
  if (PrintOptions(flags, OptionsToJson(options))) return 0;
  D3VO_CHECK_AS(ConfigError, !run.data.empty() || follower, "d3vo train needs a DATA folder (or --resume RUN)");
  if (train_flags.nproc > 1) {
    // The launcher: the checks above once here, then the ranks (each runs this command again).
    const int batch = options.train.batch_size, parts = train_flags.nproc * options.train.micro_batches;
    D3VO_CHECK_AS(ConfigError, batch % parts == 0,
                  "train.batch_size " << batch << " (the batch of a step over all ranks) does not split over --nproc "
                                      << train_flags.nproc << " x train.micro_batches "
                                      << options.train.micro_batches << ": make it a multiple of " << parts);
    if (!run.resume) PrepareOutputFolder(f);
    LaunchOptions launch;
    launch.processes = train_flags.nproc;
    launch.threads_given = flags.threads_given;
    launch.grace_s = options.train.dist.timeout_s + 15;
    return LaunchLocalRanks(launch);
  }
  if (follower) {
    if (!flags.verbose) SetLogLevel(LogLevel::kWarning);  // Rank 0 speaks for the job.
    run.device = flags.device;
    const TrainSummary summary = RunTraining(options.train, run);
    std::cout << "train: rank " << run.dist.rank << " of " << run.dist.world_size << " done at step "
              << summary.steps << "\n";
    return 0;
  }
  if (!run.resume) PrepareOutputFolder(f);  // Refuses a folder holding files without --force.
  run.prepare_out = [&f, &options, resume = run.resume] {
    if (!resume) {
      // --force over an earlier run: its checkpoint goes with its logs, so that neither a later
      // --resume nor `export` can take the old weights for this run's.
      for (const char* file : {"checkpoint.pt", "train.jsonl", "val.jsonl", "loss_curve.png", "loss_curve.svg",
                               "loss_curve_abs_rel.png", "loss_curve_abs_rel.svg"}) {
        std::error_code ec;
        fs::remove(fs::path(f.out) / file, ec);
        D3VO_CHECK_AS(IoError, !ec, "--force: cannot remove the earlier run's " << (fs::path(f.out) / file).string()
                                                                             << ": " << ec.message());
      }
    }
    WriteResolvedConfig(f, "train", OptionsToJson(options));
  };
  run.out = f.out;
  run.device = flags.device;
  run.on_validation = [](const std::string& out) { WriteLossCurves(out); };
  const TrainSummary summary = RunTraining(options.train, run);
  WriteLossCurves(run.out);
  if (summary.steps == summary.first_step) {
    std::cout << "train: nothing to do: " << run.out << " already has " << summary.steps
              << " steps, as many as it is configured for (raise train.steps or train.epochs with --set to go on)\n"
              << "  checkpoint " << summary.checkpoint << "\n";
    return 0;
  }
  std::cout << std::fixed << std::setprecision(4) << "train: " << summary.steps << " steps in "
            << FormatDuration(summary.seconds) << " (" << std::setprecision(2) << summary.samples_per_second
            << " samples/s), last loss " << std::setprecision(4) << summary.last_loss;
  if (summary.last_validation.contains("depth")) {
    std::cout << ", validation abs_rel " << summary.last_validation["depth"]["abs_rel"].get<double>() << " (metric)";
  }
  std::cout << "\n  checkpoint " << summary.checkpoint << "; export it: d3vo export " << run.out << " --out "
            << (fs::path(run.out) / "model.d3vo").string() << "\n";
  return 0;
}

struct ExportFlags {
  std::string checkpoint;
  std::string weights = "float32";
  std::string about;  // A JSON file stored as the metadata's "about".
};

int RunExport(const CommonFlags& flags, const ExportFlags& export_flags) {
  const std::string& checkpoint = export_flags.checkpoint;
  RefuseUnusedFlags(flags, "export", false, false);
  ResolveCommandOptions<NoOptions>(flags);
  if (PrintOptions(flags, Json::object())) return 0;
  D3VO_CHECK_AS(ConfigError, !flags.out.empty(), "d3vo export needs --out MODEL.d3vo");
  std::error_code ec;
  D3VO_CHECK_AS(IoError, !fs::is_directory(flags.out, ec),
                "--out " << flags.out << " is a folder; name the model file");
  D3VO_CHECK_AS(IoError, flags.force || !fs::exists(flags.out, ec),
                "--out " << flags.out << " exists; pass --force to replace it");
  ExportOptions export_options;
  export_options.weights = export_flags.weights;
  if (!export_flags.about.empty()) {
    export_options.about = LoadJsonFile(export_flags.about);
    D3VO_CHECK_AS(DataError, export_options.about.is_object(),
                  "--about " << export_flags.about << ": expected a JSON object ({...})");
  }
  const fs::path parent = fs::path(flags.out).parent_path();
  if (!parent.empty()) CreateDirectories(parent.string());
  const Json metadata = ExportModel(checkpoint, flags.out, export_options);
  std::cout << "export: wrote " << flags.out << " (" << metadata["input_size"][0] << "x" << metadata["input_size"][1]
            << ", depth " << metadata["depth_range"][0] << ".." << metadata["depth_range"][1] << " m, baseline "
            << metadata["baseline"] << " m, " << metadata["trained_steps"] << " steps, " << export_flags.weights
            << " weights)\n";
  return 0;
}

}  // namespace

Command TrainCommand() {
  auto train = std::make_shared<TrainFlags>();
  Command command;
  command.name = "train";
  command.summary = kTrainSummary;
  command.add_flags = [train](CLI::App* app) {
    app->add_option("data", train->data, "Dataset folder (KITTI raw / odometry, EuRoC, d3vo synth output)");
    app->add_option("--loss", train->loss, "Loss preset: baseline | ab | uncer | full (default: full)")
        ->check(CLI::IsMember(LossOptions::PresetNames()));
    app->add_option("--resume", train->resume, "Continue the run in this folder from its checkpoint");
    app->add_option("--init", train->init,
                    "Start from this model's weights (fine-tuning; a d3vo export, e.g. models/d3vo_road.d3vo)");
    app->add_option("--nproc", train->nproc,
                    "Train data-parallel in this many processes on this machine (--threads is per process; "
                    "default: the cores shared out)")
        ->check(CLI::Range(1, 1024));
    app->add_option("--rank", train->rank, "This process's rank in a job over several machines (env RANK)")
        ->check(CLI::Range(0, 1 << 20));
    app->add_option("--world-size", train->world_size, "Processes in the job, all machines (env WORLD_SIZE)")
        ->check(CLI::Range(1, 1 << 20));
    app->add_option("--master-addr", train->master_addr,
                    "Host of rank 0, where the job meets (env MASTER_ADDR; default 127.0.0.1)");
    app->add_option("--master-port", train->master_port, "Port of the meeting point (env MASTER_PORT; default 29500)")
        ->check(CLI::Range(1, 65535));
  };
  command.run = [train](const CommonFlags& flags) { return RunTrain(flags, *train); };
  return command;
}

Command ExportCommand() {
  auto export_flags = std::make_shared<ExportFlags>();
  Command command;
  command.name = "export";
  command.summary = kExportSummary;
  command.add_flags = [export_flags](CLI::App* app) {
    app->add_option("checkpoint", export_flags->checkpoint, "A training run folder or its checkpoint.pt")->required();
    app->add_option("--weights", export_flags->weights,
                    "Stored precision: float32 (as trained) or float16 (half the file; loaded as float32)")
        ->check(CLI::IsMember({"float32", "float16"}));
    app->add_option("--about", export_flags->about,
                    "A JSON file (an object) stored in the model's metadata as \"about\": how its data was made, "
                    "what it measured");
  };
  command.run = [export_flags](const CommonFlags& flags) { return RunExport(flags, *export_flags); };
  return command;
}

}  // namespace d3vo

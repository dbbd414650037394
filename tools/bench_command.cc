// `d3vo bench`: the stages' speed on this machine in one command — the renderer, a training step
// and its parts, data-parallel training in two processes, DepthNet / PoseNet inference, the VO engine's tracking and backend, the VO end to
// end with the networks — each repeated, as median and spread, with the baseline the repository
// has for it measured in the same run and the ratio. One table and OUT/bench.json; the CPU model
// and its vector extensions head both (results differ by 3x between AVX2-only and AMX CPUs).
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iomanip>
#include <iostream>
#include <memory>
#include <set>
#include <sstream>
#include <thread>

#include "common/config.h"
#include "common/error.h"
#include "common/files.h"
#include "common/interrupt.h"
#include "common/logging.h"
#include "infer/depth_model.h"
#include "tools/command.h"
#include "infer/torch_runtime.h"
#include "train/trainer.h"

namespace d3vo {
namespace fs = std::filesystem;
namespace {

using Clock = std::chrono::steady_clock;

const std::vector<std::string> kStages = {"render", "train", "train_dist", "infer", "vo", "vo_full"};

struct BenchFlags {
  bool quick = false;
  std::vector<std::string> only;
  int repeats = 0;  // 0: 3 (--quick: 2).
  std::string model;
};

// One measured quantity: its repeats, and its baseline's when there is one.
struct Row {
  Row(std::string stage_name, std::string measure, std::string unit_name)
      : stage(std::move(stage_name)), what(std::move(measure)), unit(std::move(unit_name)) {}
  std::string stage, what, unit;
  std::vector<double> values;
  std::string baseline;  // What the baseline is ("" when none).
  std::vector<double> baseline_values;
  bool higher_is_better = false;  // frames/s rather than ms.
};

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

// The CPU's model name and the vector extensions that decide these numbers.
Json CpuDescription() {
  std::ifstream in("/proc/cpuinfo");
  std::string line, model, flags;
  while (std::getline(in, line)) {
    const auto value = [&] { return Trim(line.substr(line.find(':') + 1)); };
    if (model.empty() && line.rfind("model name", 0) == 0) model = value();
    if (flags.empty() && line.rfind("flags", 0) == 0) flags = " " + value() + " ";
  }
  Json extensions = Json::array();
  for (const char* f : {"sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512_vnni", "avx512_bf16", "amx_tile",
                        "amx_bf16", "amx_int8"}) {
    if (flags.find(" " + std::string(f) + " ") != std::string::npos) extensions.push_back(f);
  }
  return {{"model", model.empty() ? "unknown" : model},
          {"extensions", extensions},
          {"cores", std::thread::hardware_concurrency()}};
}

std::string Num(double v) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(v >= 100 ? 0 : v >= 10 ? 1 : 2) << v;
  return s.str();
}

class Bench {
 public:
  Bench(const CommonFlags& flags, const BenchFlags& bench, std::string out)
      : bench_(bench), out_(std::move(out)) {
    repeats_ = bench.repeats > 0 ? bench.repeats : (bench.quick ? 2 : 3);
    threads_ = std::to_string(flags.threads);
  }

  void Run() {
    const std::set<std::string> only(bench_.only.begin(), bench_.only.end());
    for (const std::string& stage : kStages) {
      if (!only.empty() && !only.count(stage)) continue;
      ThrowIfInterrupted("bench: before " + stage);
      std::cout << "\nbench: " << stage << " (" << repeats_ << " repeats)\n" << std::flush;
      if (stage == "render") Render();
      if (stage == "train") Train();
      if (stage == "train_dist") TrainDistributed();
      if (stage == "infer") Infer();
      if (stage == "vo") Vo(false);
      if (stage == "vo_full") Vo(true);
    }
  }

  const std::vector<Row>& rows() const { return rows_; }
  int repeats() const { return repeats_; }

 private:
  int Frames() const { return bench_.quick ? 30 : 150; }

  // The renderer: frames/s of a road drive, 640x192, mild phenomena (the demo's).
  std::string Drive() {
    const std::string data = out_ + "/drive";
    if (drive_rendered_) return data + "/sequences/00";
    Row row{"render", "road drive 640x192, mild phenomena", "frames/s"};
    row.higher_is_better = true;
    for (int r = 0; r < (render_requested_ ? repeats_ : 1); ++r) {
      const Clock::time_point start = Clock::now();
      RunCommandLine({"synth", "--layout", "kitti-odometry", "--phenomena", "mild", "--frames",
                      std::to_string(Frames()), "--seed", "300", "--set", "velodyne=false", "--threads", threads_,
                      "--out", data, "--force"});
      row.values.push_back(Frames() / std::chrono::duration<double>(Clock::now() - start).count());
    }
    if (render_requested_) rows_.push_back(row);
    drive_rendered_ = true;
    return data + "/sequences/00";
  }

  void Render() {
    render_requested_ = true;
    drive_rendered_ = false;
    Drive();
  }

  // One training step (416x128, batch 4, the full loss, each scale at its own resolution: the
  // training default) and its parts; baseline: the plain tensor-operation loss at full resolution.
  void Train() {
    LossOptions fast = LossOptions::Preset("full");
    fast.full_resolution_scales = false;
    LossOptions plain = LossOptions::Preset("full");
    plain.shared_target_statistics = false;
    plain.fused_warp = false;
    plain.full_resolution_scales = true;
    const int steps = bench_.quick ? 2 : 4;
    Row total{"train", "step 416x128 batch 4 (full loss)", "ms"};
    total.baseline = "plain tensor operations, every scale at full resolution";
    Row networks{"train", "  networks (forward)", "ms"}, loss{"train", "  loss", "ms"},
        backward{"train", "  backward", "ms"}, optimizer{"train", "  Adam", "ms"};
    for (int r = 0; r < repeats_; ++r) {
      const StepTiming t = BenchmarkTrainingStep(416, 128, 4, steps, fast);
      total.values.push_back(t.total_ms);
      networks.values.push_back(t.networks_ms);
      loss.values.push_back(t.loss_ms);
      backward.values.push_back(t.backward_ms);
      optimizer.values.push_back(t.optimizer_ms);
      total.baseline_values.push_back(BenchmarkTrainingStep(416, 128, 4, steps, plain).total_ms);
      std::cout << "  repeat " << r + 1 << ": " << Num(t.total_ms) << " ms (baseline "
                << Num(total.baseline_values.back()) << " ms)\n";
    }
    for (Row* row : {&total, &networks, &loss, &backward, &optimizer}) rows_.push_back(*row);
  }

  // Data-parallel training on this machine: samples/s of `d3vo train --nproc 2 --threads 1` against
  // one process with both threads (416x128 on the rendered drive, a global batch of 4, the full
  // loss), and the share of a step that rank 0 waits for the gradients' all-reduce after its own
  // backward pass. From each run's train.jsonl: the median over the steps after the first two.
  void TrainDistributed() {
    const std::string drive = Drive();
    const int steps = bench_.quick ? 5 : 12;
    Row rate{"train_dist", "2 processes x 1 thread, 416x128, global batch 4", "samples/s"};
    rate.baseline = "1 process x 2 threads";
    rate.higher_is_better = true;
    Row wait{"train_dist", "  all-reduce wait after the backward pass (share of a step)", "%"};
    const std::string folder = out_ + "/train_dist";
    CreateDirectories(folder);
    const auto median_of = [&](const std::string& run, const std::function<double(const Json&)>& value) {
      std::vector<double> v;
      for (const TextLine& line : ReadTextLines(folder + "/" + run + "/train.jsonl")) {
        const Json j = Json::parse(line.text);
        if (j["step"].get<long>() > 2) v.push_back(value(j));
      }
      return Median(v);
    };
    for (int r = 0; r < repeats_; ++r) {
      const std::vector<std::string> common = {
          "train", drive, "--force", "--set", "train.data.width=416", "--set", "train.data.height=128", "--set",
          "train.batch_size=4", "--set", "train.val_frames=0", "--set", "train.steps=" + std::to_string(steps)};
      for (const bool distributed : {false, true}) {
        const std::string run = distributed ? "two_processes" : "one_process";
        std::vector<std::string> args = common;
        args.insert(args.end(), {"--out", folder + "/" + run, "--threads", distributed ? "1" : "2"});
        if (distributed) args.insert(args.end(), {"--nproc", "2"});
        RunSubprocess(args, folder + "/" + run + ".log");
      }
      const double one = median_of("one_process", [](const Json& j) { return j["samples_per_s"].get<double>(); });
      const double two = median_of("two_processes", [](const Json& j) { return j["samples_per_s"].get<double>(); });
      const double share = median_of("two_processes", [](const Json& j) {
        return 100.0 * j["ms"]["allreduce_wait"].get<double>() / j["ms"]["step"].get<double>();
      });
      rate.values.push_back(two);
      rate.baseline_values.push_back(one);
      wait.values.push_back(share);
      std::cout << "  repeat " << r + 1 << ": " << Num(two) << " samples/s (one process " << Num(one)
                << "); all-reduce wait " << Num(share) << "% of a step\n";
    }
    rows_.push_back(rate);
    rows_.push_back(wait);
  }

  // `d3vo ARGS` as a child process (the launcher of --nproc reads its own command line), its output
  // in `log`. Throws IoError naming the log when it fails.
  static void RunSubprocess(const std::vector<std::string>& args, const std::string& log) {
    std::vector<std::string> all = {"/proc/self/exe"};
    all.insert(all.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    std::cout.flush();
    const pid_t pid = ::fork();
    if (pid == 0) {
      const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (fd >= 0) ::dup2(fd, 1), ::dup2(fd, 2);
      ::execv("/proc/self/exe", argv.data());
      ::_exit(127);
    }
    D3VO_CHECK_AS(IoError, pid > 0, "bench: cannot start d3vo train");
    int status = 0;
    while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    D3VO_CHECK_AS(IoError, WIFEXITED(status) && WEXITSTATUS(status) == 0,
                  "bench: d3vo " << args[0] << " failed; its output: " << log);
  }

  // DepthNet and PoseNet at 416x128, batch 1, as `d3vo infer` and the VO run them; baseline: the
  // networks as training runs them.
  void Infer() {
    const int runs = bench_.quick ? 5 : 10;
    Row depth{"infer", "DepthNet 416x128 batch 1", "ms"}, pose{"infer", "PoseNet 416x128 batch 1", "ms"};
    depth.baseline = pose.baseline = "as in training (4 scales, batch norm)";
    for (int r = 0; r < repeats_; ++r) {
      const InferenceTiming t = BenchmarkInference(416, 128, 1, runs, InferenceVariant::kOneDnn);
      const InferenceTiming base = BenchmarkInference(416, 128, 1, runs, InferenceVariant::kAsTrained);
      depth.values.push_back(t.depth_ms);
      pose.values.push_back(t.pose_ms);
      depth.baseline_values.push_back(base.depth_ms);
      pose.baseline_values.push_back(base.pose_ms);
    }
    rows_.push_back(depth);
    rows_.push_back(pose);
  }

  // The VO on the rendered drive: with the renderer's depth (the engine alone) or, full, with the
  // model (the networks, every D3VO term). ms per frame from vo's summary.json.
  void Vo(bool full) {
    const std::string drive = Drive();
    const std::string stage = full ? "vo_full" : "vo";
    std::vector<std::string> args = {"vo", drive, "--out", out_ + "/" + stage, "--force"};
    if (full) {  // --threads: the networks' (the VO itself is one thread).
      const std::string model = bench_.model.empty() ? DefaultModel("bench") : bench_.model;
      args.insert(args.end(), {"--mode", "full", "--model", model, "--set", "depth=model", "--threads", threads_});
    } else {
      args.insert(args.end(), {"--set", "depth=ground-truth"});
    }
    const std::string what = full ? "VO --mode full with the model, 640x192" : "VO engine (exact depth), 640x192";
    Row median{stage, what + ": frame (median)", "ms"}, p95{stage, "  frame (95th percentile)", "ms"},
        tracking{stage, "  tracking (mean)", "ms"}, backend{stage, "  backend (mean per frame)", "ms"},
        networks{stage, "  networks (mean per frame)", "ms"};
    for (int r = 0; r < repeats_; ++r) {
      RunCommandLine(args);
      const Json s = LoadJsonFile(out_ + "/" + stage + "/summary.json")["ms_per_frame"];
      median.values.push_back(s.value("median", 0.0));
      p95.values.push_back(s.value("p95", 0.0));
      tracking.values.push_back(s.value("tracking", 0.0));
      backend.values.push_back(s.value("backend", 0.0));
      networks.values.push_back(s.value("pose_prediction", 0.0) + s.value("keyframe_prediction", 0.0));
    }
    for (Row* row : {&median, &p95, &tracking, &backend}) rows_.push_back(*row);
    if (full) rows_.push_back(networks);
  }

  const BenchFlags& bench_;
  std::string out_;
  int repeats_ = 3;
  std::string threads_;
  bool drive_rendered_ = false, render_requested_ = false;
  std::vector<Row> rows_;
};

int RunBench(const CommonFlags& flags, const BenchFlags& bench) {
  RefuseUnusedFlags(flags, "bench", false, true);
  ResolveCommandOptions<NoOptions>(flags);
  if (PrintOptions(flags, Json::object())) return 0;
  for (const std::string& stage : bench.only) {
    D3VO_CHECK_AS(ConfigError, std::find(kStages.begin(), kStages.end(), stage) != kStages.end(),
                  "--only " << stage << ": the stages are render, train, train_dist, infer, vo, vo_full");
  }
  const std::string out = flags.out.empty() ? "runs/bench" : flags.out;
  CommonFlags out_flags = flags;
  out_flags.out = out;
  // An earlier bench's folder is measured into again; any other non-empty folder needs --force.
  std::error_code ec;
  if (fs::is_regular_file(out + "/run.json", ec) && LoadJsonFile(out + "/run.json").value("command", "") == "bench")
    out_flags.force = true;
  PrepareOutputFolder(out_flags);
  WriteResolvedConfig(out_flags, "bench", Json::object());
  const Json cpu = CpuDescription();
  std::cout << "d3vo bench" << (bench.quick ? " --quick" : "") << ": " << cpu["model"].get<std::string>() << " ("
            << cpu["cores"] << " cores; " << DumpJson(cpu["extensions"]) << "), " << TorchDescription() << "\n";
  const Clock::time_point start = Clock::now();
  Bench b(flags, bench, out);
  b.Run();

  // The table (and the same numbers in bench.json).
  Json rows = Json::array();
  std::ostringstream table;
  table
      << "\n| stage | measure | median | spread (min - max) | baseline (median) | ratio |\n|---|---|---|---|---|---|\n";
  for (const Row& r : b.rows()) {
    const double median = Median(r.values);
    const auto [lo, hi] = std::minmax_element(r.values.begin(), r.values.end());
    Json row = {{"stage", r.stage},   {"measure", Trim(r.what)}, {"unit", r.unit},
                {"values", r.values}, {"median", median},        {"min", *lo},
                {"max", *hi}};
    std::string baseline = "-", ratio = "-";
    if (!r.baseline_values.empty()) {
      const double base = Median(r.baseline_values);
      const double speedup = r.higher_is_better ? median / base : base / median;
      row["baseline"] = {{"what", r.baseline}, {"values", r.baseline_values}, {"median", base}};
      row["speedup"] = speedup;
      baseline = Num(base) + " " + r.unit + " (" + r.baseline + ")";
      std::ostringstream r2;
      r2 << std::fixed << std::setprecision(2) << speedup << "x";  // Always two decimals.
      ratio = r2.str();
    }
    rows.push_back(row);
    table << "| " << r.stage << " | " << r.what << " | " << Num(median) << " " << r.unit << " | " << Num(*lo) << " - "
          << Num(*hi) << " | " << baseline << " | " << ratio << " |\n";
  }
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  const Json result = {{"cpu", cpu},           {"torch", TorchDescription()}, {"threads", flags.threads},
                       {"quick", bench.quick}, {"repeats", b.repeats()},      {"seconds", seconds},
                       {"rows", rows}};
  WriteFileAtomically(out + "/bench.json", DumpJson(result, 2) + "\n");
  std::cout << table.str() << "\n"
            << cpu["model"].get<std::string>() << ", " << DumpJson(cpu["extensions"])
            << "; ratio: the baseline's time over this one's (above 1: faster than the baseline). " << Num(seconds)
            << " s in all; " << out << "/bench.json\n";
  return 0;
}

}  // namespace

Command BenchCommand() {
  auto bench = std::make_shared<BenchFlags>();
  Command command;
  command.name = "bench";
  command.summary = kBenchSummary;
  command.add_flags = [bench](CLI::App* app) {
    app->add_flag("--quick", bench->quick, "About a minute: fewer frames, steps and repeats");
    app->add_option("--only", bench->only, "Only these stages: render, train, train_dist, infer, vo, vo_full (repeatable)");
    app->add_option("--repeats", bench->repeats, "Repeats of each stage (default 3, --quick 2)")
        ->check(CLI::Range(1, 100));
    app->add_option("--model", bench->model, "vo_full's model (default: the default model, models/README.md)");
  };
  command.run = [bench](const CommonFlags& flags) -> int { return RunBench(flags, *bench); };
  return command;
}

}  // namespace d3vo

// Data-parallel training (train/distributed.h, `d3vo train --nproc` / --rank): two processes on
// this machine over Gloo on the loopback device. The weights of a 2-rank run equal those of one
// process that computes the same two per-rank batches and averages their gradients (micro_batches
// 2); a resumed 2-rank run (and one resumed in a single process) ends with the weights of an
// uninterrupted one; a killed, a hung and a missing rank end the job naming it, the checkpoint whole.
#include <ATen/ATen.h>
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <torch/serialize.h>
#include <torch/serialize/archive.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>

#include "common/config.h"
#include "common/files.h"
#include "infer/networks.h"
#include "tests/test_util.h"
#include "tests/tools/cli_util.h"
#include "tests/train/fixtures.h"
#include "train/trainer.h"

namespace d3vo {
namespace {
namespace fs = std::filesystem;
using testing::BackgroundD3vo;
using testing::RunD3vo;
using testing::RunResult;

// Every parameter (not the batch-norm running statistics: each rank keeps its own, rank 0's are
// saved) of both networks in a checkpoint.
std::map<std::string, at::Tensor> Parameters(const std::string& checkpoint) {
  torch::serialize::InputArchive archive, depth, pose;
  archive.load_from(checkpoint);
  archive.read("depth_net", depth);
  archive.read("pose_net", pose);
  DepthNet depth_net;
  PoseNet pose_net(1.0, 1.0);
  depth_net->load(depth);
  pose_net->load(pose);
  std::map<std::string, at::Tensor> tensors;
  for (const auto& p : depth_net->named_parameters()) tensors["depth." + p.key()] = p.value().clone();
  for (const auto& p : pose_net->named_parameters()) tensors["pose." + p.key()] = p.value().clone();
  return tensors;
}

// The largest difference between two checkpoints' parameters, relative to the largest change the
// training made to any of them (`start`: the weights before), so that "equal within float
// tolerance" does not pass by the steps doing nothing.
struct Difference {
  double max_abs = 0;     // Largest |a - b| over every parameter.
  double max_change = 0;  // Largest |a - start|.
};
Difference Compare(const std::string& a_path, const std::string& b_path, const std::string& start_path) {
  const auto a = Parameters(a_path), b = Parameters(b_path), start = Parameters(start_path);
  Difference d;
  EXPECT_EQ(a.size(), b.size());
  for (const auto& [name, t] : a) {
    d.max_abs = std::max(d.max_abs, (t - b.at(name)).abs().max().item<double>());
    d.max_change = std::max(d.max_change, (t - start.at(name)).abs().max().item<double>());
  }
  return d;
}

int FreePort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t length = sizeof(address);
  bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address));
  getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length);
  close(fd);
  return ntohs(address.sin_port);
}

class Distributed : public ::testing::Test {
 protected:
  void SetUp() override { drive_ = RenderDrive(dir_, 16); }

  // d3vo train on the tiny drive: batch 2 at 128x64, `steps` steps, lr drop at the end (a run
  // resumed with more steps keeps its schedule), one validation frame.
  std::string Train(const std::string& extra, long steps) const {
    return "train " + drive_ +
           " --seed 5 --set train.data.width=128 --set train.data.height=64 --set train.data.val_every=5"
           " --set train.batch_size=2 --set train.val_frames=1 --set train.lr_drop_at=1 --set train.steps=" +
           std::to_string(steps) + " " + extra;
  }

  testing::TempDir dir_;
  std::string drive_;
};

TEST_F(Distributed, TwoRanksEqualOneProcessAveragingTheGradientsOfTheirBatches) {
  const RunResult two = RunD3vo(Train("--nproc 2 --out " + dir_.File("two"), 3));
  ASSERT_EQ(two.exit_code, 0) << two.output;
  EXPECT_NE(two.output.find("2 ranks x 1 samples = a global batch of 2"), std::string::npos) << two.output;
  const RunResult one = RunD3vo(Train("--threads 1 --set train.micro_batches=2 --out " + dir_.File("one"), 3));
  ASSERT_EQ(one.exit_code, 0) << one.output;
  const RunResult start = RunD3vo(Train("--threads 1 --out " + dir_.File("start"), 1) + " --set train.learning_rate=1e-9");
  ASSERT_EQ(start.exit_code, 0) << start.output;
  const Difference d = Compare(dir_.File("two/checkpoint.pt"), dir_.File("one/checkpoint.pt"),
                               dir_.File("start/checkpoint.pt"));
  EXPECT_GT(d.max_change, 1e-4);  // Three Adam steps of 3e-4 moved the weights ...
  EXPECT_LT(d.max_abs, 1e-3 * d.max_change) << d.max_abs << " of " << d.max_change;  // ... the same way.
  // Rank 0 alone writes the log, which says the world size and the global batch; its loss is the
  // mean over the ranks, the single process's mean over its two parts.
  const std::vector<TextLine> two_log = ReadTextLines(dir_.File("two/train.jsonl"));
  const std::vector<TextLine> one_log = ReadTextLines(dir_.File("one/train.jsonl"));
  ASSERT_EQ(two_log.size(), 3u);
  ASSERT_EQ(one_log.size(), 3u);
  for (size_t k = 0; k < 3; ++k) {
    const Json a = Json::parse(two_log[k].text), b = Json::parse(one_log[k].text);
    EXPECT_EQ(a["world_size"], 2);
    EXPECT_EQ(a["global_batch"], 2);
    EXPECT_TRUE(a["ms"].contains("allreduce_wait"));
    EXPECT_NEAR(a["loss"]["total"].get<double>(), b["loss"]["total"].get<double>(), 1e-5);
  }
}

TEST_F(Distributed, AResumedRunEndsWithTheWeightsOfAnUninterruptedOneWhateverItsWorldSize) {
  ASSERT_EQ(RunD3vo(Train("--nproc 2 --out " + dir_.File("straight"), 4)).exit_code, 0);
  const RunResult first = RunD3vo(Train("--nproc 2 --out " + dir_.File("split"), 2));
  ASSERT_EQ(first.exit_code, 0) << first.output;
  fs::copy(dir_.File("split"), dir_.File("split_alone"), fs::copy_options::recursive);
  const RunResult resumed = RunD3vo("train --nproc 2 --resume " + dir_.File("split") + " --set train.steps=4");
  ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
  ASSERT_EQ(ReadTextLines(dir_.File("split/train.jsonl")).size(), 4u);
  const Difference same = Compare(dir_.File("straight/checkpoint.pt"), dir_.File("split/checkpoint.pt"),
                                  dir_.File("split_alone/checkpoint.pt"));
  EXPECT_GT(same.max_change, 1e-5);
  EXPECT_LT(same.max_abs, 1e-6 * std::max(1.0, same.max_change)) << same.max_abs;
  // The same job continued in one process: the global batch, the sample order and the schedule stay
  // (the batch splits into micro-batches as it split into ranks); what changes is the summation order.
  const RunResult alone = RunD3vo("train --threads 1 --resume " + dir_.File("split_alone") +
                                  " --set train.steps=4 --set train.micro_batches=2");
  ASSERT_EQ(alone.exit_code, 0) << alone.output;
  const Difference close = Compare(dir_.File("straight/checkpoint.pt"), dir_.File("split_alone/checkpoint.pt"),
                                   dir_.File("split/checkpoint.pt"));
  EXPECT_LT(close.max_abs, 1e-3 * same.max_change + 1e-6) << close.max_abs;
}

TEST_F(Distributed, AKilledOrHungRankEndsTheJobNamingItAndTheCheckpointLoads) {
  for (const int signal : {SIGKILL, SIGSTOP}) {
    SCOPED_TRACE(signal == SIGKILL ? "killed" : "hung");
    const std::string out = dir_.File(signal == SIGKILL ? "killed" : "hung");
    // Started by hand, as on two machines.
    const std::string job = " --threads 1 --world-size 2 --master-port " + std::to_string(FreePort()) +
                            " --set train.checkpoint_every=1 --set train.dist.timeout_s=8";
    const std::string log0 = out + ".rank0.log", log1 = out + ".rank1.log";
    BackgroundD3vo rank0(Train("--rank 0 --out " + out + job, 10000), log0);
    BackgroundD3vo rank1(Train("--rank 1" + job, 10000), log1);
    const std::string train_log = out + "/train.jsonl";
    ASSERT_TRUE(rank0.WaitUntil([&] { return testing::CountLinesIn(train_log) >= 2; }, 120.0));
    rank1.Signal(signal);
    const auto t0 = std::chrono::steady_clock::now();
    const RunResult result = rank0.Wait();
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    // At once for a closed connection; the timeout (8 s) and the 2.5 s look at the heartbeats for a hang.
    EXPECT_LT(seconds, signal == SIGKILL ? 8.0 : 20.0);
    EXPECT_EQ(result.exit_code, 3) << result.output;
    std::ifstream file(log0);
    const std::string said((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
    EXPECT_NE(said.find(signal == SIGKILL ? "rank 1 was lost after step" : "rank 1 stopped responding after step"),
              std::string::npos)
        << said;
    EXPECT_NE(said.find("the last good checkpoint is"), std::string::npos) << said;
    if (signal == SIGSTOP) rank1.Signal(SIGKILL);
    rank1.Wait();
    // The checkpoint on disk is whole and holds the steps every rank completed.
    const CheckpointInfo info = ReadCheckpointInfo(out + "/checkpoint.pt");
    EXPECT_GE(info.step, 2);
    const RunResult exported = RunD3vo("export " + out + " --out " + out + "/model.d3vo");
    EXPECT_EQ(exported.exit_code, 0) << exported.output;
  }
}

TEST_F(Distributed, TheLauncherEndsTheJobWhenAWorkerDies) {
  const std::string out = dir_.File("launched");
  BackgroundD3vo job(Train("--nproc 2 --out " + out + " --set train.checkpoint_every=1", 10000), out + ".log");
  ASSERT_TRUE(job.WaitUntil([&] { return testing::CountLinesIn(out + "/train.jsonl") >= 2; }, 120.0));
  // Rank 1: the launcher's child whose command line says --rank 1.
  pid_t rank1 = -1;
  for (const auto& entry : fs::directory_iterator("/proc")) {
    std::ifstream cmdline(entry.path() / "cmdline", std::ios::binary);
    const std::string line((std::istreambuf_iterator<char>(cmdline)), std::istreambuf_iterator<char>());
    if (line.find(out + '\0') != std::string::npos && line.find(std::string("--rank") + '\0' + "1" + '\0') !=
                                                          std::string::npos) {
      rank1 = std::stoi(entry.path().filename().string());
    }
  }
  ASSERT_GT(rank1, 0);
  kill(rank1, SIGKILL);
  const auto t0 = std::chrono::steady_clock::now();
  const RunResult result = job.Wait();
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 10.0);
  EXPECT_EQ(result.exit_code, 3);  // Rank 0's: the lost rank is an input/output error.
  std::ifstream file(out + ".log");
  const std::string said((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
  EXPECT_NE(said.find("rank 1 (pid " + std::to_string(rank1) + ") was killed by signal 9"), std::string::npos) << said;
  EXPECT_NE(said.find("rank 1 was lost"), std::string::npos) << said;
  EXPECT_GE(ReadCheckpointInfo(out + "/checkpoint.pt").step, 2);
}

TEST_F(Distributed, ARankThatCannotJoinSaysWhatItWaitedFor) {
  const std::string port = std::to_string(FreePort());
  const RunResult alone = RunD3vo(Train("--rank 1 --world-size 2 --master-port " + port +
                                            " --set train.dist.timeout_s=2",
                                        4));
  EXPECT_EQ(alone.exit_code, 3);
  EXPECT_NE(alone.output.find("rank 1 could not reach the rendezvous at 127.0.0.1:" + port + " within 2 s"),
            std::string::npos)
      << alone.output;
  const RunResult host = RunD3vo(Train("--rank 0 --world-size 3 --master-port " + port + " --out " +
                                           dir_.File("waiting") + " --set train.dist.timeout_s=2",
                                       4));
  EXPECT_EQ(host.exit_code, 3);
  EXPECT_NE(host.output.find("ranks 1, 2 of 3 did not join the job at 127.0.0.1:" + port + " within 2 s"),
            std::string::npos)
      << host.output;
  // A batch that does not split over the ranks is refused before anything starts.
  const RunResult uneven = RunD3vo(Train("--nproc 3 --out " + dir_.File("uneven"), 4));
  EXPECT_EQ(uneven.exit_code, 2);
  EXPECT_NE(uneven.output.find("does not split over --nproc 3"), std::string::npos) << uneven.output;
}

}  // namespace
}  // namespace d3vo

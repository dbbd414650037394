#include "train/distributed.h"

#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#ifdef D3VO_WITH_NCCL
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <sstream>
#include <thread>

#include "common/error.h"
#include "common/logging.h"

namespace d3vo {
namespace {

using Clock = std::chrono::steady_clock;
std::chrono::milliseconds Milliseconds(double seconds) {
  return std::chrono::milliseconds(static_cast<long long>(seconds * 1000.0));
}

std::vector<uint8_t> Bytes(const std::string& s) { return std::vector<uint8_t>(s.begin(), s.end()); }
std::string Text(const std::vector<uint8_t>& b) { return std::string(b.begin(), b.end()); }

// The first line of a library message, without c10's source location and backtrace.
std::string Brief(const std::exception& e) {
  std::string s = e.what();
  const size_t line = s.find('\n');
  if (line != std::string::npos) s = s.substr(0, line);
  const size_t c10 = s.find(" (Triggered internally at");
  if (c10 != std::string::npos) s = s.substr(0, c10);
  return s;
}

bool IsLoopback(const std::string& host) {
  return host == "localhost" || host.rfind("127.", 0) == 0 || host == "::1";
}

bool Contains(const std::string& s, const char* what) { return s.find(what) != std::string::npos; }

}  // namespace

struct DistributedGroup::Impl {
  DistributedRun where;
  double timeout_s = 300;
  std::string backend = "gloo";
  c10::intrusive_ptr<c10d::TCPStore> store;
  c10::intrusive_ptr<c10d::ProcessGroup> group;
  at::Device device{at::kCPU};
  // A thread that counts up "beat/RANK" in the rendezvous every half second (its own connection):
  // a rank whose count stands still is gone or stopped, whatever its training thread is doing.
  c10::intrusive_ptr<c10d::TCPStore> beat_store;
  std::thread beat;
  std::atomic<bool> stop_beat{false};
  mutable bool failed = false;  // A collective failed: the others are gone, nobody to wait for.

  std::string Key(const char* what, int rank) const { return std::string(what) + "/" + std::to_string(rank); }

  c10::intrusive_ptr<c10d::TCPStore> Connect(bool server) const {
    c10d::TCPStoreOptions options;
    options.port = static_cast<uint16_t>(where.master_port);
    options.isServer = server;
    options.waitWorkers = false;
    options.timeout = Milliseconds(timeout_s);
    return c10::make_intrusive<c10d::TCPStore>(where.master_addr, options);
  }

  void StartHeartbeat() {
    beat_store = Connect(false);
    beat = std::thread([this] {
      const std::string key = Key("beat", where.rank);
      while (!stop_beat.load()) {
        try {
          beat_store->add(key, 1);
        } catch (const std::exception&) {
          return;  // The rendezvous is gone (rank 0 ended): nothing to tell.
        }
        for (int i = 0; i < 10 && !stop_beat.load(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
    });
  }

  void StopHeartbeat() {
    stop_beat = true;
    if (beat.joinable()) beat.join();
  }

  // The ranks whose heartbeat count does not move over 2.5 s (gone or stopped).
  std::vector<int> SilentRanks() const {
    std::vector<int64_t> before(static_cast<size_t>(where.world_size));
    for (int r = 0; r < where.world_size; ++r) before[static_cast<size_t>(r)] = store->add(Key("beat", r), 0);
    std::this_thread::sleep_for(std::chrono::milliseconds(2500));
    std::vector<int> silent;
    for (int r = 0; r < where.world_size; ++r) {
      if (r != where.rank && store->add(Key("beat", r), 0) == before[static_cast<size_t>(r)]) silent.push_back(r);
    }
    return silent;
  }

  long StepOf(int rank) const {
    const std::string key = Key("step", rank);
    if (!store->check({key})) return 0;
    return std::stol(Text(store->get(key)));
  }
};

DistributedGroup::DistributedGroup(const DistributedRun& where, double timeout_s, const std::string& device)
    : impl_(std::make_unique<Impl>()) {
  Impl& s = *impl_;
  s.where = where;
  s.timeout_s = timeout_s;
  D3VO_CHECK_AS(ConfigError, where.world_size >= 1 && where.rank >= 0 && where.rank < where.world_size,
                "--rank " << where.rank << " does not fit --world-size " << where.world_size
                          << " (ranks are 0 .. world size - 1)");
  D3VO_CHECK_AS(ConfigError, where.master_port > 0 && where.master_port < 65536,
                "--master-port " << where.master_port << ": expected a TCP port 1-65535");
  const std::string address = where.master_addr + ":" + std::to_string(where.master_port);
  const bool host = where.rank == 0;
  try {
    s.store = s.Connect(host);
  } catch (const std::exception& e) {
    if (host) {
      D3VO_THROW(IoError, "rank 0 cannot host the rendezvous on " << address << " (" << Brief(e)
                                                                  << "): is the port in use? choose another with "
                                                                     "--master-port");
    }
    D3VO_THROW(IoError, "rank " << where.rank << " could not reach the rendezvous at " << address << " within "
                                << timeout_s << " s (" << Brief(e)
                                << "): is rank 0 running there, and are --master-addr and --master-port right?");
  }
  // The join: every rank says it is here; rank 0 waits for all, then the others for rank 0's word.
  s.store->set(s.Key("joined", where.rank), Bytes("1"));
  if (host) {
    const auto deadline = Clock::now() + Milliseconds(timeout_s);
    while (true) {
      std::vector<int> missing;
      for (int r = 1; r < where.world_size; ++r) {
        if (!s.store->check({s.Key("joined", r)})) missing.push_back(r);
      }
      if (missing.empty()) break;
      if (Clock::now() > deadline) {
        std::ostringstream list;
        for (size_t i = 0; i < missing.size(); ++i) list << (i ? ", " : "") << missing[i];
        D3VO_THROW(IoError, "rank" << (missing.size() > 1 ? "s " : " ") << list.str() << " of " << where.world_size
                                   << " did not join the job at " << address << " within " << timeout_s
                                   << " s (train.dist.timeout_s): is each started, with this --master-addr and "
                                      "--master-port?");
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    s.store->set("all_joined", Bytes("1"));
  } else {
    try {
      s.store->wait({"all_joined"}, Milliseconds(timeout_s));
    } catch (const std::exception& e) {
      D3VO_THROW(IoError, "rank " << where.rank << ": the other ranks did not all join the job at " << address
                                  << " within " << timeout_s << " s (" << Brief(e) << ")");
    }
  }
  auto prefixed = c10::make_intrusive<c10d::PrefixStore>("group", s.store);
  if (device == "cuda") {
#ifdef D3VO_WITH_NCCL
    s.backend = "nccl";
    s.device = at::Device(at::kCUDA, static_cast<c10::DeviceIndex>(where.local_rank));
    auto options = c10d::ProcessGroupNCCL::Options::create();
    options->timeout = Milliseconds(timeout_s);
    s.group = c10::make_intrusive<c10d::ProcessGroupNCCL>(prefixed, where.rank, where.world_size, options);
#else
    D3VO_THROW(NotImplementedError, "training on several CUDA ranks needs NCCL, which this build lacks (it is "
                                    "built against a libtorch without CUDA: configure with -DTorch_DIR=<a CUDA "
                                    "libtorch>/share/cmake/Torch)");
#endif
  } else {
    auto options = c10d::ProcessGroupGloo::Options::create(Milliseconds(timeout_s));
    const char* interface = std::getenv("GLOO_SOCKET_IFNAME");
    try {
      if (interface != nullptr && *interface != '\0') {
        options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(interface));
      } else if (IsLoopback(where.master_addr)) {
        options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
      } else {
        options->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
      }
      s.group = c10::make_intrusive<c10d::ProcessGroupGloo>(prefixed, where.rank, where.world_size, options);
    } catch (const Error&) {
      throw;
    } catch (const std::exception& e) {
      D3VO_THROW(IoError, "rank " << where.rank << " could not connect to the other ranks (" << Brief(e)
                                  << "); on several machines, GLOO_SOCKET_IFNAME names the network interface");
    }
  }
  s.StartHeartbeat();
}

DistributedGroup::~DistributedGroup() {
  if (!impl_) return;
  impl_->StopHeartbeat();
  impl_->group.reset();
  if (impl_->where.rank == 0 && impl_->store && !impl_->failed) {
    // The rendezvous lives in rank 0: it stays up until the others have read what they needed.
    const auto deadline = Clock::now() + std::chrono::seconds(10);
    try {
      impl_->store->set("done/0", Bytes("1"));
      while (Clock::now() < deadline) {
        bool all = true;
        for (int r = 1; r < impl_->where.world_size; ++r) all = all && impl_->store->check({impl_->Key("done", r)});
        if (all) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
    } catch (const std::exception&) {
    }
  } else if (impl_->store) {
    try {
      impl_->store->set(impl_->Key("done", impl_->where.rank), Bytes("1"));
    } catch (const std::exception&) {
    }
  }
}

int DistributedGroup::rank() const { return impl_->where.rank; }
int DistributedGroup::size() const { return impl_->where.world_size; }

std::string DistributedGroup::Describe() const {
  return "rank " + std::to_string(rank()) + " of " + std::to_string(size()) + " (" + impl_->backend + ", rendezvous " +
         impl_->where.master_addr + ":" + std::to_string(impl_->where.master_port) + ")";
}

std::string DistributedGroup::ShareFromRankZero(const std::string& key, const std::string& text) {
  if (rank() == 0) {
    impl_->store->set("share/" + key, Bytes(text));
    return text;
  }
  return Text(impl_->store->get("share/" + key));
}

std::string DistributedGroup::Broadcast(const std::string& bytes) {
  at::Tensor length = at::full({1}, static_cast<int64_t>(bytes.size()), at::TensorOptions(at::kLong)).to(impl_->device);
  std::vector<at::Tensor> one{length};
  impl_->group->broadcast(one)->wait();
  const int64_t n = length.cpu().item<int64_t>();
  at::Tensor data = at::empty({std::max<int64_t>(n, 1)}, at::TensorOptions(at::kByte));
  if (rank() == 0) std::copy(bytes.begin(), bytes.end(), data.data_ptr<uint8_t>());
  std::vector<at::Tensor> payload{data.to(impl_->device)};
  impl_->group->broadcast(payload)->wait();
  const at::Tensor received = payload[0].cpu();
  return std::string(reinterpret_cast<const char*>(received.data_ptr<uint8_t>()), static_cast<size_t>(n));
}

void DistributedGroup::AllReduceSum(at::Tensor& tensor) {
  std::vector<at::Tensor> one{tensor};
  impl_->group->allreduce(one)->wait();
}

void DistributedGroup::Heartbeat(long step) {
  impl_->store->set(impl_->Key("step", rank()), Bytes(std::to_string(step)));
}

void DistributedGroup::Leave(const std::string& message) {
  try {
    impl_->store->set(impl_->Key("error", rank()), Bytes(message));
  } catch (const std::exception&) {
  }
  impl_->group.reset();  // The others' next collective ends now (their connections to this rank close).
}

std::string DistributedGroup::DescribeFailure(const std::exception& error, long step) const {
  const Impl& s = *impl_;
  s.failed = true;
  const std::string what = Brief(error);
  const bool timed_out = Contains(what, "imed out") || Contains(what, "imeout");
  try {
    // A rank that stopped with an error of its own said so in the rendezvous ("" when none did).
    const auto own_error = [&]() -> std::string {
      for (int r = 0; r < s.where.world_size; ++r) {
        if (r != s.where.rank && s.store->check({s.Key("error", r)})) {
          return "rank " + std::to_string(r) + " stopped: " + Text(s.store->get(s.Key("error", r)));
        }
      }
      return "";
    };
    // Give it the moment to say so, and again while the heartbeats are watched.
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    if (std::string said = own_error(); !said.empty()) return said;
    const std::vector<int> silent = s.SilentRanks();
    if (std::string said = own_error(); !said.empty()) return said;
    if (!silent.empty()) {
      std::ostringstream out;
      for (size_t i = 0; i < silent.size(); ++i) out << (i ? ", " : "") << silent[i];
      const long at = s.StepOf(silent[0]);
      return std::string(silent.size() > 1 ? "ranks " : "rank ") + out.str() +
             (timed_out ? " stopped responding after step " + std::to_string(at) + " (nothing within " +
                              std::to_string(static_cast<long>(s.timeout_s)) + " s, train.dist.timeout_s)"
                        : " was lost after step " + std::to_string(at) + " (its connection closed: the process ended)");
    }
    // Every heartbeat goes on: a rank hangs inside a step (the one furthest behind).
    int behind = -1;
    long least = step;
    for (int r = 0; r < s.where.world_size; ++r) {
      if (r == s.where.rank) continue;
      const long at = s.StepOf(r);
      if (at < least) least = at, behind = r;
    }
    if (behind >= 0) {
      return "rank " + std::to_string(behind) + " stopped responding after step " + std::to_string(least) +
             " (it is alive but did not reach step " + std::to_string(step + 1) + "'s all-reduce within " +
             std::to_string(static_cast<long>(s.timeout_s)) + " s)";
    }
    return "a rank was lost in step " + std::to_string(step + 1) + " (" + what + ")";
  } catch (const std::exception&) {
    if (s.where.rank != 0) {
      return "rank 0, which hosts the rendezvous, was lost in step " + std::to_string(step + 1) + " (" + what + ")";
    }
    return "the rendezvous failed in step " + std::to_string(step + 1) + " (" + what + ")";
  }
}

// ---------------------------------------------------------------- gradient buckets

struct GradientReducer::State {
  DistributedGroup::Impl* group = nullptr;
  std::vector<at::Tensor> parameters;
  std::vector<int> bucket_of;
  std::vector<int64_t> offset_of;
  std::vector<unsigned> hooks;
  struct Bucket {
    at::Tensor flat;
    int parameters = 0;
    int pending = 0;
    c10::intrusive_ptr<c10d::Work> work;
  };
  std::vector<Bucket> buckets;
  std::vector<bool> reached;  // This pass computed the parameter's gradient.
  bool armed = false;
  size_t next_launch = 0;
  double megabytes = 0;

  at::Tensor Slot(size_t i) {
    const at::Tensor& p = parameters[i];
    return buckets[static_cast<size_t>(bucket_of[i])].flat.narrow(0, offset_of[i], p.numel()).view(p.sizes());
  }

  // Sends every complete bucket whose predecessors have all been sent (the same order on every rank).
  void LaunchReady() {
    while (next_launch < buckets.size() && buckets[next_launch].pending == 0) {
      std::vector<at::Tensor> one{buckets[next_launch].flat};
      buckets[next_launch].work = group->group->allreduce(one);
      ++next_launch;
    }
  }

  void OnGradient(size_t i, const at::Tensor& gradient) {
    if (!armed || reached[i]) return;
    at::NoGradGuard no_grad;
    at::Tensor slot = Slot(i);
    const at::Tensor& accumulated = parameters[i].grad();
    if (accumulated.defined()) {
      at::add_out(slot, gradient, accumulated);
    } else {
      slot.copy_(gradient);
    }
    reached[i] = true;
    --buckets[static_cast<size_t>(bucket_of[i])].pending;
    LaunchReady();
  }
};

GradientReducer::GradientReducer(DistributedGroup& group, std::vector<at::Tensor> parameters, double bucket_mb)
    : state_(std::make_unique<State>()) {
  State& s = *state_;
  s.group = group.impl_.get();
  s.parameters = std::move(parameters);
  const size_t n = s.parameters.size();
  s.bucket_of.assign(n, 0);
  s.offset_of.assign(n, 0);
  s.reached.assign(n, false);
  const int64_t capacity = std::max<int64_t>(1, static_cast<int64_t>(bucket_mb * 1e6 / sizeof(float)));
  std::vector<int64_t> sizes;
  int64_t used = capacity;  // Start a bucket with the first parameter.
  for (size_t k = n; k-- > 0;) {
    const at::Tensor& p = s.parameters[k];
    D3VO_CHECK_AS(InternalError, p.scalar_type() == at::kFloat, "gradient buckets hold float32 parameters only");
    if (used + p.numel() > capacity && used > 0) {
      sizes.push_back(0);
      s.buckets.emplace_back();
      used = 0;
    }
    s.bucket_of[k] = static_cast<int>(s.buckets.size() - 1);
    s.offset_of[k] = used;
    used += p.numel();
    sizes.back() = used;
    ++s.buckets.back().parameters;
  }
  for (size_t b = 0; b < s.buckets.size(); ++b) {
    s.buckets[b].flat = at::zeros({sizes[b]}, s.parameters.front().options().requires_grad(false));
    s.megabytes += static_cast<double>(sizes[b]) * sizeof(float) / 1e6;
  }
  for (size_t i = 0; i < n; ++i) {
    State* raw = &s;
    s.hooks.push_back(s.parameters[i].register_hook([raw, i](const at::Tensor& g) { raw->OnGradient(i, g); }));
  }
}

GradientReducer::~GradientReducer() {
  for (size_t i = 0; i < state_->hooks.size(); ++i) {
    try {
      state_->parameters[i].remove_hook(state_->hooks[i]);
    } catch (const std::exception&) {
    }
  }
}

void GradientReducer::Arm() {
  State& s = *state_;
  s.armed = true;
  s.next_launch = 0;
  std::fill(s.reached.begin(), s.reached.end(), false);
  for (State::Bucket& b : s.buckets) b.pending = b.parameters, b.work.reset();
}

double GradientReducer::Finish(double divisor) {
  State& s = *state_;
  if (!s.armed) Arm();  // No backward pass ran on this rank (its loss was not finite).
  at::NoGradGuard no_grad;
  const auto t0 = Clock::now();
  for (size_t i = 0; i < s.parameters.size(); ++i) {
    if (s.reached[i]) continue;
    at::Tensor slot = s.Slot(i);
    const at::Tensor& g = s.parameters[i].grad();
    if (g.defined()) {
      slot.copy_(g);
    } else {
      slot.zero_();
    }
    --s.buckets[static_cast<size_t>(s.bucket_of[i])].pending;
  }
  s.LaunchReady();
  for (State::Bucket& b : s.buckets) {
    b.work->wait();
    b.flat.div_(divisor);
  }
  for (size_t i = 0; i < s.parameters.size(); ++i) {
    at::Tensor& p = s.parameters[i];
    // A parameter no pass reached keeps no gradient (as in one process: Adam leaves it be); one
    // reached on this rank is reached on every rank (the same networks and terms).
    if (!s.reached[i] && !p.grad().defined()) continue;
    if (!p.grad().defined()) p.mutable_grad() = at::zeros_like(p);
    p.mutable_grad().copy_(s.Slot(i));
  }
  s.armed = false;
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

int GradientReducer::buckets() const { return static_cast<int>(state_->buckets.size()); }
double GradientReducer::megabytes() const { return state_->megabytes; }

}  // namespace d3vo

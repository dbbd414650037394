// Data-parallel training with libtorch's own distributed engine, c10d: the rendezvous (a TCP store
// that rank 0 hosts), the process group (Gloo on CPU; NCCL with a CUDA libtorch, D3VO_WITH_NCCL),
// the gradient all-reduce in buckets overlapped with the backward pass, and the failure reports that
// name the rank that was lost. The trainer (train/trainer.cc) is the only user.
#pragma once

#include <ATen/ATen.h>

#include <memory>
#include <string>
#include <vector>

#include "train/trainer.h"

namespace d3vo {

// One rank's membership of a job. Every call but Heartbeat and the failure reports is collective:
// each rank makes the same calls in the same order.
class DistributedGroup {
 public:
  // Joins the job within `timeout_s`: rank 0 hosts the rendezvous on master_port and waits for the
  // other ranks; they connect to it (retrying while it is not up yet). Then the process group:
  // Gloo, its sockets on the loopback device when master_addr is a loopback address, on
  // GLOO_SOCKET_IFNAME when that is set, else on this host's own address; NCCL for `device` "cuda".
  // Throws IoError naming the ranks that did not join, or the address a rank could not reach.
  DistributedGroup(const DistributedRun& where, double timeout_s, const std::string& device);
  ~DistributedGroup();
  DistributedGroup(const DistributedGroup&) = delete;
  DistributedGroup& operator=(const DistributedGroup&) = delete;

  int rank() const;
  int size() const;
  std::string Describe() const;  // "rank 1 of 2 (gloo, rendezvous 127.0.0.1:29500)"

  // Rank 0's `text` on every rank (through the rendezvous; not a collective of the group).
  std::string ShareFromRankZero(const std::string& key, const std::string& text);
  // Rank 0's `bytes` on every rank (a broadcast of the group).
  std::string Broadcast(const std::string& bytes);
  // Sums `tensor` (on this rank's device) over the ranks, in place, and waits.
  void AllReduceSum(at::Tensor& tensor);

  // This rank has completed `step` (for the failure report of another rank: who fell behind).
  void Heartbeat(long step);
  // The job failed on this rank with `message`: said to the others through the rendezvous (best
  // effort), then this rank's connections close so that the others stop at once instead of timing out.
  void Leave(const std::string& message);
  // What a failed collective on this rank means, for an error message: "rank 1 stopped: <its
  // error>", "rank 1 was lost after step 12 (its connection closed)", "rank 1 stopped responding
  // after step 12 (nothing within 300 s)", or "rank 0, which hosts the rendezvous, was lost".
  std::string DescribeFailure(const std::exception& error, long step) const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
  friend class GradientReducer;
};

// Averages the gradients of `parameters` over the ranks after each backward pass, in flattened
// buckets of about bucket_mb (the parameters in reverse order, roughly the order in which the
// backward pass computes their gradients). A bucket is sent, asynchronously, as soon as its last
// gradient is in, and the buckets in order, so that every rank issues the same collectives in the
// same order; parameters the pass did not reach count as zero gradients.
class GradientReducer {
 public:
  GradientReducer(DistributedGroup& group, std::vector<at::Tensor> parameters, double bucket_mb);
  ~GradientReducer();
  GradientReducer(const GradientReducer&) = delete;
  GradientReducer& operator=(const GradientReducer&) = delete;

  // Before the backward pass that completes this rank's gradients of the step (the last micro-batch):
  // its gradients are collected (added to those accumulated so far) as they come.
  void Arm();
  // After it (or instead of it, when this rank's loss was not finite): sends the buckets the pass did
  // not complete, waits for all, and leaves each gradient the sum over the ranks divided by `divisor`.
  // Returns the milliseconds spent waiting here (the part of the all-reduce not hidden by the pass).
  double Finish(double divisor);

  int buckets() const;
  double megabytes() const;  // All the gradients of one step.

 private:
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace d3vo

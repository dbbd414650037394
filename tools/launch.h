// `d3vo train --nproc N`: N worker processes of this same command line on this machine, one
// rendezvous on a free loopback port, each told its rank (--rank R --world-size N --master-addr
// 127.0.0.1 --master-port P). The launcher watches them: Ctrl-C / SIGTERM go to every worker once
// (they stop together, rank 0 writes the checkpoint), and a worker that fails ends the job.
#pragma once

#include <string>
#include <vector>

namespace d3vo {

struct LaunchOptions {
  int processes = 2;
  // Threads per worker ("--threads T" is added when the command line has no --threads): 0 gives
  // each worker an equal share of this machine's cores.
  int threads = 0;
  bool threads_given = false;
  // After a worker fails, the others get this long to stop on their own (they notice the lost rank
  // at once, or at train.dist.timeout_s when it hangs) before they are killed.
  double grace_s = 300;
};

// The worker command line: this process's own (/proc/self/cmdline) without --nproc, with the rank
// flags added. Exposed for tests.
std::vector<std::string> WorkerCommandLine(const std::vector<std::string>& own, int rank, int world_size,
                                           int port, int threads);

// Runs the workers and returns the job's exit code: 0 when all succeed; else rank 0's own code when
// it failed, or the code of the first worker that failed (128 + N for one killed by signal N), after
// a line naming that worker and how it ended.
int LaunchLocalRanks(const LaunchOptions& options);

}  // namespace d3vo

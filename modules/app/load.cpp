// lagrain.app, `bench --load`: is a run fair under load? One static state of a sheared membrane
// timed quiet and beside two CPU-bound processes that the benchmark starts and stops itself,
// interleaved (quiet, loaded, quiet, ...) so that the machine's own load drifts into both alike.
module;
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>
module lagrain.app;
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.linalg;

namespace lagrain::app {

namespace {

// Two busy loops, one process each (as two other jobs on the machine would be).
struct BusyLoops {
  std::vector<pid_t> pids;
  explicit BusyLoops(int count) {
    for (int k = 0; k < count; ++k) {
      const pid_t pid = fork();
      if (pid == 0) {
        for (volatile unsigned long spin = 0;; spin = spin + 1) {
        }
      }
      if (pid > 0) pids.push_back(pid);
    }
  }
  ~BusyLoops() {
    for (pid_t pid : pids) kill(pid, SIGKILL);
    for (pid_t pid : pids) waitpid(pid, nullptr, 0);
  }
  BusyLoops(const BusyLoops&) = delete;
  BusyLoops& operator=(const BusyLoops&) = delete;
};

// One static state as `lagrain run` computes it: the model built and one Riks step to lambda = 0.5.
double static_state(int side) {
  const auto t0 = std::chrono::steady_clock::now();
  const auto model = assembly::build_model(sheared(side));
  scene::PathOptions p;
  p.lambda_end = 0.5;
  p.step = 0.5;
  p.max_steps = 1;
  const auto summary = continuation::trace(model, p, nullptr);
  if (!summary.ok()) std::fprintf(stderr, "lagrain: bench --load: %s\n", summary.message.c_str());
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

int bench_load(const BenchOptions& o, const linalg::Threads& threads) {
  const std::vector<int> sides = o.sides.empty() ? std::vector<int>{100, 316} : o.sides;
  const int repeats = std::max(o.repeats, 1);
  double load[3] = {NAN, NAN, NAN};
  getloadavg(load, 3);
  std::printf("One static state (sheared square membrane, lambda 0.5 in one Riks step), quiet and beside two busy\n"
              "loops, interleaved, median of %d; %d threads (%d cores available); load average %.2f at the start\n",
              repeats, threads.used, threads.available, load[0]);
  std::printf("%9s %10s %10s %14s\n", "grains", "quiet s", "loaded s", "loaded / quiet");
  for (int side : sides) {
    static_state(side);  // warm-up: page faults and the runtimes' threads, as every later run finds them
    std::vector<double> quiet, loaded;
    for (int r = 0; r < repeats; ++r) {
      quiet.push_back(static_state(side));
      const BusyLoops busy(2);
      loaded.push_back(static_state(side));
    }
    const double q = median(quiet), l = median(loaded);
    std::printf("%9d %10.3f %10.3f %14.2f\n", side * side, q, l, l / q);
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace lagrain::app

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
#include <string>
#include <utility>
#include <vector>
module lagrain.app;
import lagrain.io;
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

// The reference: a single-threaded loop of plain arithmetic, timed the same way. Its loaded / quiet
// ratio is the fair share the scheduler gives one thread beside the busy loops at that moment.
double serial_loop() {
  const auto t0 = std::chrono::steady_clock::now();
  volatile double x = 1;
  for (long k = 0; k < 200000000; ++k) x = x * 0.9999999 + 1e-7;
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Median quiet and loaded seconds of `work`, interleaved.
std::pair<double, double> quiet_and_loaded(int repeats, const auto& work) {
  work();  // warm-up: page faults and the runtimes' threads, as every later run finds them
  std::vector<double> quiet, loaded;
  for (int r = 0; r < repeats; ++r) {
    quiet.push_back(work());
    const BusyLoops busy(2);
    loaded.push_back(work());
  }
  return {io::median(quiet), io::median(loaded)};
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
  std::printf("%-24s %10s %10s %14s\n", "", "quiet s", "loaded s", "loaded / quiet");
  const auto line = [](const std::string& what, std::pair<double, double> t) {
    std::printf("%-24s %10.3f %10.3f %14.2f\n", what.c_str(), t.first, t.second, t.second / t.first);
    std::fflush(stdout);
  };
  line("single-thread loop", quiet_and_loaded(repeats, serial_loop));
  for (int side : sides)
    line(std::to_string(side * side) + " grains", quiet_and_loaded(repeats, [side] { return static_state(side); }));
  std::printf("(the loop's ratio is the fair share of one thread beside the busy loops on this machine now)\n");
  return 0;
}

}  // namespace lagrain::app

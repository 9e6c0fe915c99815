// lagrain.app, `bench --load`: is a run fair under load? One static state of a sheared membrane
// (load control, one step to lambda 0.5, tolerance 1e-9, no frames), `lagrain run` as a whole process,
// timed quiet and beside two CPU-bound processes (`python3 -c "while True: pass"`, started a second
// before), interleaved (quiet, loaded, quiet, ...) so that the machine's own load drifts into both alike.
module;
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.io;
import lagrain.linalg;

namespace fs = std::filesystem;

namespace lagrain::app {

namespace {

// Two busy loops, one process each (as two other jobs on the machine would be): Python's, as the
// issue measured them; a loop of our own where python3 cannot start.
struct BusyLoops {
  std::vector<pid_t> pids;
  explicit BusyLoops(int count) {
    const pid_t parent = getpid();
    for (int k = 0; k < count; ++k) {
      const pid_t pid = fork();
      if (pid == 0) {
        if (prctl(PR_SET_PDEATHSIG, SIGKILL) != 0 || getppid() != parent) _exit(127);
        execlp("python3", "python3", "-c", "while True: pass", static_cast<char*>(nullptr));
        for (volatile unsigned long spin = 0;; spin = spin + 1) {
        }
      }
      if (pid > 0) pids.push_back(pid);
    }
    std::this_thread::sleep_for(std::chrono::seconds(1));  // running before the timed run starts
  }
  ~BusyLoops() {
    for (pid_t pid : pids) kill(pid, SIGKILL);
    for (pid_t pid : pids) waitpid(pid, nullptr, 0);
  }
  BusyLoops(const BusyLoops&) = delete;
  BusyLoops& operator=(const BusyLoops&) = delete;
};

}  // namespace

int bench_load(const BenchOptions& o, const linalg::Threads& threads) {
  const std::vector<int> sides = o.sides.empty() ? std::vector<int>{100, 316} : o.sides;
  const int repeats = std::max(o.repeats, 1), rounds = std::max(o.rounds, 1);
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  char name[] = "/tmp/lagrain-load-XXXXXX";
  if (ec || !mkdtemp(name)) {
    std::fprintf(stderr, "lagrain: bench --load: cannot find this program or make a folder under /tmp\n");
    return 1;
  }
  const fs::path dir = name;
  double load[3] = {NAN, NAN, NAN};
  getloadavg(load, 3);
  std::printf("One static state (square membrane sheared, load control, one step to lambda 0.5, tolerance 1e-9, no\n"
              "frames), `lagrain run` as a whole process, quiet and beside two `python3 -c \"while True: pass\"`\n"
              "started a second before; interleaved, median of %d each per round; threads as a run chooses them\n"
              "(%d cores available); load average %.2f at the start\n",
              repeats, threads.available, load[0]);
  std::printf("%-14s %6s %10s %10s %14s\n", "", "round", "quiet s", "loaded s", "loaded / quiet");
  int status = 0;
  for (int side : sides) {
    const fs::path scene = dir / fmt::format("static-{}.toml", side), out = dir / fmt::format("run-{}", side);
    // The shear of `bench` (sheared()): the top row moved by 0.1 side per unit lambda.
    std::ofstream(scene) << shear_scene(fmt::format("bench --load: {0} x {0}", side), side, side, 0.1 * side,
                                        "method = \"newton\"\nlambda_end = 0.5\nstep = 0.5\nmax_steps = 1\ntolerance = 1e-9\n");
    const auto once = [&] {
      const auto r = run_process({self.string(), "run", scene.string(), "--out", out.string(), "--no-frames"},
                                 dir / "log.txt", 0);
      if (r.status != 0) status = 1;
      return r.seconds;
    };
    once();  // warm-up: the page cache and the libraries, as every later run finds them
    double worst = 0;
    for (int r = 1; r <= rounds; ++r) {
      std::vector<double> quiet, loaded;
      for (int k = 0; k < repeats; ++k) {
        quiet.push_back(once());
        const BusyLoops busy(2);
        loaded.push_back(once());
      }
      const double q = io::median(quiet), l = io::median(loaded);
      worst = std::max(worst, l / q);
      std::printf("%-14s %6d %10.3f %10.3f %14.2f\n", fmt::format("{} grains", side * side).c_str(), r, q, l, l / q);
      std::fflush(stdout);
    }
    std::printf("%-14s %6s %10s %10s %14.2f  (the worst round)\n", "", "", "", "", worst);
  }
  if (status != 0) std::fprintf(stderr, "lagrain: bench --load: a run failed (its log: %s)\n", (dir / "log.txt").c_str());
  else fs::remove_all(dir, ec);
  return status;
}

}  // namespace lagrain::app

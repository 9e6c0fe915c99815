// Threads: one OpenMP runtime in the process, the thread count, and an assembly whose bits do not
// depend on how many threads run it or how the pairs are handed out to them.
#include <catch2/catch.hpp>

#include <dlfcn.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>
#include <chrono>
#include <thread>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.testing;

using namespace lagrain;

namespace {

// The file that defines `symbol` for a lookup from the executable (the first in load order).
std::string provider(const char* symbol) {
  void* address = dlsym(RTLD_DEFAULT, symbol);
  Dl_info info{};
  return address && dladdr(address, &info) && info.dli_fname ? info.dli_fname : "";
}

struct Assembled {
  std::vector<double> residual, dr_dlambda, matrix, reactions;
  double energy = 0;
  bool operator==(const Assembled&) const = default;
};

Assembled assemble(const assembly::Model& model, const assembly::AssemblerOptions& options, double lambda) {
  assembly::Assembler as(model, options);
  std::vector<double> u(model.dofs(), 0.0);
  // A deformed state off the reference: every free unknown moved by a different amount.
  for (int f = 0; f < model.free(); ++f) u[model.free_dofs[f]] = 1e-3 * ((f * 7919) % 101 - 50);
  assembly::apply_prescribed(model, lambda, u);
  assembly::Evaluation ev;
  as.evaluate(u, lambda, true, ev);
  return {ev.residual, ev.dr_dlambda, as.matrix().values, ev.reactions, ev.energy()};
}

}  // namespace

TEST_CASE("OneOpenMPRuntimeServesOurLoopsAndCholmods") {
  // CHOLMOD's GOMP_* calls bind to the first definition in load order: it must be the runtime our
  // own loops (__kmpc_*) use, so that one set of threads, with one wait policy, serves both.
  const std::string ours = provider("__kmpc_fork_call");
  REQUIRE_FALSE(ours.empty());
  CHECK(provider("GOMP_parallel") == ours);
  CHECK(provider("omp_get_thread_num") == ours);
  CHECK(provider("omp_get_num_threads") == ours);
}

TEST_CASE("WaitingThreadsSleep") {
  // Set by the program before the runtime starts (unless the user set it: then theirs).
  const char* policy = std::getenv("OMP_WAIT_POLICY");
  REQUIRE(policy != nullptr);
  if (std::string(policy) != "passive") WARN("OMP_WAIT_POLICY was set by the user: " << policy);
  else CHECK(std::string(policy) == "passive");
  const char* limit = std::getenv("OMP_THREAD_LIMIT");
  REQUIRE(limit != nullptr);
}

TEST_CASE("ThreadCountFollowsTheCoresAvailable") {
  const int cores = linalg::available_cores();
  REQUIRE(cores >= 1);
  const auto automatic = linalg::use_threads(0);
  if (!std::getenv("OMP_NUM_THREADS")) {
    CHECK(automatic.given == 0);
    CHECK(automatic.used == cores);
  }
  const auto one = linalg::use_threads(1);
  CHECK(one.given == 1);
  CHECK(one.used == 1);
  const auto many = linalg::use_threads(cores + 3);  // more than the cores: only waiting
  CHECK(many.given == cores + 3);
  CHECK(many.used == cores);
  CHECK(linalg::threads().used == cores);
  linalg::use_threads(0);
}

TEST_CASE("ALargePhaseRunsOnTheCoresNoOtherTaskHolds") {
  // Beside as many busy processes as online cores, a factorisation or a parallel assembly starts on one
  // thread (a team larger than the free cores waits at every join for a descheduled thread); a count
  // given is kept whatever the load.
  if (std::getenv("OMP_NUM_THREADS")) {
    WARN("OMP_NUM_THREADS is set: the count is given, nothing follows the load");
    return;
  }
  const int cores = linalg::available_cores();
  linalg::use_threads(0);
  const int quiet = linalg::phase_threads();
  CHECK(quiet >= 1);
  CHECK(quiet <= cores);
  // As many as the machine has online cores: the runnable tasks counted are the machine's.
  const int online = static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN));
  std::vector<pid_t> busy;
  for (int k = 0; k < online; ++k)
    if (const pid_t pid = fork(); pid == 0) {
      for (volatile unsigned long spin = 0;; spin = spin + 1) {
      }
    } else if (pid > 0) {
      busy.push_back(pid);
    }
  REQUIRE(static_cast<int>(busy.size()) == online);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  const int loaded = linalg::phase_threads();
  linalg::use_threads(cores);
  const int given = linalg::phase_threads();
  for (pid_t pid : busy) kill(pid, SIGKILL);
  for (pid_t pid : busy) waitpid(pid, nullptr, 0);
  CHECK(loaded == 1);
  CHECK(given == cores);
  linalg::use_threads(0);
}

TEST_CASE("AssemblyIsBitwiseIndependentOfThreadsAndSchedule") {
  // A heterogeneous hexagonal membrane, sheared and squeezed, assembled in parallel (no size
  // threshold) with 1 and 2 threads and several chunk sizes: every entry must be the same double.
  auto sc = testing::lattice(40, 30, scene::Lattice::hexagonal);
  sc.interactions.scatter.a = sc.interactions.scatter.b = sc.interactions.scatter.c = true;
  sc.interactions.scatter.amplitude = 0.4;
  sc.interactions.scatter.seed = 3;
  sc.constraints.push_back(testing::constrain(scene::SelectKind::bottom, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(scene::SelectKind::top, {}, 2.0, -0.5, 0.3));
  const auto model = assembly::build_model(sc);
  REQUIRE(model.pairs.size() > 3000);
  linalg::use_threads(1);
  const Assembled serial = assemble(model, {.parallel_min_pairs = 1 << 30}, 0.7);
  REQUIRE(serial.residual.size() == static_cast<std::size_t>(model.free()));
  if (linalg::available_cores() < 2) WARN("one core available: the 2-thread runs below run on one");
  for (int threads : {1, 2})
    for (int chunk : {1, 7, 256}) {
      linalg::use_threads(threads);
      INFO("threads " << threads << ", chunk " << chunk);
      CHECK(assemble(model, {.parallel_min_pairs = 0, .chunk = chunk}, 0.7) == serial);
    }
  linalg::use_threads(0);
}

TEST_CASE("AThreadedBlasLeavesNoThreadBehindAFactorisation") {
  // OpenBLAS's pool spins in sched_yield for 0.1 s after each call; stopped after each
  // factorisation (linalg::blas_rest), it takes no core from the charts or the writer after it.
  if (!dlsym(RTLD_DEFAULT, "blas_thread_shutdown_")) {
    WARN("the BLAS is not OpenBLAS (no thread pool): nothing to check");
    return;
  }
  const auto tasks = [] {
    int n = 0;
    for ([[maybe_unused]] const auto& e : std::filesystem::directory_iterator("/proc/self/task")) ++n;
    return n;
  };
  // 10^4 grains: supernodes large enough for OpenBLAS to share their updates between 2 threads.
  auto sc = testing::lattice(100, 100);
  sc.constraints.push_back(testing::constrain(scene::SelectKind::bottom, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(scene::SelectKind::top, {}, 1.0, 0.0, 0.0));
  const auto model = assembly::build_model(sc);
  linalg::use_threads(2);
  const int before = tasks();  // the pool OpenBLAS started as it loaded is stopped by use_threads
  assembly::Assembler as(model);
  std::vector<double> u(model.dofs(), 0.0);
  assembly::apply_prescribed(model, 0.3, u);
  assembly::Evaluation ev;
  as.evaluate(u, 0.3, true, ev);
  linalg::SparseSolver solver({linalg::Backend::supernodal});
  for (int k = 0; k < 2; ++k) {  // the second starts the pool again (OpenBLAS's count is reset to 2)
    REQUIRE(solver.factorize(as.matrix()) == linalg::FactorStatus::positive_definite);
    CHECK(tasks() == before);
    std::vector<double> x;
    REQUIRE(solver.solve(ev.residual, x) == linalg::SolveStatus::ok);
    CHECK(tasks() == before);
  }
  linalg::use_threads(0);
}

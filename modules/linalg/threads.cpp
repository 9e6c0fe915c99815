// lagrain.linalg, threads: every parallel part of the process (the assembly's OpenMP loops,
// CHOLMOD's, a threaded BLAS) runs with one thread count, the cores this process may use, trimmed at
// the start of each large phase to the cores no other task is running on; its threads sleep while
// they wait, so a busy machine slows a run by its fair share (docs/performance.md, Threads).
module;
#include <dlfcn.h>
#include <omp.h>
#include <sched.h>
#include <unistd.h>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
module lagrain.linalg;

namespace lagrain::linalg {

namespace {

// Runs before main, before LLVM's libomp reads its environment (at its first call): threads that
// wait sleep at once instead of spinning through their time slice. (An initialiser of the
// executable runs after the C library's, which would drop an environment set earlier; GNU libgomp,
// loaded for CHOLMOD, has read its own by then but runs nothing: CHOLMOD's GOMP_* calls bind to
// libomp, the process's one OpenMP runtime.) A value the user has set is kept.
[[gnu::constructor]] void passive_wait() {
  setenv("OMP_WAIT_POLICY", "passive", 0);  // libomp: blocktime 0, threads sleep at every barrier
  // CHOLMOD's loops ask for 4 threads whatever omp_set_num_threads says: no team outgrows the cores
  // (silently: use_threads turns dyn-var on, and its mode only trims a team to the cores).
  char cores[16];
  std::snprintf(cores, sizeof cores, "%d", available_cores());
  setenv("OMP_THREAD_LIMIT", cores, 0);
  setenv("KMP_DYNAMIC_MODE", "thread_limit", 0);
}

Threads current;  // what use_threads last set (all zero before)

// A positive integer, or 0.
int positive(const char* text) {
  if (!text) return 0;
  char* end = nullptr;
  const long v = std::strtol(text, &end, 10);
  return end != text && *end == '\0' && v > 0 && v < 1 << 20 ? static_cast<int>(v) : 0;
}

// The cgroup v2 CPU quota (a container's --cpus), rounded up; 0 when there is none.
int cgroup_cores() {
  std::FILE* f = std::fopen("/sys/fs/cgroup/cpu.max", "r");
  if (!f) return 0;
  char quota[32] = {};
  double period = 0;
  const int got = std::fscanf(f, "%31s %lf", quota, &period);
  std::fclose(f);
  const double q = std::atof(quota);
  return got == 2 && q > 0 && period > 0 ? std::max(1, static_cast<int>(std::ceil(q / period))) : 0;
}

// Tasks runnable on this machine now besides the caller (/proc/loadavg's "running/total", which counts
// the caller too, as GNU libgomp's dynamic mode reads it); -1 when it cannot be read.
int others_running() {
  std::FILE* f = std::fopen("/proc/loadavg", "r");
  if (!f) return -1;
  int running = 0, total = 0;
  const int got = std::fscanf(f, "%*f %*f %*f %d/%d", &running, &total);
  std::fclose(f);
  return got == 2 && running >= 1 ? running - 1 : -1;
}

}  // namespace

int phase_threads() {
  if (current.used <= 1 || current.given > 0) return std::max(current.used, 1);
  // The count is the machine's, so are the cores it is held against: within our affinity and quota
  // (`used`), as many as the machine's online cores leave free.
  const int busy = others_running(), online = static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN));
  return busy < 0 || online < 1 ? current.used : std::clamp(online - busy, 1, current.used);
}

int available_cores() {
  cpu_set_t set;
  CPU_ZERO(&set);
  int cores = sched_getaffinity(0, sizeof set, &set) == 0 ? CPU_COUNT(&set) : static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN));
  if (const int quota = cgroup_cores(); quota > 0) cores = std::min(cores, quota);
  return std::max(cores, 1);
}

Threads use_threads(int given) {
  Threads t;
  t.given = given > 0 ? given : positive(std::getenv("OMP_NUM_THREADS"));
  t.available = available_cores();
  t.used = t.given > 0 ? std::min(t.given, t.available) : t.available;  // more threads than cores only wait
  omp_set_dynamic(1);  // a team asked larger than the thread limit is trimmed without a warning
  omp_set_num_threads(t.used);
  omp_set_max_active_levels(t.used > 1 ? 1 : 0);  // one thread: CHOLMOD's loops too (their num_threads(4) aside)
  // A threaded OpenBLAS keeps a pool of its own: the same count (absent from the process: nothing).
  blas_threads(t.used);
  blas_rest();  // the pool OpenBLAS started as it loaded: it starts again at the first factorisation
  current = t;
  return t;
}

void blas_threads(int n) {
  static const auto set = reinterpret_cast<void (*)(int)>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"));
  static int count = 0;  // the last set: OpenBLAS's setter starts a stopped pool again (see blas_rest)
  if (set && n != count) set(n);
  count = n;
}

void blas_rest() {
  static const auto shutdown = reinterpret_cast<int (*)()>(dlsym(RTLD_DEFAULT, "blas_thread_shutdown_"));
  if (shutdown) shutdown();
}

Threads threads() { return current.used > 0 ? current : Threads{0, available_cores(), omp_get_max_threads()}; }

}  // namespace lagrain::linalg

// lagrain.linalg, MPI: started only when a launcher gave more than one rank or MUMPS is asked for
// (a singleton MPI_Init costs start-up time); rank 0 sends the serving ranks commands, which wait
// for them asleep, so an idle rank does not take a core from rank 0's assembly.
module;
#include <dlfcn.h>
#define OMPI_SKIP_MPICXX 1  // the C interface only
#include <mpi.h>
#include <time.h>
#include <mutex>
#include <cstdint>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <vector>
module lagrain.linalg;
import :mumps;

namespace lagrain::linalg {

void* mpi_symbol(const char* name) {
  static std::once_flag once;
  static std::string failed;
  std::call_once(once, [] {
    // MPI first and global: MUMPS and Open MPI's own components resolve against it.
    for (const char* library : {LAGRAIN_MPI_LIBRARY, LAGRAIN_MUMPS_LIBRARY})
      if (!dlopen(library, RTLD_NOW | RTLD_GLOBAL)) {
        const char* why = dlerror();
        failed = std::string("cannot load ") + library + ": " + (why ? why : "unknown error");
        return;
      }
  });
  if (!failed.empty()) throw std::runtime_error(failed);
  void* p = dlsym(RTLD_DEFAULT, name);
  if (!p) throw std::runtime_error(std::string("MPI or MUMPS lacks ") + name);
  return p;
}

namespace {

// MPI's entry points and predefined handles, from the libraries mpi_symbol loads.
template <class F>
F* entry(const char* name) {
  return reinterpret_cast<F*>(mpi_symbol(name));
}
struct Api {
  decltype(&MPI_Initialized) initialized = entry<decltype(MPI_Initialized)>("MPI_Initialized");
  decltype(&MPI_Init_thread) init_thread = entry<decltype(MPI_Init_thread)>("MPI_Init_thread");
  decltype(&MPI_Finalized) finalized = entry<decltype(MPI_Finalized)>("MPI_Finalized");
  decltype(&MPI_Finalize) finalize = entry<decltype(MPI_Finalize)>("MPI_Finalize");
  decltype(&MPI_Comm_dup) comm_dup = entry<decltype(MPI_Comm_dup)>("MPI_Comm_dup");
  decltype(&MPI_Comm_rank) comm_rank = entry<decltype(MPI_Comm_rank)>("MPI_Comm_rank");
  decltype(&MPI_Comm_size) comm_size = entry<decltype(MPI_Comm_size)>("MPI_Comm_size");
  decltype(&MPI_Comm_free) comm_free = entry<decltype(MPI_Comm_free)>("MPI_Comm_free");
  decltype(&MPI_Comm_c2f) comm_c2f = entry<decltype(MPI_Comm_c2f)>("MPI_Comm_c2f");
  decltype(&MPI_Ibcast) ibcast = entry<decltype(MPI_Ibcast)>("MPI_Ibcast");
  decltype(&MPI_Test) test = entry<decltype(MPI_Test)>("MPI_Test");
  decltype(&MPI_Gather) gather = entry<decltype(MPI_Gather)>("MPI_Gather");
  decltype(&MPI_Bcast) bcast = entry<decltype(MPI_Bcast)>("MPI_Bcast");
#ifdef OPEN_MPI  // Open MPI's predefined handles are the addresses of its objects
  MPI_Comm comm_world = static_cast<MPI_Comm>(mpi_symbol("ompi_mpi_comm_world"));
  MPI_Comm comm_self = static_cast<MPI_Comm>(mpi_symbol("ompi_mpi_comm_self"));
  MPI_Datatype type_int = static_cast<MPI_Datatype>(mpi_symbol("ompi_mpi_int"));
  MPI_Datatype type_double = static_cast<MPI_Datatype>(mpi_symbol("ompi_mpi_double"));
  MPI_Datatype type_ull = static_cast<MPI_Datatype>(mpi_symbol("ompi_mpi_unsigned_long_long"));
#else  // MPICH's are integer constants
  MPI_Comm comm_world = MPI_COMM_WORLD, comm_self = MPI_COMM_SELF;
  MPI_Datatype type_int = MPI_INT, type_double = MPI_DOUBLE, type_ull = MPI_UNSIGNED_LONG_LONG;
#endif
};
const Api& mpi() {
  static const Api api;
  return api;
}

MPI_Comm world{};  // a duplicate of mpi().comm_world: commands never meet MUMPS's messages
Ranks current;
bool released = false;

void finish_mpi() {
  int finalized = 0;
  mpi().finalized(&finalized);
  if (finalized) return;
  if (current.rank == 0) release(0);
  mpi().comm_free(&world);
  mpi().finalize();
}

// Every command is a non-blocking broadcast (a blocking one would not match the servers' MPI_Ibcast).
void broadcast(Command& c, bool sleep_while_waiting) {
  int words[3] = {static_cast<int>(c.op), c.instance, c.value};
  MPI_Request request;
  mpi().ibcast(words, 3, mpi().type_int, 0, world, &request);
  int done = 0;
  mpi().test(&request, &done, MPI_STATUS_IGNORE);
  const timespec nap{0, 200000};  // 0.2 ms: far below a factorisation, and no spinning core
  while (!done) {
    if (sleep_while_waiting) nanosleep(&nap, nullptr);
    mpi().test(&request, &done, MPI_STATUS_IGNORE);
  }
  c = {static_cast<Op>(words[0]), words[1], words[2]};
}

}  // namespace

bool mumps_built() { return true; }

Ranks start_mpi() {
  int initialized = 0;
  mpi().initialized(&initialized);
  if (initialized) return current;
  int provided = 0;
  if (mpi().init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided) != MPI_SUCCESS)
    throw std::runtime_error("MPI_Init failed");
  mpi().comm_dup(mpi().comm_world, &world);
  mpi().comm_rank(world, &current.rank);
  mpi().comm_size(world, &current.size);
  std::atexit(finish_mpi);
  return current;
}

Ranks ranks() { return current; }

int world_handle() { return static_cast<int>(mpi().comm_c2f(world)); }
int self_handle() { return static_cast<int>(mpi().comm_c2f(mpi().comm_self)); }

bool same_everywhere(unsigned long long value, int* first_other) {
  if (current.size <= 1) return true;
  std::vector<unsigned long long> all(current.rank == 0 ? current.size : 0);
  mpi().gather(&value, 1, mpi().type_ull, all.data(), 1, mpi().type_ull, 0, world);
  int other = 0;
  for (int r = 1; r < static_cast<int>(all.size()) && other == 0; ++r)
    if (all[r] != all[0]) other = r;
  mpi().bcast(&other, 1, mpi().type_int, 0, world);
  if (first_other) *first_other = other;
  return other == 0;
}

void send(const Command& c) {
  if (current.size <= 1 || current.rank != 0) return;
  Command copy = c;
  broadcast(copy, false);
}

void release(int status) {
  if (current.size <= 1 || current.rank != 0 || released) return;
  released = true;
  send({Op::release, 0, status});
}

int serve() {
  if (current.rank == 0) return 0;
  for (;;) {
    Command c;
    broadcast(c, true);
    if (c.op == Op::release) return c.value;
    if (c.op == Op::peak) {
      peak_mib(c.value != 0);
      continue;
    }
    serve_mumps(c);
  }
}

std::vector<double> peak_mib(bool reset) {
  if (current.rank == 0) send({Op::peak, 0, reset ? 1 : 0});
  double own = own_peak_mib(reset);
  std::vector<double> all(current.rank == 0 ? current.size : 0);
  if (current.size <= 1) return {own};
  mpi().gather(&own, 1, mpi().type_double, all.data(), 1, mpi().type_double, 0, world);
  return all;
}

}  // namespace lagrain::linalg

// lagrain.linalg, MPI: started only when a launcher gave more than one rank or MUMPS is asked for
// (a singleton MPI_Init costs start-up time); rank 0 sends the serving ranks commands, which wait
// for them asleep, so an idle rank does not take a core from rank 0's assembly.
module;
#include <mpi.h>
#include <time.h>
#include <cstdint>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <vector>
module lagrain.linalg;
import :mumps;

namespace lagrain::linalg {

namespace {

MPI_Comm world = MPI_COMM_NULL;  // a duplicate of MPI_COMM_WORLD: commands never meet MUMPS's messages
Ranks current;
bool released = false;

void finish_mpi() {
  int finalized = 0;
  MPI_Finalized(&finalized);
  if (finalized) return;
  if (current.rank == 0) release(0);
  MPI_Comm_free(&world);
  MPI_Finalize();
}

// Every command is a non-blocking broadcast (a blocking one would not match the servers' MPI_Ibcast).
void broadcast(Command& c, bool sleep_while_waiting) {
  int words[3] = {static_cast<int>(c.op), c.instance, c.value};
  MPI_Request request;
  MPI_Ibcast(words, 3, MPI_INT, 0, world, &request);
  int done = 0;
  MPI_Test(&request, &done, MPI_STATUS_IGNORE);
  const timespec nap{0, 200000};  // 0.2 ms: far below a factorisation, and no spinning core
  while (!done) {
    if (sleep_while_waiting) nanosleep(&nap, nullptr);
    MPI_Test(&request, &done, MPI_STATUS_IGNORE);
  }
  c = {static_cast<Op>(words[0]), words[1], words[2]};
}

}  // namespace

bool mumps_built() { return true; }

Ranks start_mpi() {
  int initialized = 0;
  MPI_Initialized(&initialized);
  if (initialized) return current;
  int provided = 0;
  if (MPI_Init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided) != MPI_SUCCESS)
    throw std::runtime_error("MPI_Init failed");
  MPI_Comm_dup(MPI_COMM_WORLD, &world);
  MPI_Comm_rank(world, &current.rank);
  MPI_Comm_size(world, &current.size);
  std::atexit(finish_mpi);
  return current;
}

Ranks ranks() { return current; }

int world_handle() { return static_cast<int>(MPI_Comm_c2f(world)); }
int self_handle() { return static_cast<int>(MPI_Comm_c2f(MPI_COMM_SELF)); }

bool same_everywhere(unsigned long long value, int* first_other) {
  if (current.size <= 1) return true;
  std::vector<unsigned long long> all(current.rank == 0 ? current.size : 0);
  MPI_Gather(&value, 1, MPI_UNSIGNED_LONG_LONG, all.data(), 1, MPI_UNSIGNED_LONG_LONG, 0, world);
  int other = 0;
  for (int r = 1; r < static_cast<int>(all.size()) && other == 0; ++r)
    if (all[r] != all[0]) other = r;
  MPI_Bcast(&other, 1, MPI_INT, 0, world);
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
  MPI_Gather(&own, 1, MPI_DOUBLE, all.data(), 1, MPI_DOUBLE, 0, world);
  return all;
}

}  // namespace lagrain::linalg

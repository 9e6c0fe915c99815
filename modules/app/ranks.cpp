// lagrain.app, MPI ranks: under mpirun (or srun) with more than one rank, rank 0 runs the command and
// the other ranks serve its factorisations (lagrain.linalg's MUMPS) and write nothing. Before that
// every rank must have the same scene: a hash of its text on each rank against rank 0's.
module;
#include <cstdint>
#include <cstdlib>
#include <exception>
#include <functional>
#include <string>
#include <fmt/format.h>
module lagrain.app;
import lagrain.io;
import lagrain.linalg;

namespace lagrain::app {

int on_ranks(const std::string& scene_file, const std::function<int()>& command) {
  if (linalg::launched_ranks() <= 1) return command();
  if (!linalg::mumps_built()) {
    error_line(fmt::format("started on {} MPI ranks, but this lagrain was built without MUMPS and MPI: run it "
                           "without mpirun (or install libmumps-dev and libopenmpi-dev, then tools/setup)",
                           linalg::launched_ranks()));
    return 2;
  }
  const linalg::Ranks r = linalg::start_mpi();
  if (r.size <= 1) return command();
  std::uint64_t hash = 0;  // 0: unreadable here (rank 0 then says why, if it cannot read it either)
  if (!scene_file.empty()) try {
      hash = io::fnv1a(io::read_all(scene_file));
    } catch (const std::exception&) {
    }
  int other = 0;
  if (!linalg::same_everywhere(hash, &other)) {
    if (r.rank == 0)
      error_line(fmt::format("{}: MPI rank {} of {} read another scene than rank 0 (or could not read it): every rank "
                             "must be given the same scene file",
                             scene_file, other, r.size));
    return 2;
  }
  if (r.rank > 0) return linalg::serve();
  int status = 1;
  try {
    status = command();
  } catch (...) {
    linalg::release(1);
    throw;
  }
  linalg::release(status);
  return status;
}

int one_process(const std::string& command) {
  if (linalg::launched_ranks() <= 1) return 0;
  const char* rank = std::getenv("OMPI_COMM_WORLD_RANK");
  if (!rank) rank = std::getenv("PMI_RANK");
  if (!rank || std::string(rank) == "0")
    error_line(fmt::format("{} runs in one process: only run and bench use more MPI ranks (started on {})", command,
                           linalg::launched_ranks()));
  return 2;
}

}  // namespace lagrain::app

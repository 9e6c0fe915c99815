// lagrain.linalg:mumps — the MUMPS backend behind SparseSolver (mumps.cpp) and the commands rank 0
// sends the serving ranks (mpi.cpp); no_mumps.cpp defines the same for a build without MUMPS. Not
// exported: no importer of lagrain.linalg sees an MPI or MUMPS type.
module;
#include <memory>
#include <vector>
module lagrain.linalg:mumps;
import lagrain.linalg;

namespace lagrain::linalg {

// What rank 0 tells the serving ranks; every rank then makes the same collective call.
enum class Op : int { create, analyse, factorise, solve, destroy, peak, release };
struct Command {
  Op op = Op::release;
  int instance = 0;  // which MUMPS instance (a run may hold several: the tangent's shifted fallback)
  int value = 0;     // release: the exit status; peak: 1 to reset the peaks
};

// Rank 0: sends `c` to every other rank (nothing on one rank).
void send(const Command& c);
// Serving ranks: the MUMPS side of a command (mumps.cpp).
void serve_mumps(const Command& c);
// The address of `name` in MPI's or MUMPS's library (mpi.cpp), loaded at the first call: a run that
// neither starts MPI nor factorises with MUMPS never loads them (13 libraries fewer at start-up).
// Throws std::runtime_error naming the library when it cannot be loaded or lacks `name`.
void* mpi_symbol(const char* name);
// The Fortran handle of the communicator of every rank, and of this process alone.
int world_handle();
int self_handle();

// One MUMPS instance (SYM = 2: symmetric, indefinite), its symbolic analysis kept until new_pattern().
class Mumps {
 public:
  explicit Mumps(const SolverOptions& options);  // throws std::runtime_error in a build without MUMPS
  ~Mumps();
  Mumps(const Mumps&) = delete;
  Mumps& operator=(const Mumps&) = delete;
  FactorStatus factorize(const SymmetricMatrix& A, SolverStats& stats, int& negative);
  void new_pattern();
  bool solve(const std::vector<double>& b, std::vector<double>& x);  // false: MUMPS reported an error
  bool factorised() const;  // the last factorize() left a factor to solve with

 private:
  struct State;
  std::unique_ptr<State> s_;
};

}  // namespace lagrain::linalg

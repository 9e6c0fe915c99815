// lagrain.linalg — the only module that sees Eigen and CHOLMOD, and only in its implementation
// units (linalg.cpp, sparse.cpp): it exports a symmetric sparse matrix in plain arrays, a sparse
// solver that analyses a pattern once and refactorises it, and a dense eigen-solver for small checks.
// Everything else works with std::vector<double>.
module;
#include <memory>
#include <string>
#include <vector>
export module lagrain.linalg;
export import lagrain.options;
export import :krylov;  // GMRES (krylov.cppm, issue 12)

export namespace lagrain::linalg {

// Upper triangle of a symmetric matrix in compressed columns, rows sorted within each column.
struct SymmetricMatrix {
  int n = 0;
  std::vector<int> colptr;    // n + 1
  std::vector<int> rowind;    // row of each stored entry (row <= column)
  std::vector<double> values;

  // y = A x using both triangles.
  void multiply(const double* x, double* y) const;
};

enum class Backend {
  automatic,   // CHOLMOD's choice from the analysis (flops per factor entry): supernodal for large 2D
               // packings, simplicial LDL^T (which gives the inertia directly) below
  supernodal,  // CHOLMOD supernodal LL^T; an LDL^T on failure (indefinite K)
  simplicial,  // CHOLMOD simplicial LDL^T always
  eigen,       // Eigen's SimplicialLDLT (AMD ordering), for comparison in the benchmark
  mumps,       // MUMPS multifrontal LDL^T with pivoting over MPI ranks (mumps.cpp); only in a build with MUMPS
};
const char* backend_name(Backend b);

struct SolverOptions {
  Backend backend = Backend::automatic;  // fastest at every size measured (docs/performance.md)
  // A pivot of D with |d| <= zero_pivot * max|d| counts as zero (K singular to working precision):
  // a few ulps of the largest, so round-off of a singular K is not taken for a sign.
  double zero_pivot = 1e-15;
  // mumps: the MPI ranks that factorise, 0 every rank of the run (rank 0 drives, the others serve),
  // 1 this process alone.
  int ranks = 0;
  // A supernodal factor of at least this many entries is factorised and solved by disjoint subtrees
  // of its elimination tree at once, a thread each (tree.cppm); a smaller one by CHOLMOD on one
  // thread of our own, its BLAS on all (docs/performance.md, Threads: the crossover).
  double split_entries = 3e7;

  // Throws options::OptionError naming the bad key ("solver.zero_pivot").
  void validate() const;
};

enum class FactorStatus {
  positive_definite,  // Cholesky succeeded: inertia (0, 0, n)
  indefinite,         // LDL^T succeeded with negative pivots: inertia from D (Sylvester)
  singular,           // a zero pivot: K is singular to working precision
};

enum class SolveStatus {
  ok,
  no_factor,  // solve() before a successful factorize(); x is all NaN
  failed,     // CHOLMOD's solve reported an error (e.g. out of memory); x is all NaN
};

struct SolverStats {
  double analyze_seconds = 0, factorize_seconds = 0, solve_seconds = 0;  // failed attempts included
  int analyses = 0, factorizations = 0, solves = 0;  // every numeric factorisation, failed attempts too
  int fallbacks = 0;            // supernodal LL^T attempts that failed (indefinite K) and went on to LDL^T
  int trimmed_factorizations = 0;  // supernodal ones run on fewer threads than `used`: other tasks held cores
  int single_solves = 0;        // of `solves`, by precondition() on the single-precision copy of the factor
  int single_declined = 0;      // factors whose single-precision copy failed precondition()'s check
  double factor_nonzeros = 0;   // of the last factor
  std::string ordering;         // fill-reducing ordering CHOLMOD chose
  std::string used;             // the last factorisation: "supernodal LL^T", "simplicial LDL^T", "Eigen LDL^T"
  // Adds other's times and counts; the last factor's size, ordering and kind become other's.
  void add(const SolverStats& other);
};

// A sparse symmetric solver: one symbolic analysis per pattern, a numeric factorisation per call.
class SparseSolver {
 public:
  explicit SparseSolver(SolverOptions options = {});  // validates the options
  ~SparseSolver();
  SparseSolver(const SparseSolver&) = delete;
  SparseSolver& operator=(const SparseSolver&) = delete;

  // Factorises A (the pattern must stay the one of the first call). Never throws on numerics.
  FactorStatus factorize(const SymmetricMatrix& A);
  // Whether A is positive definite, by a supernodal LL^T alone where CHOLMOD chose one (a damped
  // descent's trial shifts need no inertia, and the LDL^T that factorize() falls back to is the slow
  // one): positive_definite with the factor, else indefinite and no factor until the next call.
  // Elsewhere (simplicial, Eigen, MUMPS) as factorize().
  FactorStatus factorize_definite(const SymmetricMatrix& A);
  // Forgets the symbolic analysis: the next factorize analyses A's new pattern (contact grew it).
  void new_pattern();
  // Number of negative eigenvalues of the last factorised matrix; when it is singular, of those
  // clearly negative (the zero ones are not counted).
  int negative_eigenvalues() const;
  // Solves A x = b with the last factorisation; x and b may not alias.
  SolveStatus solve(const std::vector<double>& b, std::vector<double>& x);
  // A x = b for a preconditioner (GMRES's, which keeps the directions it preconditions, so an
  // approximate inverse may vary): after a supernodal LL^T, by a single-precision copy of the factor,
  // half of solve()'s memory traffic, once its first use showed |A x_single - b| <= check |b| (x
  // from solve(), which that first use returns); exactly as solve() otherwise (LDL^T, MUMPS, Eigen,
  // an A too ill-conditioned for single precision).
  SolveStatus precondition(const std::vector<double>& b, std::vector<double>& x);
  // precondition()'s check (2-norms): a thousandth of b, far below what a factor of the last
  // converged state already misses of the K it preconditions (GMRES takes 4-15 iterations a solve).
  static constexpr double single_precision_check = 1e-3;
  const SolverStats& stats() const;

 private:
  struct Impl;  // CHOLMOD's and Eigen's state: no importer sees their types
  std::unique_ptr<Impl> impl_;
};

// All eigenvalues of a (small) symmetric matrix, ascending; a dense check for tests.
std::vector<double> dense_eigenvalues(const SymmetricMatrix& A);

// Threads (threads.cpp): one count for every parallel part of the process — the assembly's OpenMP
// loops, CHOLMOD's (which run on the same runtime) and a threaded BLAS — and threads that sleep
// while they wait (set before main, before the runtime starts: no environment variable is needed).
struct Threads {
  int given = 0;      // asked for (--threads, [path] threads, else OMP_NUM_THREADS); 0: the cores available
  int available = 0;  // cores this process may run on: its affinity mask, within a cgroup CPU quota
  int used = 0;       // threads of every parallel region: given, at most the cores available
};
int available_cores();
// Sets the thread count of every parallel part; call it before the work starts.
Threads use_threads(int given);
// The last setting (before any: the runtime's own).
Threads threads();
// The threads for a large phase about to start (a supernodal factorisation, a parallel assembly):
// the count given when one was (--threads, [path] threads, OMP_NUM_THREADS), else as many of `used`
// as the machine's online cores less its other runnable tasks now leave, at least one. Beside busy processes
// a phase on more threads than free cores waits at every join for a descheduled thread.
int phase_threads();
// A threaded OpenBLAS's own count for what follows (nothing without one): one during CHOLMOD's
// supernodal solves, whose BLAS-2 call per supernode is too small to share, so the second thread
// only spun in sched_yield (10^6 grains: 77 solves took 47.5 s on 2 threads, 41.1 s on one).
void blas_threads(int n);
// A threaded OpenBLAS's pool spins in sched_yield for 2^28 cycles (0.1 s) after each call before
// it sleeps, taking a core from the process's other threads (the charts drawn after the last
// factorisation took 23-28 ms beside it, 16-18 ms without): this stops its threads, which
// OpenBLAS starts again at its next threaded call (nothing without one). After each factorisation,
// the one threaded BLAS work here.
void blas_rest();

// MPI (mpi.cpp): rank 0 runs the path and drives the factorisation; the other ranks serve it.
struct Ranks {
  int rank = 0, size = 1;
};
bool mumps_built();      // false in a build without MUMPS (no_mumps.cpp)
int launched_ranks();    // the ranks an MPI launcher (mpirun, srun) started, from its environment; 1 without
Ranks start_mpi();       // MPI_Init once (MPI_Finalize at exit); a build without MUMPS: {0, 1}
Ranks ranks();           // {0, 1} until start_mpi
// Collective: whether every rank passed the same value (rank 0 learns which first differs: `first_other`).
bool same_everywhere(unsigned long long value, int* first_other = nullptr);
// Ranks > 0: executes rank 0's commands until release(status); returns that status.
int serve();
// Rank 0: the serving ranks leave serve() with `status` (at most once; nothing on one rank).
void release(int status);
// Peak resident memory (VmHWM, MiB) of every rank, on rank 0; reset: start every peak again from now.
std::vector<double> peak_mib(bool reset);
// The same of this process alone (not collective).
double own_peak_mib(bool reset);
// "MUMPS on 2 ranks", "CHOLMOD (automatic)", ...: what factorises with these options.
std::string describe(const SolverOptions& options);

// Small dense helpers on std::vector<double>.
double dot(const std::vector<double>& a, const std::vector<double>& b);
double norm(const std::vector<double>& a);

}  // namespace lagrain::linalg

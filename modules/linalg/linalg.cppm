// lagrain.linalg — the only module that sees Eigen and CHOLMOD. It exports a symmetric sparse
// matrix in plain arrays, a sparse solver that analyses a pattern once and refactorises it, and a
// dense eigen-solver for small checks. Everything else works with std::vector<double>.
module;
#include <cholmod.h>
#include <omp.h>
#include <Eigen/Dense>
#include <Eigen/SparseCholesky>
#include <memory>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <stdexcept>
#include <string>
#include <vector>
export module lagrain.linalg;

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
};
const char* backend_name(Backend b);

struct SolverOptions {
  Backend backend = Backend::automatic;  // fastest at every size measured (README, Performance)
};

enum class FactorStatus {
  positive_definite,  // Cholesky succeeded: inertia (0, 0, n)
  indefinite,         // LDL^T succeeded with negative pivots: inertia from D (Sylvester)
  singular,           // a zero pivot: K is singular to working precision
};

struct SolverStats {
  double analyze_seconds = 0, factorize_seconds = 0, solve_seconds = 0;
  int analyses = 0, factorizations = 0, solves = 0;
  double factor_nonzeros = 0;   // of the last factor
  std::string ordering;         // fill-reducing ordering CHOLMOD chose
};

// A sparse symmetric solver: one symbolic analysis per pattern, a numeric factorisation per call.
class SparseSolver {
 public:
  explicit SparseSolver(SolverOptions options = {});
  ~SparseSolver();
  SparseSolver(const SparseSolver&) = delete;
  SparseSolver& operator=(const SparseSolver&) = delete;

  // Factorises A (the pattern must stay the one of the first call). Never throws on numerics.
  FactorStatus factorize(const SymmetricMatrix& A);
  // Number of negative eigenvalues of the last factorised matrix; when it is singular, of those
  // clearly negative (the zero ones are not counted).
  int negative_eigenvalues() const { return negative_; }
  // Solves A x = b with the last factorisation; x and b may not alias.
  void solve(const std::vector<double>& b, std::vector<double>& x);
  const SolverStats& stats() const { return stats_; }

 private:
  cholmod_factor* analyze(const SymmetricMatrix& A, int supernodal);
  cholmod_sparse view(const SymmetricMatrix& A) const;
  SolverOptions options_;
  cholmod_common common_{};
  cholmod_factor* cholesky_ = nullptr;  // supernodal LL^T
  cholmod_factor* ldlt_ = nullptr;      // simplicial LDL^T, analysed only when first needed
  cholmod_factor* active_ = nullptr;
  cholmod_dense *x_ = nullptr, *y_ = nullptr, *e_ = nullptr;  // reused solve workspace
  struct EigenLdlt;
  std::unique_ptr<EigenLdlt> eigen_;
  FactorStatus factorize_eigen(const SymmetricMatrix& A);
  int negative_ = 0;
  SolverStats stats_;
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

// Small dense helpers on std::vector<double>.
double dot(const std::vector<double>& a, const std::vector<double>& b);
double norm(const std::vector<double>& a);

}  // namespace lagrain::linalg

namespace lagrain::linalg {

struct SparseSolver::EigenLdlt {
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>, Eigen::Upper> ldlt;
  bool analysed = false;
};

const char* backend_name(Backend b) {
  return b == Backend::automatic    ? "cholmod-automatic"
         : b == Backend::supernodal ? "cholmod-supernodal"
         : b == Backend::simplicial ? "cholmod-simplicial"
                                    : "eigen-ldlt";
}

namespace {
double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}
}  // namespace

void SymmetricMatrix::multiply(const double* x, double* y) const {
  std::fill(y, y + n, 0.0);
  for (int j = 0; j < n; ++j)
    for (int p = colptr[j]; p < colptr[j + 1]; ++p) {
      const int i = rowind[p];
      y[i] += values[p] * x[j];
      if (i != j) y[j] += values[p] * x[i];
    }
}

SparseSolver::SparseSolver(SolverOptions options) : options_(options) {
  cholmod_start(&common_);
  common_.print = 0;  // numerics report through FactorStatus, not stdout
  common_.quick_return_if_not_posdef = 1;  // an indefinite K goes on to LDL^T at once
}

FactorStatus SparseSolver::factorize_eigen(const SymmetricMatrix& A) {
  if (!eigen_) eigen_ = std::make_unique<EigenLdlt>();
  const Eigen::Map<const Eigen::SparseMatrix<double>> K(A.n, A.n, static_cast<Eigen::Index>(A.values.size()),
                                                        A.colptr.data(), A.rowind.data(), A.values.data());
  if (!eigen_->analysed) {
    const auto t0 = std::chrono::steady_clock::now();
    eigen_->ldlt.analyzePattern(K);
    stats_.analyze_seconds += seconds_since(t0);
    ++stats_.analyses;
    stats_.ordering = "AMD (Eigen)";
    eigen_->analysed = true;
  }
  const auto t1 = std::chrono::steady_clock::now();
  eigen_->ldlt.factorize(K);
  stats_.factorize_seconds += seconds_since(t1);
  ++stats_.factorizations;
  const auto d = eigen_->ldlt.vectorD();
  double dmax = d.cwiseAbs().maxCoeff();
  int negative = 0;
  bool zero = eigen_->ldlt.info() != Eigen::Success;
  for (Eigen::Index j = 0; j < d.size(); ++j) {
    if (!std::isfinite(d[j]) || std::abs(d[j]) <= std::max(1e-300, dmax * 1e-15)) zero = true;
    else if (d[j] < 0) ++negative;
  }
  stats_.factor_nonzeros = static_cast<double>(eigen_->ldlt.matrixL().nestedExpression().nonZeros()) + A.n;
  negative_ = negative;
  active_ = nullptr;
  if (zero) return FactorStatus::singular;
  return negative == 0 ? FactorStatus::positive_definite : FactorStatus::indefinite;
}

SparseSolver::~SparseSolver() {
  cholmod_free_factor(&cholesky_, &common_);
  cholmod_free_factor(&ldlt_, &common_);
  cholmod_free_dense(&x_, &common_);
  cholmod_free_dense(&y_, &common_);
  cholmod_free_dense(&e_, &common_);
  cholmod_finish(&common_);
}

cholmod_sparse SparseSolver::view(const SymmetricMatrix& A) const {
  cholmod_sparse s{};
  s.nrow = s.ncol = static_cast<std::size_t>(A.n);
  s.nzmax = A.values.size();
  s.p = const_cast<int*>(A.colptr.data());
  s.i = const_cast<int*>(A.rowind.data());
  s.x = const_cast<double*>(A.values.data());
  s.stype = 1;  // upper triangle stored
  s.itype = CHOLMOD_INT;
  s.xtype = CHOLMOD_REAL;
  s.dtype = CHOLMOD_DOUBLE;
  s.sorted = 1;
  s.packed = 1;
  return s;
}

cholmod_factor* SparseSolver::analyze(const SymmetricMatrix& A, int supernodal) {
  const auto t0 = std::chrono::steady_clock::now();
  cholmod_sparse s = view(A);
  common_.supernodal = supernodal;
  cholmod_factor* L = cholmod_analyze(&s, &common_);
  if (!L) throw std::runtime_error("CHOLMOD analysis failed (status " + std::to_string(common_.status) + ")");
  stats_.analyze_seconds += seconds_since(t0);
  ++stats_.analyses;
  static const char* names[] = {"natural", "given", "AMD", "METIS", "NESDIS", "COLAMD", "postordered"};
  stats_.ordering = L->ordering >= 0 && L->ordering <= 6 ? names[L->ordering] : "other";
  return L;
}

FactorStatus SparseSolver::factorize(const SymmetricMatrix& A) {
  if (options_.backend == Backend::eigen) return factorize_eigen(A);
  cholmod_sparse s = view(A);
  const auto t0 = std::chrono::steady_clock::now();
  ++stats_.factorizations;
  if (options_.backend == Backend::automatic && !cholesky_ && !ldlt_) {
    cholmod_factor* L = analyze(A, CHOLMOD_AUTO);
    (L->is_super ? cholesky_ : ldlt_) = L;  // a simplicial choice is used as the LDL^T itself
  }
  if (options_.backend == Backend::supernodal && !cholesky_) cholesky_ = analyze(A, CHOLMOD_SUPERNODAL);
  if (cholesky_) {
    const auto t1 = std::chrono::steady_clock::now();
    common_.final_ll = 1;
    {
      // CHOLMOD's own OpenMP loops are tiny (one region per supernode: ~25 000 forks and joins per
      // factorisation at 10^4 grains) and save nothing measurable; under load every join waits for a
      // descheduled thread. Serial inside, the BLAS does the work (README, Threads).
      const int levels = omp_get_max_active_levels();
      omp_set_max_active_levels(0);
      cholmod_factorize(&s, cholesky_, &common_);
      omp_set_max_active_levels(levels);
    }
    if (common_.status == CHOLMOD_OK && cholesky_->minor == cholesky_->n) {
      stats_.factorize_seconds += seconds_since(t1);
      stats_.factor_nonzeros = common_.lnz;
      active_ = cholesky_;
      negative_ = 0;
      return FactorStatus::positive_definite;
    }
  }
  // Not positive definite (or asked for): LDL^T without pivoting; D's signs give the inertia.
  if (!ldlt_) ldlt_ = analyze(A, CHOLMOD_SIMPLICIAL);
  const auto t1 = std::chrono::steady_clock::now();
  common_.final_ll = 0;
  cholmod_factorize(&s, ldlt_, &common_);
  stats_.factorize_seconds += seconds_since(t1);
  (void)t0;
  stats_.factor_nonzeros = common_.lnz;
  active_ = ldlt_;
  const int* Lp = static_cast<const int*>(ldlt_->p);
  const double* Lx = static_cast<const double*>(ldlt_->x);
  // Pivots within round-off of zero are not counted: at a singular K the count is that of the
  // clearly negative eigenvalues, and the status says singular.
  const std::size_t computed = ldlt_->minor;  // CHOLMOD stops at an exact zero pivot
  int negative = 0;
  bool zero = computed < ldlt_->n;
  double dmax = 0;
  for (std::size_t j = 0; j < computed; ++j) dmax = std::max(dmax, std::abs(Lx[Lp[j]]));
  for (std::size_t j = 0; j < computed; ++j) {
    const double d = Lx[Lp[j]];  // simplicial LDL^T keeps D on L's diagonal
    if (!std::isfinite(d) || std::abs(d) <= std::max(1e-300, dmax * 1e-15)) zero = true;
    else if (d < 0) ++negative;
  }
  negative_ = negative;
  if (zero) return FactorStatus::singular;
  return negative == 0 ? FactorStatus::positive_definite : FactorStatus::indefinite;
}

void SparseSolver::solve(const std::vector<double>& b, std::vector<double>& x) {
  const auto t0 = std::chrono::steady_clock::now();
  if (options_.backend == Backend::eigen) {
    if (!eigen_) throw std::logic_error("SparseSolver::solve before factorize");
    const Eigen::Map<const Eigen::VectorXd> B(b.data(), static_cast<Eigen::Index>(b.size()));
    x.resize(b.size());
    Eigen::Map<Eigen::VectorXd>(x.data(), static_cast<Eigen::Index>(x.size())) = eigen_->ldlt.solve(B);
    stats_.solve_seconds += seconds_since(t0);
    ++stats_.solves;
    return;
  }
  if (!active_) throw std::logic_error("SparseSolver::solve before factorize");
  cholmod_dense B{};
  B.nrow = B.nzmax = B.d = b.size();
  B.ncol = 1;
  B.x = const_cast<double*>(b.data());
  B.xtype = CHOLMOD_REAL;
  B.dtype = CHOLMOD_DOUBLE;
  cholmod_solve2(CHOLMOD_A, active_, &B, nullptr, &x_, nullptr, &y_, &e_, &common_);
  const double* xs = static_cast<const double*>(x_->x);
  x.assign(xs, xs + b.size());
  stats_.solve_seconds += seconds_since(t0);
  ++stats_.solves;
}

std::vector<double> dense_eigenvalues(const SymmetricMatrix& A) {
  Eigen::MatrixXd M = Eigen::MatrixXd::Zero(A.n, A.n);
  for (int j = 0; j < A.n; ++j)
    for (int p = A.colptr[j]; p < A.colptr[j + 1]; ++p) M(A.rowind[p], j) = M(j, A.rowind[p]) = A.values[p];
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(M, Eigen::EigenvaluesOnly);
  const Eigen::VectorXd& v = eig.eigenvalues();
  return std::vector<double>(v.data(), v.data() + v.size());
}

double dot(const std::vector<double>& a, const std::vector<double>& b) {
  double s = 0;
  for (std::size_t k = 0; k < a.size(); ++k) s += a[k] * b[k];
  return s;
}

double norm(const std::vector<double>& a) { return std::sqrt(dot(a, a)); }

}  // namespace lagrain::linalg

// lagrain.linalg's sparse solver: CHOLMOD (supernodal LL^T, simplicial LDL^T), Eigen's LDL^T and
// MUMPS (mumps.cpp) behind SparseSolver's pimpl, so no importer of lagrain.linalg sees their types.
module;
#include <cholmod.h>
#include <omp.h>
#include <Eigen/SparseCholesky>
#include <pthread.h>
#include <sched.h>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>
module lagrain.linalg;
import :mumps;
import :tree;

// Defined in pages.cpp, a plain translation unit (the global allocation functions live there).
extern "C" void lagrain_pages_for_cholmod();
extern "C" void lagrain_pages_warm(std::size_t bytes, const std::atomic<bool>* stop);
extern "C" void lagrain_pages_cool();

namespace lagrain::linalg {
namespace {

// Unknowns from which the ordering is METIS's alone (analyze).
constexpr int kMetisOnly = 500000;

// Below this a pivot is zero whatever the matrix's scale (a relative test alone fails at dmax = 0).
constexpr double kTinyPivot = 1e-300;

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Inertia from the n pivots d(j) of an LDL^T (Sylvester): pivots within zero_pivot of the largest
// are zero, not signs; returns the negative count and sets `zero` when one is.
template <class D>
int count_negative(std::size_t n, const D& d, double zero_pivot, bool& zero) {
  double dmax = 0;
  for (std::size_t j = 0; j < n; ++j) dmax = std::max(dmax, std::abs(d(j)));
  int negative = 0;
  for (std::size_t j = 0; j < n; ++j) {
    const double v = d(j);
    if (!std::isfinite(v) || std::abs(v) <= std::max(kTinyPivot, dmax * zero_pivot)) zero = true;
    else if (v < 0) ++negative;
  }
  return negative;
}

FactorStatus status_of(int negative, bool zero) {
  if (zero) return FactorStatus::singular;
  return negative == 0 ? FactorStatus::positive_definite : FactorStatus::indefinite;
}

Supernodal structure_of(const cholmod_factor& L) {
  return {static_cast<int>(L.n), static_cast<int>(L.nsuper), static_cast<const int*>(L.super),
          static_cast<const int*>(L.pi), static_cast<const int*>(L.px), static_cast<const int*>(L.s),
          static_cast<const int*>(L.Perm)};
}

}  // namespace

struct SparseSolver::Impl {
  SolverOptions options;
  cholmod_common common{};
  cholmod_factor* cholesky = nullptr;  // supernodal LL^T
  cholmod_factor* ldlt = nullptr;      // simplicial LDL^T, analysed only when first needed
  cholmod_factor* active = nullptr;
  cholmod_dense *x = nullptr, *y = nullptr, *e = nullptr;  // reused solve workspace
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>, Eigen::Upper> eigen;
  bool eigen_analysed = false, eigen_factored = false;
  std::unique_ptr<Mumps> mumps;  // Backend::mumps only
  // precondition(): the supernodal factor's values in single precision, made and checked at its
  // first use after each factorisation.
  enum class Single { untried, accurate, inaccurate } single_state = Single::untried;
  // Not value-initialised: to_single's threads write it first (a fresh page's first touch is the
  // dearest part of making it, 1.7 s for 1.15 GB at 10^6 grains on one thread).
  std::unique_ptr<float[]> single;
  std::size_t single_size = 0;
  // The supernodal factor's tree: its pieces at once on the threads for a factor of at least
  // split_entries entries (our LL^T and solves), else one piece (CHOLMOD's LL^T and solve, our
  // single-precision solve as a plain sweep).
  std::unique_ptr<Tree> tree;
  SymmetricMatrix factored;  // what the split factorisation factorised (precondition's check)
  bool split() const { return tree && tree->pieces() > 1; }
  int negative = 0;
  SolverStats stats;

  explicit Impl(SolverOptions o) : options(o) {
    if (o.backend == Backend::mumps) mumps = std::make_unique<Mumps>(o);  // first: it may throw
    lagrain_pages_for_cholmod();  // CHOLMOD's large blocks on huge pages (pages.cpp)
    cholmod_start(&common);
    common.print = 0;  // numerics report through FactorStatus, not stdout
    common.quick_return_if_not_posdef = 1;  // an indefinite K goes on to LDL^T at once
  }
  ~Impl() {
    lagrain_pages_cool();
    cholmod_free_factor(&cholesky, &common);
    cholmod_free_factor(&ldlt, &common);
    cholmod_free_dense(&x, &common);
    cholmod_free_dense(&y, &common);
    cholmod_free_dense(&e, &common);
    cholmod_finish(&common);
  }

  static cholmod_sparse view(const SymmetricMatrix& A) {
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

  cholmod_factor* analyze(const SymmetricMatrix& A, int supernodal) {
    const auto t0 = std::chrono::steady_clock::now();
    cholmod_sparse s = view(A);
    common.supernodal = supernodal;
    // CHOLMOD tries AMD first and METIS when AMD fills much; on a 2D packing this large METIS wins,
    // and the AMD trial alone took 2 s at 10^6 grains.
    const int methods = common.nmethods, first = common.method[0].ordering;
    std::thread warm;
    std::atomic<bool> analysed{false};
    if (A.n >= kMetisOnly) common.nmethods = 1, common.method[0].ordering = CHOLMOD_METIS;
    if (A.n >= kMetisOnly && threads().used > 1) {  // a core METIS may leave idle, and no count of one given
      // The factor and its copy in single precision, ahead: 2D nested dissection fills about
      // 4.4 n log2 n entries, stored in supernodes of about 5.5 n log2 n (287 M and 356 M at 3 10^6
      // unknowns); and the first factorisation's workspaces and vectors, about 256 bytes an unknown
      // (750 MiB). A bad guess only costs the idle core. At idle priority, so the pages take only a
      // core that no other task wants (another process, or this one's writer of the model's
      // files), and stopped when the analysis ends.
      const double entries = 5.5 * A.n * std::log2(double(A.n));
      warm = std::thread([&analysed, bytes = std::size_t(entries * (sizeof(double) + sizeof(float)) + 256.0 * A.n)] {
        const sched_param idle{};
        pthread_setschedparam(pthread_self(), SCHED_IDLE, &idle);
        lagrain_pages_warm(bytes, &analysed);
      });
    }
    cholmod_factor* L = cholmod_analyze(&s, &common);
    analysed = true;
    if (warm.joinable()) warm.join();
    common.nmethods = methods, common.method[0].ordering = first;
    if (!L) throw std::runtime_error("CHOLMOD analysis failed (status " + std::to_string(common.status) + ")");
    stats.analyze_seconds += seconds_since(t0);
    ++stats.analyses;
    static const char* names[] = {"natural", "given", "AMD", "METIS", "NESDIS", "COLAMD", "postordered"};
    stats.ordering = L->ordering >= 0 && L->ordering <= 6 ? names[L->ordering] : "other";
    return L;
  }

  FactorStatus factorize_eigen(const SymmetricMatrix& A) {
    const Eigen::Map<const Eigen::SparseMatrix<double>> K(A.n, A.n, static_cast<Eigen::Index>(A.values.size()),
                                                          A.colptr.data(), A.rowind.data(), A.values.data());
    if (!eigen_analysed) {
      const auto t0 = std::chrono::steady_clock::now();
      eigen.analyzePattern(K);
      stats.analyze_seconds += seconds_since(t0);
      ++stats.analyses;
      stats.ordering = "AMD (Eigen)";
      eigen_analysed = true;
    }
    const auto t1 = std::chrono::steady_clock::now();
    eigen.factorize(K);
    stats.factorize_seconds += seconds_since(t1);
    ++stats.factorizations;
    stats.used = "Eigen LDL^T";
    const auto d = eigen.vectorD();
    bool zero = eigen.info() != Eigen::Success;
    // Eigen stops at an exact zero pivot, leaving the pivots after it unset: count up to it only.
    Eigen::Index computed = d.size();
    if (zero)
      for (Eigen::Index j = 0; j < d.size(); ++j)
        if (d[j] == 0) {
          computed = j;
          break;
        }
    negative = count_negative(static_cast<std::size_t>(computed), [&](std::size_t j) { return d[Eigen::Index(j)]; },
                              options.zero_pivot, zero);
    stats.factor_nonzeros = static_cast<double>(eigen.matrixL().nestedExpression().nonZeros()) + A.n;
    active = nullptr;
    eigen_factored = true;
    return status_of(negative, zero);
  }

  // The symbolic analyses CHOLMOD's factorisations need, on their first use.
  void analyse(const SymmetricMatrix& A) {
    if (options.backend == Backend::automatic && !cholesky && !ldlt) {
      cholmod_factor* L = analyze(A, CHOLMOD_AUTO);
      (L->is_super ? cholesky : ldlt) = L;  // a simplicial choice is used as the LDL^T itself
    }
    if (options.backend == Backend::supernodal && !cholesky) cholesky = analyze(A, CHOLMOD_SUPERNODAL);
    if (cholesky && cholesky->is_super && !tree) {
      const auto t0 = std::chrono::steady_clock::now();
      tree = std::make_unique<Tree>(structure_of(*cholesky), A, double(cholesky->xsize) >= options.split_entries);
      stats.analyze_seconds += seconds_since(t0);
    }
  }

  FactorStatus factorize_definite(const SymmetricMatrix& A) {
    if (options.backend == Backend::eigen || mumps) return factorize(A);
    analyse(A);
    if (!cholesky || options.backend == Backend::simplicial) return factorize(A);
    single_state = Single::untried;
    cholmod_sparse s = view(A);
    if (supernodal(s, A)) return FactorStatus::positive_definite;
    active = nullptr;
    return FactorStatus::indefinite;
  }

  FactorStatus factorize(const SymmetricMatrix& A) {
    single_state = Single::untried;
    if (options.backend == Backend::eigen) return factorize_eigen(A);
    if (mumps) return mumps->factorize(A, stats, negative);
    cholmod_sparse s = view(A);
    analyse(A);
    if (cholesky && options.backend != Backend::simplicial) {
      if (supernodal(s, A)) return FactorStatus::positive_definite;
      ++stats.fallbacks;  // not positive definite: a second factorisation follows
    }
    // Not positive definite (or asked for): LDL^T without pivoting; D's signs give the inertia.
    if (!ldlt) ldlt = analyze(A, CHOLMOD_SIMPLICIAL);
    const auto t1 = std::chrono::steady_clock::now();
    common.final_ll = 0;
    cholmod_factorize(&s, ldlt, &common);
    stats.factorize_seconds += seconds_since(t1);
    ++stats.factorizations;
    stats.factor_nonzeros = common.lnz;
    stats.used = "simplicial LDL^T";
    active = ldlt;
    const int* Lp = static_cast<const int*>(ldlt->p);
    const double* Lx = static_cast<const double*>(ldlt->x);
    // CHOLMOD stops at an exact zero pivot: the pivots after it were not computed.
    bool zero = ldlt->minor < ldlt->n || (common.status != CHOLMOD_OK && common.status != CHOLMOD_NOT_POSDEF);
    // Simplicial LDL^T keeps D on L's diagonal.
    negative = count_negative(ldlt->minor, [&](std::size_t j) { return Lx[Lp[j]]; }, options.zero_pivot, zero);
    return status_of(negative, zero);
  }

  // Supernodal LL^T of s into `cholesky`; true (and the active factor) when s is positive definite.
  bool supernodal(cholmod_sparse& s, const SymmetricMatrix& A) {
    const auto t1 = std::chrono::steady_clock::now();
    common.final_ll = 1;
    // CHOLMOD's own OpenMP loops are tiny (one region per supernode: ~25 000 forks and joins per
    // factorisation at 10^4 grains) and save nothing measurable; under load every join waits for a
    // descheduled thread. Serial inside, the BLAS does the work (docs/performance.md, Threads).
    const int levels = omp_get_max_active_levels();
    omp_set_max_active_levels(0);
    const int team = phase_threads();
    if (team < threads().used) ++stats.trimmed_factorizations;
    bool ok = true;
    if (split()) {
      if (cholesky->xtype == CHOLMOD_PATTERN) {  // the values CHOLMOD's factorisation would allocate
        cholesky->x = cholmod_malloc(cholesky->xsize, sizeof(double), &common);
        if (!cholesky->x) throw std::runtime_error("out of memory for the factor's " + std::to_string(cholesky->xsize) + " entries");
        cholesky->xtype = CHOLMOD_REAL;
        cholesky->is_ll = 1;
      }
      omp_set_max_active_levels(1);  // the pieces' team
      ok = tree->factorize(A, static_cast<double*>(cholesky->x), team);
      factored = A;
      cholesky->minor = ok ? cholesky->n : 0;
      common.status = CHOLMOD_OK;
    } else {
      blas_threads(team);  // the solves left it at one
      cholmod_factorize(&s, cholesky, &common);
    }
    omp_set_max_active_levels(levels);
    blas_threads(1);  // before blas_rest: OpenBLAS's setter starts a stopped pool at its count
    blas_rest();
    stats.factorize_seconds += seconds_since(t1);  // counted whether or not it succeeds
    ++stats.factorizations;
    if (!ok || common.status != CHOLMOD_OK || cholesky->minor != cholesky->n) return false;
    stats.factor_nonzeros = common.lnz;
    stats.used = split() ? "supernodal LL^T, " + std::to_string(tree->pieces()) + " subtrees at once" : "supernodal LL^T";
    active = cholesky;
    negative = 0;
    return true;
  }

  SolveStatus solve(const std::vector<double>& b, std::vector<double>& out) {
    const auto t0 = std::chrono::steady_clock::now();
    const auto fail = [&](SolveStatus why) {
      out.assign(b.size(), std::numeric_limits<double>::quiet_NaN());
      return why;
    };
    if (mumps) {
      if (!mumps->factorised()) return fail(SolveStatus::no_factor);
      if (!mumps->solve(b, out)) return fail(SolveStatus::failed);
    } else if (options.backend == Backend::eigen) {
      if (!eigen_factored) return fail(SolveStatus::no_factor);
      const Eigen::Map<const Eigen::VectorXd> B(b.data(), static_cast<Eigen::Index>(b.size()));
      out.resize(b.size());
      Eigen::Map<Eigen::VectorXd>(out.data(), static_cast<Eigen::Index>(out.size())) = eigen.solve(B);
    } else if (active && active == cholesky && split()) {
      tree->solve(static_cast<const double*>(cholesky->x), b, out, phase_threads());
    } else {
      if (!active) return fail(SolveStatus::no_factor);
      cholmod_dense B{};
      B.nrow = B.nzmax = B.d = b.size();
      B.ncol = 1;
      B.x = const_cast<double*>(b.data());
      B.xtype = CHOLMOD_REAL;
      B.dtype = CHOLMOD_DOUBLE;
      // One thread (see blas_threads), until the next factorisation: setting it back here would start
      // OpenBLAS's pool again after each solve, to spin beside the other threads (see blas_rest).
      if (active->is_super && threads().used > 1) blas_threads(1);
      const bool solved = cholmod_solve2(CHOLMOD_A, active, &B, nullptr, &x, nullptr, &y, &e, &common);
      if (!solved || !x || x->nrow != b.size()) return fail(SolveStatus::failed);
      const double* xs = static_cast<const double*>(x->x);
      out.assign(xs, xs + b.size());
    }
    stats.solve_seconds += seconds_since(t0);
    ++stats.solves;
    return SolveStatus::ok;
  }

  void make_single() {
    const std::size_t size = static_cast<const int*>(cholesky->px)[cholesky->nsuper];
    if (size != single_size) single.reset(new float[size]), single_size = size;
    lagrain_pages_cool();  // the factor and this copy are made: what was warmed and is left goes back
    tree->to_single(static_cast<const double*>(cholesky->x), single.get(), split() ? phase_threads() : 1);
  }
  // Keeps the copy if |miss| <= single_precision_check |b| (2-norms), miss what A x_single leaves of b.
  void judge_single(const std::vector<double>& miss, const std::vector<double>& b) {
    double m = 0, size = 0;
    for (std::size_t i = 0; i < b.size(); ++i) m += miss[i] * miss[i], size += b[i] * b[i];
    constexpr double check = SparseSolver::single_precision_check;
    single_state = m <= check * check * size ? Single::accurate : Single::inaccurate;
    if (single_state == Single::inaccurate) {
      ++stats.single_declined;
      single.reset(), single_size = 0;
    }
  }
  // A factor on subtrees keeps the matrix it factorised (factored): its first preconditioner
  // solve is the single-precision one, checked by A x_single - b itself, with no exact solve (at
  // 10^6 grains that and L L^T's product took 1.7 s a factorisation); exact only if it fails.
  SolveStatus first_split(const std::vector<double>& b, std::vector<double>& out) {
    const auto t0 = std::chrono::steady_clock::now();
    make_single();
    single_solve(b, out);
    std::vector<double> miss(b.size());
    factored.multiply(out.data(), miss.data());
    for (std::size_t i = 0; i < b.size(); ++i) miss[i] -= b[i];
    judge_single(miss, b);
    stats.solve_seconds += seconds_since(t0);
    if (single_state == Single::inaccurate) return solve(b, out);
    ++stats.solves;
    ++stats.single_solves;
    return SolveStatus::ok;
  }

  // x = (L L^T)^-1 b through the single-precision copy.
  void single_solve(const std::vector<double>& b, std::vector<double>& out) {
    tree->solve(single.get(), b, out, split() ? phase_threads() : 1);
  }

  SolveStatus precondition(const std::vector<double>& b, std::vector<double>& out) {
    if (mumps || options.backend == Backend::eigen || !active || active != cholesky || !cholesky->is_super ||
        single_state == Single::inaccurate)
      return solve(b, out);
    if (single_state == Single::untried && split()) return first_split(b, out);
    if (single_state == Single::untried) {
      // The first vector is solved exactly, and the copy is kept only if, on it, A x_single = b
      // holds to within single_precision_check: what GMRES needs (it applies K P^-1, and this
      // measures P P_single^-1 - I), and what round-off in single precision loses as K's condition
      // number grows (a flat branch, a fold near). The difference of the two solutions would not
      // do: near a singular K both are dominated by its soft mode, and agree in it.
      const SolveStatus st = solve(b, out);
      if (st != SolveStatus::ok) return st;
      const auto t0 = std::chrono::steady_clock::now();
      const double* Lx = static_cast<const double*>(cholesky->x);
      make_single();
      std::vector<double> check;
      single_solve(b, check);
      const int* perm = static_cast<const int*>(cholesky->Perm);
      const std::size_t n = b.size();
      std::vector<double> e(n), z;
      for (std::size_t i = 0; i < n; ++i) e[i] = check[perm[i]] - out[perm[i]];
      tree->product(Lx, e, z);  // A (x_single - x)
      judge_single(z, b);
      stats.solve_seconds += seconds_since(t0);
      return SolveStatus::ok;
    }
    const auto t0 = std::chrono::steady_clock::now();
    single_solve(b, out);
    stats.solve_seconds += seconds_since(t0);
    ++stats.solves;
    ++stats.single_solves;
    return SolveStatus::ok;
  }
};

SparseSolver::SparseSolver(SolverOptions options) {
  options.validate();
  impl_ = std::make_unique<Impl>(options);
}
SparseSolver::~SparseSolver() = default;
FactorStatus SparseSolver::factorize(const SymmetricMatrix& A) { return impl_->factorize(A); }
FactorStatus SparseSolver::factorize_definite(const SymmetricMatrix& A) { return impl_->factorize_definite(A); }
void SparseSolver::new_pattern() {
  impl_->tree.reset();
  cholmod_free_factor(&impl_->cholesky, &impl_->common);
  cholmod_free_factor(&impl_->ldlt, &impl_->common);
  impl_->active = nullptr;
  impl_->single_state = Impl::Single::untried;
  impl_->eigen_analysed = impl_->eigen_factored = false;
  if (impl_->mumps) impl_->mumps->new_pattern();
}
int SparseSolver::negative_eigenvalues() const { return impl_->negative; }
SolveStatus SparseSolver::solve(const std::vector<double>& b, std::vector<double>& x) { return impl_->solve(b, x); }
SolveStatus SparseSolver::precondition(const std::vector<double>& b, std::vector<double>& x) {
  return impl_->precondition(b, x);
}
const SolverStats& SparseSolver::stats() const { return impl_->stats; }

}  // namespace lagrain::linalg

// lagrain.linalg, the mumps backend: MUMPS's multifrontal LDL^T (SYM = 2, threshold pivoting with
// 1x1 and 2x2 pivots) of the matrix centralised on rank 0, factorised by every rank of the run.
// Each call on rank 0 is preceded by a command, so the serving ranks make the same collective call.
// The inertia is MUMPS's own: INFOG(12) negative pivots, exact because the root front is factorised
// without ScaLAPACK (ICNTL(13) = 1, ScaLAPACK does not count them), and INFOG(28) null pivots
// (ICNTL(24) = 1): a singular K gives `singular`, its clearly negative pivots counted.
module;
#include <dmumps_c.h>
#include <chrono>
#include <cstddef>
#include <limits>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>
module lagrain.linalg;
import :mumps;

namespace lagrain::linalg {

namespace {

constexpr int kJobInit = -1, kJobEnd = -2, kJobAnalyse = 1, kJobFactorise = 2, kJobSolve = 3;
// INFOG(1) of a workspace MUMPS estimated too small: factorise again with a larger ICNTL(14).
constexpr int kWorkspaceErrors[] = {-8, -9, -11, -12, -14, -15, -17, -20};
constexpr int kWorkspaceRetries = 6;

int& icntl(DMUMPS_STRUC_C& id, int i) { return id.icntl[i - 1]; }
int infog(const DMUMPS_STRUC_C& id, int i) { return id.infog[i - 1]; }

// The instance on every rank of `comm` (the same call everywhere: MUMPS's initialisation is collective).
void call(DMUMPS_STRUC_C& id, int job) {
  id.job = job;
  static const auto dmumps = reinterpret_cast<decltype(&dmumps_c)>(mpi_symbol("dmumps_c"));  // loaded on first use
  dmumps(&id);
}

void initialise(DMUMPS_STRUC_C& id, int comm) {
  id.comm_fortran = comm;
  id.par = 1;  // the host factorises too
  id.sym = 2;  // symmetric, not necessarily positive definite
  call(id, kJobInit);
  if (infog(id, 1) < 0) throw std::runtime_error("MUMPS initialisation failed (INFOG(1) = " + std::to_string(infog(id, 1)) + ")");
  for (int i = 1; i <= 4; ++i) icntl(id, i) = 0;  // no messages: errors come back as statuses
  icntl(id, 5) = 0;    // assembled matrix
  icntl(id, 18) = 0;   // centralised on the host
  icntl(id, 13) = 1;   // no ScaLAPACK on the root front: INFOG(12) counts every negative pivot
  icntl(id, 24) = 1;   // null pivot detection: INFOG(28)
}


std::map<int, std::unique_ptr<DMUMPS_STRUC_C>> served;  // serving ranks: rank 0's instances by number
int instances = 0;                                       // rank 0: instances numbered so far

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

void serve_mumps(const Command& c) {
  if (c.op == Op::create) {
    auto id = std::make_unique<DMUMPS_STRUC_C>();
    initialise(*id, world_handle());
    served[c.instance] = std::move(id);
    return;
  }
  const auto it = served.find(c.instance);
  if (it == served.end()) throw std::runtime_error("MUMPS command for an unknown instance " + std::to_string(c.instance));
  DMUMPS_STRUC_C& id = *it->second;
  switch (c.op) {
    case Op::analyse: return call(id, kJobAnalyse);
    case Op::factorise: return call(id, kJobFactorise);
    case Op::solve: return call(id, kJobSolve);
    case Op::destroy:
      call(id, kJobEnd);
      served.erase(it);
      return;
    default: return;
  }
}

struct Mumps::State {
  DMUMPS_STRUC_C id{};
  int instance = 0;  // its number on the serving ranks; 0: this process alone
  bool analysed = false, factorised = false;
  std::vector<int> irn, jcn;  // 1-based coordinates of the upper triangle
  std::vector<double> x;

  // The same call on every rank of the instance.
  void run(Op op, int job) {
    if (instance) send({op, instance, 0});
    call(id, job);
  }
};

Mumps::Mumps(const SolverOptions& options) : s_(std::make_unique<State>()) {
  const Ranks r = start_mpi();
  if (r.rank != 0) throw std::logic_error("a MUMPS solver is driven from rank 0 only");
  const bool spread = options.ranks != 1 && r.size > 1;
  if (spread) {
    s_->instance = ++instances;
    send({Op::create, s_->instance, 0});
  }
  initialise(s_->id, spread ? world_handle() : self_handle());
  // A pivot is null when |d| <= CNTL(3) ||A||: the CHOLMOD backend's relative zero_pivot.
  s_->id.cntl[2] = options.zero_pivot;
}

Mumps::~Mumps() { s_->run(Op::destroy, kJobEnd); }

void Mumps::new_pattern() { s_->analysed = s_->factorised = false; }

FactorStatus Mumps::factorize(const SymmetricMatrix& A, SolverStats& stats, int& negative) {
  DMUMPS_STRUC_C& id = s_->id;
  id.a = const_cast<double*>(A.values.data());
  if (!s_->analysed) {
    const auto t0 = std::chrono::steady_clock::now();
    s_->irn.resize(A.values.size());
    s_->jcn.resize(A.values.size());
    for (int j = 0; j < A.n; ++j)
      for (int p = A.colptr[j]; p < A.colptr[j + 1]; ++p) s_->irn[p] = A.rowind[p] + 1, s_->jcn[p] = j + 1;
    id.n = A.n;
    id.nnz = static_cast<MUMPS_INT8>(A.values.size());
    id.irn = s_->irn.data();
    id.jcn = s_->jcn.data();
    s_->run(Op::analyse, kJobAnalyse);
    stats.analyze_seconds += seconds_since(t0);
    ++stats.analyses;
    if (infog(id, 1) < 0) throw std::runtime_error("MUMPS analysis failed (INFOG(1) = " + std::to_string(infog(id, 1)) + ")");
    static const char* names[] = {"AMD", "given", "AMF", "SCOTCH", "PORD", "METIS", "QAMD"};
    stats.ordering = infog(id, 7) >= 0 && infog(id, 7) <= 6 ? std::string(names[infog(id, 7)]) + " (MUMPS)" : "other (MUMPS)";
    s_->analysed = true;
  }
  const auto t1 = std::chrono::steady_clock::now();
  for (int attempt = 0;; ++attempt) {
    s_->run(Op::factorise, kJobFactorise);
    bool workspace = false;
    for (const int e : kWorkspaceErrors) workspace = workspace || infog(id, 1) == e;
    if (!workspace || attempt == kWorkspaceRetries) break;
    icntl(id, 14) = icntl(id, 14) * 2 + 20;  // percent of MUMPS's estimate added to the workspace
  }
  stats.factorize_seconds += seconds_since(t1);
  ++stats.factorizations;
  stats.used = "MUMPS LDL^T";
  s_->factorised = false;
  if (infog(id, 1) == -10) {  // numerically singular past the null pivot detection
    negative = 0;
    return FactorStatus::singular;
  }
  if (infog(id, 1) < 0)
    throw std::runtime_error("MUMPS factorisation failed (INFOG(1) = " + std::to_string(infog(id, 1)) +
                             ", INFOG(2) = " + std::to_string(infog(id, 2)) + ")");
  s_->factorised = true;
  // INFOG(29): entries of the factors; negative means millions of them.
  stats.factor_nonzeros = infog(id, 29) >= 0 ? infog(id, 29) : -1e6 * infog(id, 29);
  negative = infog(id, 12);
  if (infog(id, 28) > 0) return FactorStatus::singular;
  return negative == 0 ? FactorStatus::positive_definite : FactorStatus::indefinite;
}

bool Mumps::factorised() const { return s_->factorised; }

bool Mumps::solve(const std::vector<double>& b, std::vector<double>& x) {
  if (!s_->factorised) return false;
  DMUMPS_STRUC_C& id = s_->id;
  x = b;
  id.rhs = x.data();
  id.nrhs = 1;
  id.lrhs = id.n;
  s_->run(Op::solve, kJobSolve);
  if (infog(id, 1) < 0) {
    x.assign(b.size(), std::numeric_limits<double>::quiet_NaN());
    return false;
  }
  return true;
}

}  // namespace lagrain::linalg

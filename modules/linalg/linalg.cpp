// lagrain.linalg implementation: the matrix product, the dense check, options and statistics.
module;
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>
module lagrain.linalg;
import :mumps;

namespace lagrain::linalg {

const char* backend_name(Backend b) {
  return b == Backend::automatic    ? "cholmod-automatic"
         : b == Backend::supernodal ? "cholmod-supernodal"
         : b == Backend::simplicial ? "cholmod-simplicial"
         : b == Backend::eigen      ? "eigen-ldlt"
                                    : "mumps";
}

void SolverOptions::validate() const {
  if (backend < Backend::automatic || backend > Backend::mumps) throw options::OptionError("solver.backend", "unknown backend");
  if (backend == Backend::mumps && !mumps_built())
    throw options::OptionError("solver.backend", "\"mumps\" asked for, but this lagrain was built without MUMPS "
                                                 "(install libmumps-dev and libopenmpi-dev, then tools/setup)");
  options::check_number("solver.zero_pivot", zero_pivot, options::between(0, 1, true, true));
  options::check_integer("solver.ranks", ranks, options::between(0, 1));
  options::check_number("solver.split_entries", split_entries, options::at_least(0));
}

std::string describe(const SolverOptions& o) {
  if (o.backend != Backend::mumps) return std::string("CHOLMOD (") + backend_name(o.backend) + ")";
  const int n = o.ranks == 1 ? 1 : std::max(ranks().size, 1);
  return "MUMPS on " + std::to_string(n) + (n == 1 ? " rank" : " ranks");
}

int launched_ranks() {
  // Open MPI's mpirun, MPICH's and Intel's hydra and Slurm's PMI, PMIx.
  for (const char* name : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE", "MV2_COMM_WORLD_SIZE"})
    if (const char* v = std::getenv(name); v && std::atoi(v) > 0) return std::atoi(v);
  return 1;
}

double own_peak_mib(bool reset) {
  if (reset) {  // "5" to clear_refs starts the peak (VmHWM) again from the current size (Linux 4.0)
    if (std::FILE* f = std::fopen("/proc/self/clear_refs", "w")) std::fputs("5", f), std::fclose(f);
  }
  std::FILE* f = std::fopen("/proc/self/status", "r");
  if (!f) return NAN;
  char line[256];
  double kib = NAN;
  while (std::fgets(line, sizeof line, f))
    if (std::sscanf(line, "VmHWM: %lf kB", &kib) == 1) break;
  std::fclose(f);
  return kib / 1024;
}

void SolverStats::add(const SolverStats& o) {
  analyze_seconds += o.analyze_seconds, factorize_seconds += o.factorize_seconds, solve_seconds += o.solve_seconds;
  analyses += o.analyses, factorizations += o.factorizations, solves += o.solves, fallbacks += o.fallbacks;
  single_solves += o.single_solves, single_declined += o.single_declined;
  trimmed_factorizations += o.trimmed_factorizations;
  factor_nonzeros = o.factor_nonzeros, ordering = o.ordering, used = o.used;
}

void SymmetricMatrix::multiply(const double* x, double* y) const {
  std::fill(y, y + n, 0.0);
  // Columns from..to, their terms in rows below `split` into above[row - low] (none when split is 0).
  const auto columns = [&](int from, int to, int split, int low, double* above) {
    for (int j = from; j < to; ++j)
      for (int p = colptr[j]; p < colptr[j + 1]; ++p) {
        const int i = rowind[p];
        (i >= split ? y[i] : above[i - low]) += values[p] * x[j];
        if (i != j) y[j] += values[p] * x[i];
      }
  };
  // From 5 10^5 rows (GMRES's product at 10^6 grains: 60 of 30 ms each) the columns in two halves
  // at once, the second half's terms above its first column summed apart and added after: always
  // so, whatever the threads, so the bits do not depend on them.
  constexpr int kHalves = 500000;
  if (n < kHalves) return columns(0, n, 0, 0, nullptr);
  const int m = n / 2;
  int low = m;  // the highest row the second half reaches below m
  for (int j = m; j < n; ++j)
    if (colptr[j] < colptr[j + 1]) low = std::min(low, rowind[colptr[j]]);
  std::vector<double> above(m - low, 0.0);
#pragma omp parallel sections num_threads(phase_threads() > 1 ? 2 : 1)
  {
#pragma omp section
    columns(0, m, 0, 0, nullptr);
#pragma omp section
    columns(m, n, m, low, above.data());
  }
  for (int i = low; i < m; ++i) y[i] += above[i - low];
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

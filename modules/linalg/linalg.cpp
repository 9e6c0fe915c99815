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
  for (int j = 0; j < n; ++j)
    for (int p = colptr[j]; p < colptr[j + 1]; ++p) {
      const int i = rowind[p];
      y[i] += values[p] * x[j];
      if (i != j) y[j] += values[p] * x[i];
    }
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

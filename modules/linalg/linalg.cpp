// lagrain.linalg implementation: the matrix product, the dense check, options and statistics.
module;
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <string>
#include <vector>
module lagrain.linalg;

namespace lagrain::linalg {

const char* backend_name(Backend b) {
  return b == Backend::automatic    ? "cholmod-automatic"
         : b == Backend::supernodal ? "cholmod-supernodal"
         : b == Backend::simplicial ? "cholmod-simplicial"
                                    : "eigen-ldlt";
}

void SolverOptions::validate() const {
  if (backend < Backend::automatic || backend > Backend::eigen) throw options::OptionError("solver.backend", "unknown backend");
  options::check_number("solver.zero_pivot", zero_pivot, options::between(0, 1, true, true));
}

void SolverStats::add(const SolverStats& o) {
  analyze_seconds += o.analyze_seconds, factorize_seconds += o.factorize_seconds, solve_seconds += o.solve_seconds;
  analyses += o.analyses, factorizations += o.factorizations, solves += o.solves, fallbacks += o.fallbacks;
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

// lagrain.linalg's GMRES: Arnoldi with modified Gram-Schmidt, Givens rotations for the small
// least-squares problem, the preconditioned directions kept (no extra preconditioner application
// to form x at a restart).
module;
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>
module lagrain.linalg;

namespace lagrain::linalg {

const char* krylov_status_name(KrylovStatus s) {
  switch (s) {
    case KrylovStatus::converged: return "converged";
    case KrylovStatus::iteration_limit: return "iteration limit";
    case KrylovStatus::stalled: return "stalled";
    default: return "not finite";
  }
}

namespace {
bool finite(const std::vector<double>& v) {
  for (const double c : v)
    if (!std::isfinite(c)) return false;
  return true;
}
}  // namespace

KrylovResult gmres(const Operator& A, const Operator& M, const std::vector<double>& b, std::vector<double>& x,
                   const KrylovOptions& o) {
  const std::size_t n = b.size();
  x.assign(n, 0.0);
  KrylovResult result;
  const double bnorm = norm(b);
  if (!std::isfinite(bnorm)) return result;
  result.status = KrylovStatus::converged;
  if (bnorm == 0) return result;
  const double target = o.tolerance * bnorm;
  const int m = std::max(1, o.restart);
  std::vector<std::vector<double>> V, Z;  // Arnoldi basis; preconditioned directions M^-1 v
  std::vector<std::vector<double>> H(m + 1, std::vector<double>(m, 0.0));
  std::vector<double> cs(m), sn(m), g(m + 1), r = b, w;
  std::vector<double> history;  // residual after each iteration (stall test)
  double beta = bnorm;
  for (;;) {
    V.assign(1, r);
    for (double& c : V[0]) c /= beta;
    Z.clear();
    std::fill(g.begin(), g.end(), 0.0);
    g[0] = beta;
    int k = 0;
    double res = beta;
    bool stop = false;
    for (int j = 0; j < m; ++j) {
      Z.emplace_back();
      M(V[j], Z[j]);
      A(Z[j], w);
      if (!finite(Z[j]) || !finite(w)) {
        result.status = KrylovStatus::not_finite;
        return result;
      }
      for (int i = 0; i <= j; ++i) {  // modified Gram-Schmidt
        H[i][j] = dot(w, V[i]);
        for (std::size_t f = 0; f < n; ++f) w[f] -= H[i][j] * V[i][f];
      }
      H[j + 1][j] = norm(w);
      for (int i = 0; i < j; ++i) {  // the earlier rotations on the new column
        const double t = cs[i] * H[i][j] + sn[i] * H[i + 1][j];
        H[i + 1][j] = -sn[i] * H[i][j] + cs[i] * H[i + 1][j];
        H[i][j] = t;
      }
      const double d = std::hypot(H[j][j], H[j + 1][j]);
      cs[j] = d == 0 ? 1 : H[j][j] / d;
      sn[j] = d == 0 ? 0 : H[j + 1][j] / d;
      const double lucky = H[j + 1][j];
      H[j][j] = d;
      H[j + 1][j] = 0;
      g[j + 1] = -sn[j] * g[j];
      g[j] *= cs[j];
      res = std::abs(g[j + 1]);
      k = j + 1;
      ++result.iterations;
      history.push_back(res);
      const int h = static_cast<int>(history.size());
      if (res <= target) break;
      if (lucky == 0) {  // the Krylov space is invariant: x is the best there is (A M^-1 singular)
        result.status = KrylovStatus::stalled, stop = true;
        break;
      }
      if (result.iterations >= o.max_iterations) {
        result.status = KrylovStatus::iteration_limit, stop = true;
        break;
      }
      if (h > o.stall_window && res > o.stall_factor * history[h - 1 - o.stall_window]) {
        result.status = KrylovStatus::stalled, stop = true;
        break;
      }
      V.push_back(w);
      for (double& c : V.back()) c /= lucky;
    }
    // y = H^-1 g (upper triangular k x k), x += Z y.
    std::vector<double> y(k);
    for (int i = k - 1; i >= 0; --i) {
      double s = g[i];
      for (int j = i + 1; j < k; ++j) s -= H[i][j] * y[j];
      y[i] = H[i][i] == 0 ? 0 : s / H[i][i];
    }
    for (int j = 0; j < k; ++j)
      for (std::size_t f = 0; f < n; ++f) x[f] += y[j] * Z[j][f];
    result.residual = res / bnorm;
    if (stop || res <= target) return result;
    // Restart from the true residual.
    A(x, w);
    for (std::size_t f = 0; f < n; ++f) r[f] = b[f] - w[f];
    beta = norm(r);
    result.residual = beta / bnorm;
    if (!std::isfinite(beta)) {
      result.status = KrylovStatus::not_finite;
      return result;
    }
    if (beta <= target) return result;
    if (result.iterations >= o.max_iterations) {
      result.status = KrylovStatus::iteration_limit;
      return result;
    }
  }
}

}  // namespace lagrain::linalg

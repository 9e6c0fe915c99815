// The predictor's tangent: the bordered (Keller pseudo-arclength) system
//   [K_ff, dr/dlambda; t0_u^T W, psi^2 t0_lambda] [t; t_lambda] = [0; 1],
// solved by block elimination on the factorisation the step already has and refined against K_ff,
// so that it is well defined at folds and along flat branches and t . t0 = 1 > 0 by construction.
// Where K_ff is singular to working precision, a factorisation of K_ff + shift I stands in for it
// and the refinement against the true K_ff removes the shift's error (the bordered matrix is
// regular at a fold and on a branch).
module;
#include <algorithm>
#include <cmath>
#include <vector>
module lagrain.continuation;
import :tracer;
import lagrain.linalg;

namespace lagrain::continuation {

namespace {
// Refinement sweeps stop once the bordered residual is this small relative to its terms.
constexpr double bordered_residual = 1e-14;
// The fallback (shifted) factorisation needs more sweeps than an exact one.
constexpr int fallback_refinements = 30;
}  // namespace

bool Tracer::bordered_solve(linalg::SparseSolver& solver, const std::vector<double>& c, double d,
                            std::vector<double>& z, double& zl) {
  const int nf = m_.free();
  const auto& K = asm_->matrix();
  const auto& rl = ev_.dr_dlambda;
  std::vector<double> v, y, rhs(nf), Kz(nf);
  for (int f = 0; f < nf; ++f) rhs[f] = -rl[f];
  solver.solve(rhs, v);  // v = -K^-1 dr/dlambda: the tangent's direction off folds
  const bool exact = &solver == solver_.get();
  if (exact && evaluations_ == factor_evaluation_)  // at the factor's own state: the next corrector's border
    border_ = v, border_factor_ = factor_count_;
  const double den = wdot(c, v) + d;
  if (!std::isfinite(den) || den == 0) return false;
  z = v;  // block elimination: z = v / den, zl = 1 / den
  for (double& x : z) x /= den;
  zl = 1 / den;
  const int sweeps = exact ? tangent_refinements : fallback_refinements;
  bool converged = false;
  for (int sweep = 0;; ++sweep) {
    K.multiply(z.data(), Kz.data());
    double size = 0, miss = 0;
    for (int f = 0; f < nf; ++f) {
      rhs[f] = -(Kz[f] + rl[f] * zl);
      size = std::max({size, std::abs(Kz[f]), std::abs(rl[f] * zl)});
      miss = std::max(miss, std::abs(rhs[f]));
    }
    const double re = 1 - (wdot(c, z) + d * zl);
    if (miss <= bordered_residual * size && std::abs(re) <= bordered_residual) {
      converged = true;
      break;
    }
    if (sweep == sweeps) break;
    solver.solve(rhs, y);  // the correction by the same block elimination
    const double dzl = (re - wdot(c, y)) / den;
    for (int f = 0; f < nf; ++f) z[f] += y[f] + dzl * v[f];
    zl += dzl;
  }
  for (const double x : z)
    if (!std::isfinite(x)) return false;
  // A shifted factor must have been mended by the refinement (a true mechanism never is).
  return std::isfinite(zl) && (exact || converged);
}

Tangent Tracer::bordered_tangent(const Tangent& t0, bool singular) {
  if (m_.free() == 0) return t0;
  std::vector<double> z;
  double zl = 0;
  bool ok = false;
  if (!singular) {
    ok = bordered_solve(*solver_, t0.u, psi2_ * t0.lambda, z, zl);
  } else {
    linalg::SymmetricMatrix shifted = asm_->matrix();
    double big = 0;
    for (int j = 0; j < shifted.n; ++j) big = std::max(big, std::abs(shifted.values[shifted.colptr[j + 1] - 1]));
    for (int j = 0; j < shifted.n; ++j) shifted.values[shifted.colptr[j + 1] - 1] += singular_shift * big;  // diagonal: last in its column
    linalg::SparseSolver fallback(solver_options(o_));
    ok = fallback.factorize(shifted) != linalg::FactorStatus::singular &&
         bordered_solve(fallback, t0.u, psi2_ * t0.lambda, z, zl);
  }
  return ok ? normalised({std::move(z), zl}) : t0;
}

void Tracer::oriented_tangent(Solved& s, const Tangent& t0) { s.t = bordered_tangent(t0, s.singular); }

}  // namespace lagrain::continuation

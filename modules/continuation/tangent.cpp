// The predictor's tangent: the bordered (Keller pseudo-arclength) system
//   [K_ff, dr/dlambda; t0_u^T W, psi^2 t0_lambda] [t; t_lambda] = [0; 1],
// solved by block elimination on the factorisation the step already has and refined against K_ff,
// so that it is well defined at folds and along flat branches and t . t0 = 1 > 0 by construction.
// Where K_ff is singular to working precision, a factorisation of K_ff + shift I stands in for it
// and the refinement against the true K_ff removes the shift's error (the bordered matrix is
// regular at a fold and on a branch).
module;
#include <memory>
#include <algorithm>
#include <cmath>
#include <iterator>
#include <vector>
module lagrain.continuation;
import :tracer;
import lagrain.linalg;
import lagrain.assembly;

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
  // Friction: the tangent of the Jacobian K_ff + U V^T (a slipping grain's K_ff alone lets it slide).
  if (exact) add_couplings({&v});
  const double den = wdot(c, v) + d;
  if (!std::isfinite(den) || den == 0) return false;
  z = v;  // block elimination: z = v / den, zl = 1 / den
  for (double& x : z) x /= den;
  zl = 1 / den;
  const int sweeps = exact ? tangent_refinements : fallback_refinements;
  bool converged = false;
  for (int sweep = 0;; ++sweep) {
    K.multiply(z.data(), Kz.data());
    if (exact) multiply_couplings(z, Kz);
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
    if (exact) add_couplings({&y});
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

// A state reached by a jump (failures settled, a descent) starts a branch of its own: where it is
// stable, the load goes on towards lambda_end (along the old tangent it may unload instead, since
// the failed pairs' grains moved the other way).
void Tracer::toward_end(Solved& s) {
  if (s.negative == 0 && s.t.lambda * dir_ < 0) flip(s.t);
}

// Across a kink of contact the old tangent cannot orient the new one: the grains a contact stops (or
// frees) move most of it. A stable state goes on towards lambda_end, as its load asks (a strict
// minimum persists under more load). An unstable one goes on along the piece of the new contact set
// that leaves the kink: a contact that closed within the step keeps closing along it, one that opened
// keeps opening (the other orientation runs back into the old set's domain, where Newton chatters).
void Tracer::orient_at_kink(const Solved& s0, Solved& s1) {
  if (s1.negative == 0) return toward_end(s1);
  const auto before = assembly::active_contacts(m_, s0.x.u), after = assembly::active_contacts(m_, s1.x.u);
  std::vector<double> v(m_.dofs(), 0.0);  // d u / d s along s1's tangent, every unknown
  for (int f = 0; f < m_.free(); ++f) v[m_.free_dofs[f]] = s1.t.u[f];
  for (std::size_t k = 0; k < m_.prescribed_dofs.size(); ++k) v[m_.prescribed_dofs[k]] = s1.t.lambda * m_.ubar[k];
  const auto closing = [&](const assembly::Contact& c) {  // d overlap / d s, relative to r_i + r_j
    const auto& gi = m_.grains[c.i];
    const auto& gj = m_.grains[c.j];
    const double dx = gj.x + s1.x.u[3 * c.j] - gi.x - s1.x.u[3 * c.i], dy = gj.y + s1.x.u[3 * c.j + 1] - gi.y - s1.x.u[3 * c.i + 1];
    const double d = std::hypot(dx, dy);
    return -(dx * (v[3 * c.j] - v[3 * c.i]) + dy * (v[3 * c.j + 1] - v[3 * c.i + 1])) / (d * (gi.radius + gj.radius));
  };
  const auto less = [](const assembly::Contact& a, const assembly::Contact& b) { return a.i != b.i ? a.i < b.i : a.j < b.j; };
  double vote = 0;  // > 0: the new contacts close and the lost ones open along s1.t
  std::vector<assembly::Contact> changed;
  std::set_difference(after.begin(), after.end(), before.begin(), before.end(), std::back_inserter(changed), less);
  for (const auto& c : changed) vote += closing(c);
  changed.clear();
  std::set_difference(before.begin(), before.end(), after.begin(), after.end(), std::back_inserter(changed), less);
  for (const auto& c : changed) vote -= closing(c);
  if (vote < 0) flip(s1.t);
}

}  // namespace lagrain::continuation

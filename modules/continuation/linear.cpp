// The corrector's linear systems (issue 12). Direct: a factorisation of K_ff per Newton iteration.
// Krylov: GMRES preconditioned by the factorisation solver_ holds (that of the last converged state:
// K_ff changes little within a step), refactorising only when GMRES needs more than
// krylov_max_iterations or stalls; for Riks GMRES runs on the bordered matrix (regular at a fold,
// where K_ff is not), preconditioned by block elimination with the old factor.
module;
#include <memory>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>
module lagrain.continuation;
import :tracer;
import lagrain.linalg;

namespace lagrain::continuation {

const char* refactor_name(Refactor r) {
  static const char* names[refactor_kinds] = {"reference state", "equilibrium",  "newton iteration",
                                              "no factor",       "krylov limit", "krylov stalled",
                                              "contact changed", "pair failed",  "bifurcation mode",
                                              "descent",         "locating"};
  return names[static_cast<int>(r)];
}

// The Newton update on the current factorisation: K du = -r, and for Riks du += dl v with
// K v = -dr/dlambda and dl keeping the update in the hyperplane normal to the plane.
// Friction's slipping contacts make the residual's Jacobian J = K_ff + U V^T (Assembler::couplings):
// each x = K_ff^-1 y given becomes J^-1 y = x - Z (I + V^T Z)^-1 V^T x with Z = K_ff^-1 U, two solves per
// slipping contact, so that Newton converges as fast across slip as across stick. Z and the LU of
// I + V^T Z serve every x of one factorisation and one evaluation (the tangent's refinement sweeps).
void Tracer::add_couplings(const std::vector<std::vector<double>*>& xs) {
  auto& w = woodbury_;
  if (w.factor != factor_count_ || w.evaluation != evaluations_) {
    w.factor = factor_count_, w.evaluation = evaluations_;
    w.cs.clear();
    for (const auto& c : asm_->couplings())
      if (c.slipping) w.cs.push_back(c);
    if (w.cs.size() > woodbury_limit) w.cs.clear();  // m solves and an m^3 LU: K_ff's update alone then
    const int m = static_cast<int>(w.cs.size()), nf = m_.free();
    w.held.assign(nf, 1);  // pinned rows are not in the system
    for (int f : asm_->pinned()) w.held[f] = 0;
    w.Z.assign(m, {});
    std::vector<double> col(nf);
    for (int c = 0; c < m; ++c) {
      std::fill(col.begin(), col.end(), 0.0);
      for (int a = 0; a < 6; ++a)
        if (w.cs[c].rows[a] >= 0 && w.held[w.cs[c].rows[a]]) col[w.cs[c].rows[a]] += w.cs[c].u[a];
      solver_->solve(col, w.Z[c]);
    }
    w.C.assign(static_cast<std::size_t>(m) * m, 0.0);
    for (int r = 0; r < m; ++r)
      for (int c = 0; c < m; ++c) w.C[r * m + c] = (r == c ? 1.0 : 0.0) + w.vdot(r, w.Z[c]);
    w.perm.assign(m, 0);  // LU with partial pivoting, once for every right-hand side
    w.regular = true;
    for (int k = 0; k < m && w.regular; ++k) {
      int p = k;
      for (int r = k + 1; r < m; ++r)
        if (std::abs(w.C[r * m + k]) > std::abs(w.C[p * m + k])) p = r;
      w.perm[k] = p;
      if (p != k)
        for (int c = 0; c < m; ++c) std::swap(w.C[k * m + c], w.C[p * m + c]);
      if (w.C[k * m + k] == 0) w.regular = false;  // singular: K_ff's update is left as it is
      for (int r = k + 1; r < m && w.regular; ++r) {
        const double l = w.C[r * m + k] /= w.C[k * m + k];
        for (int c = k + 1; c < m; ++c) w.C[r * m + c] -= l * w.C[k * m + c];
      }
    }
  }
  const int m = static_cast<int>(w.cs.size()), nf = m_.free();
  if (m == 0 || !w.regular) return;
  for (std::vector<double>* x : xs) {
    std::vector<double> y(m);
    for (int r = 0; r < m; ++r) y[r] = w.vdot(r, *x);
    for (int k = 0; k < m; ++k) {
      std::swap(y[k], y[w.perm[k]]);
      for (int r = k + 1; r < m; ++r) y[r] -= w.C[r * m + k] * y[k];
    }
    for (int k = m - 1; k >= 0; --k) {
      for (int c = k + 1; c < m; ++c) y[k] -= w.C[k * m + c] * y[c];
      y[k] /= w.C[k * m + k];
    }
    for (int c = 0; c < m; ++c)
      for (int f = 0; f < nf; ++f) (*x)[f] -= w.Z[c][f] * y[c];
  }
}

void Tracer::multiply_couplings(const std::vector<double>& in, std::vector<double>& out) const {
  const auto& cs = asm_->couplings();
  if (cs.empty()) return;
  const auto& pinned = asm_->pinned_mask();  // pinned rows are not in the system
  for (const auto& c : cs) {
    double w = 0;
    for (int b = 0; b < 4; ++b)
      if (c.cols[b] >= 0 && !pinned[c.cols[b]]) w += c.v[b] * in[c.cols[b]];
    for (int a = 0; a < 6; ++a)
      if (c.rows[a] >= 0 && !pinned[c.rows[a]]) out[c.rows[a]] += c.u[a] * w;
  }
}

void Tracer::direct_update(const Tangent* plane, double& dl) {
  rhs_.resize(ev_.residual.size());
  for (std::size_t f = 0; f < rhs_.size(); ++f) rhs_[f] = -ev_.residual[f];
  solver_->solve(rhs_, du_);
  dl = 0;
  if (!plane) add_couplings({&du_});
  if (plane) {
    auto v = velocity(ev_.dr_dlambda);
    add_couplings({&du_, &v});
    dl = -wdot(plane->u, du_) / (wdot(plane->u, v) + psi2_ * plane->lambda);
    for (std::size_t f = 0; f < du_.size(); ++f) du_[f] += dl * v[f];
  }
}

bool Tracer::newton_update(const Tangent* plane, double rel, double& dl) {
  if (o_.linear_solver == scene::LinearSolver::krylov && !direct_only_ && m_.free() > 0)
    return krylov_update(plane, rel, dl);
  if (factorize(direct_only_ ? Refactor::locate : Refactor::newton) == linalg::FactorStatus::singular) return false;
  direct_update(plane, dl);
  return true;
}

// Why GMRES on the old factor failed: what changed K_ff since it was made, else how GMRES ended.
Refactor Tracer::stale_reason(linalg::KrylovStatus status) const {
  if (factor_version_ != model_version_) return Refactor::failure;
  if (m_.contact && (ev_.contacts != factor_contacts_ || asm_->pin_version() != factor_pins_)) return Refactor::contact;
  return status == linalg::KrylovStatus::iteration_limit ? Refactor::krylov_limit : Refactor::krylov_stalled;
}

bool Tracer::krylov_update(const Tangent* plane, double rel, double& dl) {
  const int nf = m_.free();
  Refactor why = Refactor::no_factor;
  if (factored_) {
    const auto& K = asm_->matrix();
    const auto& rl = ev_.dr_dlambda;
    linalg::KrylovOptions ko;
    // Exact enough that the iterate is Newton's: near the solution the error it leaves (rel times
    // rel) is no more than Newton's own quadratic remainder, so the converged states agree too.
    ko.tolerance = std::min(o_.krylov_tolerance, rel);
    ko.max_iterations = o_.krylov_max_iterations;
    const int n = plane ? nf + 1 : nf;
    std::vector<double> b(n, 0.0), x, a;
    const std::vector<double>* v0 = nullptr;
    for (int f = 0; f < nf; ++f) b[f] = -ev_.residual[f];
    double den = 1;
    if (plane) {  // v0 = -P^-1 dr/dlambda once per factorisation, for the bordered block elimination
      v0 = &border();
      den = wdot(plane->u, *v0) + psi2_ * plane->lambda;
    }
    const double d = plane ? psi2_ * plane->lambda : 0;
    // y = [K, dr/dlambda; (W t_u)^T, psi^2 t_lambda] x (Riks), or K x.
    const linalg::Operator A = [&](const std::vector<double>& in, std::vector<double>& out) {
      out.resize(n);
      K.multiply(in.data(), out.data());
      multiply_couplings(in, out);  // friction: J = K + U V^T
      if (!plane) return;
      double c = d * in[nf];
      for (int f = 0; f < nf; ++f) out[f] += rl[f] * in[nf], c += weight_[f] * plane->u[f] * in[f];
      out[nf] = c;
    };
    // The same with the old factor P in place of K, inverted by block elimination.
    const linalg::Operator M = [&](const std::vector<double>& in, std::vector<double>& out) {
      if (!plane) {
        solver_->precondition(in, out);
        return;
      }
      std::vector<double> y(in.begin(), in.begin() + nf);
      solver_->precondition(y, a);
      const double zl = (in[nf] - wdot(plane->u, a)) / den;
      out.resize(n);
      for (int f = 0; f < nf; ++f) out[f] = a[f] + zl * (*v0)[f];
      out[nf] = zl;
    };
    linalg::KrylovResult res;
    if (std::isfinite(den) && den != 0) res = linalg::gmres(A, M, b, x, ko);
    ++summary_.krylov_solves;
    summary_.krylov_iterations += res.iterations;
    if (res.status == linalg::KrylovStatus::converged) {
      du_.assign(x.begin(), x.begin() + nf);
      dl = plane ? x[nf] : 0;
      return true;
    }
    why = stale_reason(res.status);
  }
  // The factor no longer serves: one of this iterate, which also serves the iterations after it.
  if (factorize(why) == linalg::FactorStatus::singular) return false;
  direct_update(plane, dl);
  return true;
}

}  // namespace lagrain::continuation

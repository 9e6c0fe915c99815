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
// each x = K_ff^-1 y given becomes J^-1 y = x - Z (I + V^T Z)^-1 V^T x with Z = K_ff^-1 U, one solve per
// slipping contact, so that Newton converges as fast across slip as across stick.
void Tracer::add_couplings(const std::vector<std::vector<double>*>& xs) {
  std::vector<assembly::Assembler::Coupling> cs;
  for (const auto& c : asm_->couplings())
    if (c.slipping) cs.push_back(c);
  if (cs.empty()) return;
  const int m = static_cast<int>(cs.size()), nf = m_.free();
  std::vector<char> held(nf, 1);  // pinned rows are not in the system
  for (int f : asm_->pinned()) held[f] = 0;
  std::vector<std::vector<double>> Z(m);
  std::vector<double> col(nf);
  for (int c = 0; c < m; ++c) {
    std::fill(col.begin(), col.end(), 0.0);
    for (int a = 0; a < 6; ++a)
      if (cs[c].rows[a] >= 0 && held[cs[c].rows[a]]) col[cs[c].rows[a]] += cs[c].u[a];
    solver_->solve(col, Z[c]);
  }
  const auto vdot = [&](int r, const std::vector<double>& z) {
    double sum = 0;
    for (int b = 0; b < 4; ++b)
      if (cs[r].cols[b] >= 0 && held[cs[r].cols[b]]) sum += cs[r].v[b] * z[cs[r].cols[b]];
    return sum;
  };
  std::vector<double> C(static_cast<std::size_t>(m) * m);
  for (int r = 0; r < m; ++r)
    for (int c = 0; c < m; ++c) C[r * m + c] = (r == c ? 1.0 : 0.0) + vdot(r, Z[c]);
  std::vector<int> perm(m);  // LU with partial pivoting, once for every right-hand side
  for (int k = 0; k < m; ++k) {
    int p = k;
    for (int r = k + 1; r < m; ++r)
      if (std::abs(C[r * m + k]) > std::abs(C[p * m + k])) p = r;
    perm[k] = p;
    if (p != k)
      for (int c = 0; c < m; ++c) std::swap(C[k * m + c], C[p * m + c]);
    if (C[k * m + k] == 0) return;  // singular: leave K_ff's update
    for (int r = k + 1; r < m; ++r) {
      const double l = C[r * m + k] /= C[k * m + k];
      for (int c = k + 1; c < m; ++c) C[r * m + c] -= l * C[k * m + c];
    }
  }
  for (std::vector<double>* x : xs) {
    std::vector<double> y(m);
    for (int r = 0; r < m; ++r) y[r] = vdot(r, *x);
    for (int k = 0; k < m; ++k) {
      std::swap(y[k], y[perm[k]]);
      for (int r = k + 1; r < m; ++r) y[r] -= C[r * m + k] * y[k];
    }
    for (int k = m - 1; k >= 0; --k) {
      for (int c = k + 1; c < m; ++c) y[k] -= C[k * m + c] * y[c];
      y[k] /= C[k * m + k];
    }
    for (int c = 0; c < m; ++c)
      for (int f = 0; f < nf; ++f) (*x)[f] -= Z[c][f] * y[c];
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
    const auto& cs = asm_->couplings();  // friction's slipping contacts: J = K + U V^T (add_couplings)
    std::vector<char> held(cs.empty() ? 0 : nf, 1);
    for (int f : cs.empty() ? std::vector<int>{} : asm_->pinned()) held[f] = 0;
    const linalg::Operator A = [&](const std::vector<double>& in, std::vector<double>& out) {
      out.resize(n);
      K.multiply(in.data(), out.data());
      for (const auto& c : cs) {
        double w = 0;
        for (int b = 0; b < 4; ++b)
          if (c.cols[b] >= 0 && held[c.cols[b]]) w += c.v[b] * in[c.cols[b]];
        for (int a = 0; a < 6; ++a)
          if (c.rows[a] >= 0 && held[c.rows[a]]) out[c.rows[a]] += c.u[a] * w;
      }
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

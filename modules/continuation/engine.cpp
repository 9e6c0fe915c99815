// The tracer's engine: the model's evaluation, the sparse factorisation and its inertia, the
// rotation-weighted arc-length metric, inverse iteration for the eigenvalue nearest zero, and the
// summary's closing figures.
module;
#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <string>
#include <utility>
#include <vector>
#include <fmt/format.h>
module lagrain.continuation;
import :tracer;
import lagrain.scene;
import lagrain.assembly;
import lagrain.linalg;

namespace lagrain::continuation {

Tracer::Tracer(const assembly::Model& model, const scene::PathOptions& options, const Observer& observer,
               const CheckpointSink& checkpoint)
    : m_(model), o_(options), observer_(observer), checkpoint_(checkpoint), riks_(options.method == scene::Method::riks),
      // With failure the path is the loading's: an unstable branch would fail pairs it never reaches.
      snapping_(riks_ && (options.unstable == scene::Unstable::snap ||
                          (options.unstable == scene::Unstable::automatic && !model.limits.empty()))),
      dir_(options.lambda_end > 0 ? 1 : -1), active_(model.pairs.size(), 1) {
  rebuild();
  summary_ = describe(m_, o_, asm_->colours(), riks_ ? "riks" : "newton");
}

// Assembler, solver and norm weights for the current free/prescribed split (again after pinning).
void Tracer::rebuild() {
  if (solver_) past_.add(solver_->stats());
  asm_ = std::make_unique<assembly::Assembler>(m_);
  asm_->set_pin_tolerance(0.1 * o_.tolerance);
  patterns_seen_ = asm_->patterns();
  solver_ = std::make_unique<linalg::SparseSolver>(solver_options(o_));
  factored_ = false;
  border_factor_ = -1;
  weight_ = free_weights(m_);
  mode_.clear();
}

// Evaluates residual, K_ff and dr/dlambda at x; false if anything is not finite.
bool Tracer::evaluate(Point& x) {
  const auto t = Clock::now();
  assembly::apply_prescribed(m_, x.lambda, x.u);
  asm_->set_friction(x.friction.get());
  asm_->evaluate(x.u, x.lambda, true, ev_);
  ++evaluations_;
  if (pin_reference_ && asm_->pinned_dofs() != *pin_reference_) pins_moved_ = true;
  summary_.assemble_seconds += std::chrono::duration<double>(Clock::now() - t).count();
  return std::isfinite(ev_.residual_norm) && std::isfinite(ev_.energy());
}

linalg::FactorStatus Tracer::factorize(Refactor why) { return factorize(asm_->matrix(), why); }

linalg::FactorStatus Tracer::factorize(const linalg::SymmetricMatrix& K, Refactor why, bool definite_only) {
  if (m_.free() == 0) {  // everything prescribed (an assembly failed to pieces): nothing to factorise
    negative_ = 0;
    return linalg::FactorStatus::positive_definite;
  }
  if (asm_->patterns() != patterns_seen_) {  // contact grew K_ff's pattern (issue 11)
    solver_->new_pattern();
    patterns_seen_ = asm_->patterns();
  }
  ++reasons_[static_cast<int>(why)];
  const auto s = definite_only ? solver_->factorize_definite(K) : solver_->factorize(K);
  ++factor_count_;
  factor_rl_ = ev_.dr_dlambda, factor_evaluation_ = evaluations_;  // for border()
  negative_ = solver_->negative_eigenvalues();
  factored_ = definite_only ? s == linalg::FactorStatus::positive_definite : s != linalg::FactorStatus::singular;
  factor_contacts_ = ev_.contacts, factor_version_ = model_version_, factor_pins_ = asm_->pin_version();
  return s;
}

double Tracer::wdot(const std::vector<double>& a, const std::vector<double>& b) const {
  double s = 0;
  for (std::size_t f = 0; f < a.size(); ++f) s += weight_[f] * a[f] * b[f];
  return s;
}

double Tracer::mdot(const Tangent& a, const Tangent& b) const { return wdot(a.u, b.u) + psi2_ * a.lambda * b.lambda; }

// du_f/dlambda on the current factorisation: K_ff v = -rl, rl a dr/dlambda.
std::vector<double> Tracer::velocity(const std::vector<double>& rl) {
  rhs_.resize(rl.size());
  for (std::size_t f = 0; f < rhs_.size(); ++f) rhs_[f] = -rl[f];
  std::vector<double> v;
  solver_->solve(rhs_, v);
  return v;
}

// The border of the Krylov corrector's preconditioner: -P^-1 dr/dlambda, both of the state the
// factor P was made at (the tangent's solve there leaves it: no solve of its own in the steady
// state). A function of that state alone, so a resumed run's corrector is the uninterrupted one's.
const std::vector<double>& Tracer::border() {
  if (border_factor_ != factor_count_) {
    border_ = velocity(factor_rl_);
    border_factor_ = factor_count_;
  }
  return border_;
}

Tangent Tracer::normalised(Tangent t) const {
  const double n = std::sqrt(mdot(t, t) / s0_);
  for (double& c : t.u) c /= n;
  t.lambda /= n;
  return t;
}

// The arc-length norm ds^2 = (du.W du + psi^2 dlambda^2) / S0, scaled so that s = lambda along the
// initial tangent; psi^2 = |ubar|_W^2 (the prescribed motion), or |du/dlambda|_W^2 under pure loads.
void Tracer::setup_norm() {
  const auto v = border();
  psi2_ = 0;
  for (std::size_t p = 0; p < m_.prescribed_dofs.size(); ++p) {
    const double w = m_.prescribed_dofs[p] % 3 == 2 ? m_.length_scale * m_.length_scale : 1.0;
    psi2_ += w * m_.ubar[p] * m_.ubar[p];
  }
  const double vv = wdot(v, v);
  if (psi2_ == 0) psi2_ = vv > 0 ? vv : 1.0;
  s0_ = vv + psi2_;
  tangent_ = normalised({v, 1.0});
  if (dir_ < 0) flip(tangent_);
}

void Tracer::flip(Tangent& t) {
  for (double& c : t.u) c = -c;
  t.lambda = -t.lambda;
}

// Inverse iteration on the current factorisation: the eigenvalue of K_ff nearest zero and its
// vector, warm-started from `mode` (the previous one) when it has the right size. A generic vector
// is mixed into the warm start: a symmetric structure's previous mode may be an exact eigenvector
// of another eigenvalue (the symmetric fold mode of an arch), with no component of the one sought.
double Tracer::nearest_eigenvalue(const Point& x, std::vector<double>& mode) {
  const int nf = m_.free();
  const bool warm = static_cast<int>(mode.size()) == nf;
  if (!warm) mode.assign(nf, 0.0);
  double n = warm ? linalg::norm(mode) : 0.0;
  for (int f = 0; f < nf; ++f) mode[f] += (warm ? warm_mix * n : 1.0) * (1.0 + 0.5 * std::sin(1.7 * f + 0.3));
  n = linalg::norm(mode);
  for (double& c : mode) c /= n;
  std::vector<double> y;
  double estimate = 0;
  for (int it = 0; it < eigen_iterations; ++it) {
    solver_->solve(mode, y);
    const double vy = linalg::dot(mode, y);
    const double next = 1.0 / vy;
    n = linalg::norm(y);
    for (int f = 0; f < nf; ++f) mode[f] = y[f] / n;
    if (it > 0 && std::abs(next - estimate) <= eigen_tolerance * std::abs(next)) break;
    estimate = next;
  }
  // The Rayleigh quotient of the converged vector, in strain form: a near-null mode of a stiff
  // pair law (a, c >> b) has v^T (K v) wrong by eps a, which moved the Euler column's located
  // bifurcation by 2e-7 between two factorisations; this is exact to eps of mu's own terms.
  double mu = asm_->curvature(x.u, mode);
  // The vector is the factor's, an eigenvector of K + E (|E| ~ eps |K|): off by |E| / gap, 1.5e-8 on
  // the Euler column, which moved its first switched state by 5e-8 between two factorisations.
  // Refined against the strain-form residual r = K v - mu v: v -= P F^-1 P r (P: orthogonal to v,
  // F the factor, good to |E| / gap on that complement); kept only while |r| falls.
  std::vector<double> Kv, r(nf), d;
  const auto residual = [&] {
    asm_->apply(x.u, mode, Kv);
    for (int f = 0; f < nf; ++f) r[f] = Kv[f] - mu * mode[f];
    const double c = linalg::dot(r, mode);
    for (int f = 0; f < nf; ++f) r[f] -= c * mode[f];
    return linalg::norm(r);
  };
  double size = residual();
  for (int it = 0; it < mode_refinements && size > 0; ++it) {
    if (solver_->solve(r, d) != linalg::SolveStatus::ok) break;
    const double c = linalg::dot(d, mode);
    const std::vector<double> previous = mode;
    const double previous_mu = mu;
    for (int f = 0; f < nf; ++f) mode[f] -= d[f] - c * previous[f];
    const double nn = linalg::norm(mode);
    if (nn > 0) {
      for (double& v : mode) v /= nn;
      mu = asm_->curvature(x.u, mode);
    }
    const double now = nn > 0 ? residual() : NAN;
    if (!(now < size)) {  // no better (or nothing left): the last vector
      mode = previous;
      mu = previous_mu;
      break;
    }
    size = now;
  }
  return mu;
}

double Tracer::largest_entry() const {
  double m = 0;
  for (const double v : asm_->matrix().values) m = std::max(m, std::abs(v));
  return m;
}

// Copies the evaluation at the converged point (later evaluations overwrite ev_).
void Tracer::keep(Solved& s) {
  // Friction: the state reached becomes the point's own, the start of every increment from it; the
  // evaluation there again (the same forces) gives K_ff of that increment, as a resumed run has it.
  if (m_.friction > 0) {
    const bool touching = ev_.contacts > 0;  // without contacts there is nothing to commit or evaluate again
    if (touching) evaluate(s.x);
    restart_friction(s.x, touching);
  }
  s.slipping = ev_.slipping;
  s.load_displacement = load_displacement(m_, s.x.u);
  s.stretch = ev_.stretch;
  s.bend = ev_.bend;
  s.slide = ev_.slide;
  s.contact = ev_.contact, s.contacts = ev_.contacts;  // issue 11
  s.reaction = ev_.reaction;
  s.residual = ev_.relative_residual();
  s.reference = ev_.reference_norm;
  s.pinned = asm_->pinned_dofs();
  s.signature = asm_->contact_signature();
  s.pin_causes.clear();
  for (const auto c : asm_->pin_causes()) s.pin_causes.push_back(static_cast<char>(c));
}

void Tracer::restart_friction(Point& x, bool touching, const assembly::FrictionState* held) {
  auto state = std::make_shared<assembly::FrictionState>(asm_->friction_state());
  state->u = x.u;
  if (held) hold_where(*state, *held, true);
  x.friction = std::move(state);
  if (touching) evaluate(x);
}

double Tracer::lambda_scale(double lambda) const {
  return std::max(std::abs(lambda), lambda_floor * std::abs(o_.lambda_end));
}

Summary Tracer::stopped(const Solved& s) {
  return finish(Termination::stopped, fmt::format("stopped at lambda = {:.17g}", s.x.lambda));
}

Summary Tracer::finish(Termination t, std::string message) {
  summary_.termination = t;
  summary_.message = std::move(message);
  linalg::SolverStats st = past_;  // those of solvers replaced after pinning, plus this one's
  st.add(solver_->stats());
  take_solver_stats(summary_, st);
  summary_.factorization_reasons.clear();
  for (int r = 0; r < refactor_kinds; ++r)
    if (reasons_[r] > 0) summary_.factorization_reasons.push_back({refactor_name(Refactor(r)), reasons_[r]});
  measure_band(m_, summary_);
  summary_.total_seconds = std::chrono::duration<double>(Clock::now() - start_).count();
  return summary_;
}

}  // namespace lagrain::continuation

// method = "relax": dynamic relaxation, the way a DEM code reaches quasi-static states. At each
// fixed lambda = k * step, FIRE (Bitzek et al. 2006) damps a fictitious motion of the free unknowns
// under the forces -r_f until the relative residual of docs/model.md "Convergence" is below relax_tolerance.
// No matrix is needed for that; K_ff is factorised once per converged state only for its inertia.
module;
#include <memory>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.continuation;

namespace lagrain::continuation {

namespace {

using Clock = std::chrono::steady_clock;

// The standard FIRE parameters (Bitzek et al. 2006, table 1).
constexpr int n_min = 5;
constexpr double f_inc = 1.1, f_dec = 0.5, alpha_start = 0.1, f_alpha = 0.99, dt_max_factor = 10;

class Relaxer {
 public:
  Relaxer(const assembly::Model& model, const scene::PathOptions& options, const Observer& observer)
      : m_(model), o_(options), observer_(observer), as_(model), solver_(solver_options(options)), mass_(free_weights(model)) {
    summary_ = describe(m_, o_, as_.colours(), "relax");
    summary_.tolerance = o_.relax_tolerance;
    // Stiffest pair, in force per metre (rotational terms per r^2, as the mass of rotations is r^2);
    // 4 bonds per grain bound the largest eigenvalue of M^-1 K.
    double kmax = 0;
    const double r2 = m_.length_scale * m_.length_scale;
    for (const auto& k : m_.constants) kmax = std::max({kmax, k.a, k.c, k.b / r2});
    dt0_ = 0.1 * std::sqrt(1.0 / (4 * (kmax > 0 ? kmax : 1.0)));
  }

  Summary run() {
    start_ = Clock::now();
    if (!m_.limits.empty())  // the scene refuses this; a model built in code is told here
      return finish(Termination::no_convergence, "relax does not model [failure]; use riks or newton");
    std::vector<double> u(m_.dofs(), 0.0);
    if (!evaluate(u, 0.0)) return finish(Termination::no_convergence, "non-finite energy at the reference state");
    if (!record(u, 0.0, 0, {ev_.relative_residual()})) return finish(Termination::stopped, "stopped after step 0");
    if (singular_)
      return finish(Termination::singular,
                    "K_ff is singular at the reference state: some grains or rigid-body motions are not held by "
                    "any constraint or interaction");
    const double span = std::abs(o_.lambda_end), dir = o_.lambda_end > 0 ? 1.0 : -1.0;
    for (int k = 1;; ++k) {
      if (summary_.steps >= o_.max_steps)
        return finish(Termination::step_limit, fmt::format("max_steps = {} reached at lambda = {:.17g} before lambda_end",
                                                           o_.max_steps, summary_.final_lambda));
      // k * step rather than a running sum, so the lambdas do not drift; a last sliver is not a step.
      const bool last = k * o_.step >= span * (1 - 1e-12);
      const double lambda = last ? o_.lambda_end : dir * k * o_.step;
      double before = NAN;
      int its = 0;
      if (!fire(u, lambda, its, before)) {
        if (!std::isfinite(ev_.relative_residual()))
          return finish(Termination::no_convergence,
                        fmt::format("relax: non-finite forces at lambda = {:.17g} after {} FIRE iterations", lambda, its));
        return finish(Termination::no_convergence,
                      fmt::format("relax: relative residual still {:.3g} > relax_tolerance = {:.3g} after "
                                  "relax_max_iterations = {} FIRE iterations at lambda = {:.17g}",
                                  ev_.relative_residual(), o_.relax_tolerance, o_.relax_max_iterations, lambda));
      }
      if (!record(u, lambda, its, {before, ev_.relative_residual()}))
        return finish(Termination::stopped, fmt::format("stopped at lambda = {:.17g}", lambda));
      if (singular_)
        return finish(Termination::singular,
                      fmt::format("K_ff is singular at lambda = {:.17g} (step {}): the stability of the state is unknown",
                                  lambda, summary_.steps));
      if (last) return finish(Termination::reached_end, fmt::format("the path reached lambda_end = {:.17g}", o_.lambda_end));
    }
  }

 private:
  // Residual, energy and reactions at (u, lambda) into ev_, without the matrix; false if not finite.
  bool evaluate(std::vector<double>& u, double lambda, bool matrix = false) {
    const auto t = Clock::now();
    assembly::apply_prescribed(m_, lambda, u);
    as_.set_friction(friction_.get());
    as_.evaluate(u, lambda, matrix, ev_);
    summary_.assemble_seconds += std::chrono::duration<double>(Clock::now() - t).count();
    return std::isfinite(ev_.residual_norm) && std::isfinite(ev_.energy());
  }

  // FIRE from rest at fixed lambda, from u with its prescribed part moved to lambda. Semi-implicit
  // Euler steps; velocities mixed towards the force in the mass metric (|w| with w = sqrt(M) v).
  // Leaves ev_ at the last u and the starting relative residual in `first`; false when
  // relax_max_iterations pass or the forces are not finite.
  bool fire(std::vector<double>& u, double lambda, int& its, double& first) {
    const int nf = m_.free();
    std::vector<double> v(nf, 0.0), force(nf);
    double dt = dt0_, alpha = alpha_start;
    int since_reset = 0;
    for (;;) {
      if (!evaluate(u, lambda)) return false;
      if (its == 0) first = ev_.relative_residual();
      if (ev_.relative_residual() <= o_.relax_tolerance) return true;
      if (its >= o_.relax_max_iterations) return false;
      double power = 0, vv = 0, ff = 0;
      for (int f = 0; f < nf; ++f) {
        force[f] = -ev_.residual[f];
        power += force[f] * v[f];
        vv += mass_[f] * v[f] * v[f];
        ff += force[f] * force[f] / mass_[f];
      }
      if (power >= 0) {  // power = 0 only at rest (the start): nothing to undo, so dt is not cut there
        const double mix = ff > 0 ? alpha * std::sqrt(vv / ff) : 0;
        for (int f = 0; f < nf; ++f) v[f] = (1 - alpha) * v[f] + mix * force[f] / mass_[f];
        if (++since_reset > n_min) {
          dt = std::min(dt * f_inc, dt_max_factor * dt0_);
          alpha *= f_alpha;
        }
      } else {
        std::fill(v.begin(), v.end(), 0.0);
        dt *= f_dec;
        alpha = alpha_start;
        since_reset = 0;
      }
      for (int f = 0; f < nf; ++f) {
        v[f] += dt * force[f] / mass_[f];
        u[m_.free_dofs[f]] += dt * v[f];
      }
      ++its;
      ++summary_.iterations;
    }
  }

  // The converged state at (u, lambda) as a Step, with the inertia of K_ff from one factorisation.
  bool record(std::vector<double>& u, double lambda, int iterations, std::vector<double> history) {
    evaluate(u, lambda, true);
    if (m_.friction > 0) {  // the state reached is where the next lambda's increment starts (as Tracer::keep)
      auto state = std::make_shared<assembly::FrictionState>(as_.friction_state());
      state->u = u;
      friction_ = std::move(state);
      evaluate(u, lambda, true);
    }
    if (as_.patterns() != patterns_seen_) solver_.new_pattern(), patterns_seen_ = as_.patterns();  // contact (issue 11)
    singular_ = m_.free() > 0 && solver_.factorize(as_.matrix()) == linalg::FactorStatus::singular;
    Step s;
    s.step = step_;
    s.lambda = lambda;
    s.stretch = ev_.stretch;
    s.bend = ev_.bend;
    s.slide = ev_.slide;
    s.contact = ev_.contact, s.contacts = ev_.contacts;  // issue 11
    s.reaction = ev_.reaction;
    s.load_displacement = load_displacement(m_, u);
    s.iterations = iterations;
    s.residual = ev_.relative_residual();
    s.negative_eigenvalues = m_.free() > 0 ? solver_.negative_eigenvalues() : 0;
    s.arc_length = s.dlambda_ds = NAN;  // relax follows no tangent
    s.history = std::move(history);     // before the first and after the last FIRE iteration only
    s.u = u;
    s.friction = friction_, s.slipping = ev_.slipping;
    if (friction_)
      summary_.slipping = ev_.slipping, summary_.frictional_contacts = static_cast<int>(friction_->contacts.size()),
      summary_.dissipated = friction_->dissipated;
    summary_.final_lambda = lambda;
    if (step_ > 0) summary_.steps = step_;
    ++step_;
    return observer_ ? observer_(s) : true;
  }

  Summary finish(Termination t, std::string message) {
    summary_.termination = t;
    summary_.message = std::move(message);
    take_solver_stats(summary_, solver_.stats());
    summary_.total_seconds = std::chrono::duration<double>(Clock::now() - start_).count();
    return summary_;
  }

  const assembly::Model& m_;
  const scene::PathOptions& o_;
  const Observer& observer_;
  assembly::Assembler as_;
  linalg::SparseSolver solver_;
  assembly::Evaluation ev_;
  std::vector<double> mass_;  // lumped, per free unknown
  std::shared_ptr<const assembly::FrictionState> friction_;  // friction: the last recorded state's
  double dt0_ = 1;
  bool singular_ = false;     // K_ff of the last recorded state
  int step_ = 0;
  int patterns_seen_ = 1;     // the Assembler's pattern count the solver analysed (issue 11)
  Clock::time_point start_;
  Summary summary_;
};

}  // namespace

Summary relax(const assembly::Model& model, const scene::PathOptions& options, const Observer& observer) {
  Relaxer relaxer(model, options, observer);
  return relaxer.run();
}

}  // namespace lagrain::continuation

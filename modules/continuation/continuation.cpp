module;
#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.continuation;

namespace lagrain::continuation {

const char* event_name(Event e) {
  switch (e) {
    case Event::limit: return "limit";
    case Event::bifurcation: return "bifurcation";
    case Event::failure: return "failure";
    default: return "none";
  }
}

const char* termination_name(Termination t) {
  switch (t) {
    case Termination::reached_end: return "reached lambda_end";
    case Termination::no_convergence: return "no convergence";
    case Termination::step_limit: return "step limit";
    case Termination::singular: return "singular stiffness";
    case Termination::stopped: return "stopped";
    default: return "not run";
  }
}

std::string Summary::brief() const {
  std::string crit;
  int limits = 0, bifs = 0;
  for (const auto& c : critical) (c.type == Event::limit ? limits : bifs) += 1;
  return fmt::format("{}: {} — {} steps to lambda = {:.6g}, {} iterations, {} cut-backs, {} limit / {} "
                     "bifurcation points, {:.3g} s",
                     method, ok() ? "reached lambda_end" : message, steps, final_lambda, iterations, cutbacks,
                     limits, bifs, total_seconds);
}

std::string Summary::full() const {
  std::string s;
  auto row = [&](const std::string& k, const std::string& v) { s += fmt::format("  {:<28}{}\n", k, v); };
  s += "lagrain path summary\n\nProblem\n";
  row("grains", fmt::format("{}", grains));
  row("interactions", fmt::format("{}", pairs));
  row("unknowns (free)", fmt::format("{} ({})", unknowns, free));
  row("assembly colours", fmt::format("{}", colours));
  s += "\nAsked\n";
  row("method", method);
  row("lambda_end", fmt::format("{:.17g}", lambda_end));
  row("step", fmt::format("{:.17g}", initial_step));
  row("tolerance", fmt::format("{:.3g}", tolerance));
  s += "\nDone\n";
  row("converged steps", fmt::format("{}", steps));
  row("final lambda", fmt::format("{:.17g}", final_lambda));
  row("corrector iterations", fmt::format("{}", iterations));
  row("cut-backs", fmt::format("{}", cutbacks));
  row("factorisations / solves", fmt::format("{} / {}", factorizations, solves));
  row("ordering", ordering);
  row("factor non-zeros", fmt::format("{:.0f}", factor_nonzeros));
  s += "\nTime (seconds)\n";
  row("assembly", fmt::format("{:.4f}", assemble_seconds));
  row("symbolic analysis", fmt::format("{:.4f}", analyze_seconds));
  row("numeric factorisation", fmt::format("{:.4f}", factorize_seconds));
  row("solves", fmt::format("{:.4f}", solve_seconds));
  row("total", fmt::format("{:.4f}", total_seconds));
  s += "\nCritical points\n";
  if (critical.empty()) s += "  none\n";
  for (const auto& c : critical)
    s += fmt::format("  step {:>6}  lambda {:>24.17g}  {:<12} {}\n", c.step, c.lambda, event_name(c.type), c.branch);
  s += fmt::format("\nTermination: {} — {}\n", termination_name(termination), message);
  return s;
}

namespace {

using Clock = std::chrono::steady_clock;

// A unit tangent (du_f/ds, dlambda/ds) in the scaled arc-length norm.
struct Tangent {
  std::vector<double> u;
  double lambda = 0;
};

struct Point {
  std::vector<double> u;  // all 3n unknowns
  double lambda = 0;
};

class Tracer {
 public:
  Tracer(const assembly::Model& model, const scene::PathOptions& options, const Observer& observer)
      : m_(model), o_(options), observer_(observer), asm_(model) {
    weight_.resize(m_.free());
    for (int f = 0; f < m_.free(); ++f)  // rotations weighed by the mean radius: metres and radians do not mix
      weight_[f] = m_.free_dofs[f] % 3 == 2 ? m_.length_scale * m_.length_scale : 1.0;
    summary_.method = options.method == scene::Method::riks ? "riks" : "newton";
    summary_.grains = static_cast<int>(m_.grains.size());
    summary_.pairs = static_cast<int>(m_.pairs.size());
    summary_.unknowns = m_.dofs();
    summary_.free = m_.free();
    summary_.colours = asm_.colours();
    summary_.lambda_end = o_.lambda_end;
    summary_.tolerance = o_.tolerance;
    summary_.initial_step = o_.step;
  }

  Summary run() {
    const auto t0 = Clock::now();
    Point x{std::vector<double>(m_.dofs(), 0.0), 0.0};
    if (!evaluate(x)) return finish(t0, Termination::no_convergence, "non-finite energy at the reference state");
    const auto status = factorize();
    if (status == linalg::FactorStatus::singular) {
      record(x, 0, {ev_.relative_residual()}, Event::none, 0, 0);
      return finish(t0, Termination::singular,
                    "K_ff is singular at the reference state: some grains or rigid-body motions are not "
                    "held by any constraint or interaction");
    }
    setup_norm();
    if (!record(x, 0, {ev_.relative_residual()}, Event::none, 0, tangent_.lambda))
      return finish(t0, Termination::stopped, "stopped after step 0");
    return o_.method == scene::Method::riks ? riks(x, t0) : newton(x, t0);
  }

 private:
  // Evaluates residual, K_ff and dr/dlambda at x; false if anything is not finite.
  bool evaluate(Point& x) {
    const auto t = Clock::now();
    assembly::apply_prescribed(m_, x.lambda, x.u);
    asm_.evaluate(x.u, x.lambda, true, ev_);
    summary_.assemble_seconds += std::chrono::duration<double>(Clock::now() - t).count();
    return std::isfinite(ev_.residual_norm) && std::isfinite(ev_.energy());
  }

  linalg::FactorStatus factorize() {
    const auto s = solver_.factorize(asm_.matrix());
    negative_ = solver_.negative_eigenvalues();
    return s;
  }

  double wdot(const std::vector<double>& a, const std::vector<double>& b) const {
    double s = 0;
    for (std::size_t f = 0; f < a.size(); ++f) s += weight_[f] * a[f] * b[f];
    return s;
  }

  // du_f/dlambda on the current factorisation: K_ff t = -dr/dlambda.
  std::vector<double> velocity() {
    rhs_.resize(ev_.dr_dlambda.size());
    for (std::size_t f = 0; f < rhs_.size(); ++f) rhs_[f] = -ev_.dr_dlambda[f];
    std::vector<double> v;
    solver_.solve(rhs_, v);
    return v;
  }

  Tangent unit_tangent(const std::vector<double>& v) const {
    const double n = std::sqrt((wdot(v, v) + psi2_) / s0_);
    Tangent t{v, 1.0 / n};
    for (double& c : t.u) c /= n;
    return t;
  }

  // The arc-length norm ds^2 = (du.W du + psi^2 dlambda^2) / S0, scaled so that s = lambda along the
  // initial tangent; psi^2 = |ubar|_W^2 (the prescribed motion), or |du/dlambda|_W^2 under pure loads.
  void setup_norm() {
    const auto v = velocity();
    psi2_ = 0;
    for (std::size_t p = 0; p < m_.prescribed_dofs.size(); ++p) {
      const double w = m_.prescribed_dofs[p] % 3 == 2 ? m_.length_scale * m_.length_scale : 1.0;
      psi2_ += w * m_.ubar[p] * m_.ubar[p];
    }
    const double vv = wdot(v, v);
    if (psi2_ == 0) psi2_ = vv > 0 ? vv : 1.0;
    s0_ = vv + psi2_;
    tangent_ = unit_tangent(v);
    if (o_.lambda_end < 0) flip(tangent_);
  }

  static void flip(Tangent& t) {
    for (double& c : t.u) c = -c;
    t.lambda = -t.lambda;
  }

  // Newton corrector from x. With a plane (Riks), iterates in the hyperplane normal to it in the
  // scaled norm; without, at fixed lambda. Leaves ev_ evaluated (with K_ff) at the converged x.
  bool correct(Point& x, const Tangent* plane, int& iterations, std::vector<double>& history) {
    iterations = 0;
    double previous = INFINITY;
    int growth = 0;
    for (;;) {
      if (!evaluate(x)) return false;
      const double rel = ev_.relative_residual();
      history.push_back(rel);
      if (rel <= o_.tolerance) return true;
      if (iterations >= o_.max_iterations) return false;
      if (rel > previous && ++growth >= 3) return false;  // diverging: cut the step back
      previous = rel;
      if (factorize() == linalg::FactorStatus::singular) return false;
      rhs_.resize(ev_.residual.size());
      for (std::size_t f = 0; f < rhs_.size(); ++f) rhs_[f] = -ev_.residual[f];
      solver_.solve(rhs_, du_);
      double dl = 0;
      if (plane) {
        const auto v = velocity();
        const double denom = wdot(plane->u, v) + psi2_ * plane->lambda;
        dl = -wdot(plane->u, du_) / denom;
        for (std::size_t f = 0; f < du_.size(); ++f) du_[f] += dl * v[f];
      }
      for (int f = 0; f < m_.free(); ++f) x.u[m_.free_dofs[f]] += du_[f];
      x.lambda += dl;
      ++iterations;
      ++summary_.iterations;
    }
  }

  bool record(const Point& x, int iterations, std::vector<double> history, Event event, double ds,
              double dlambda_ds) {
    Step s;
    s.step = step_;
    s.lambda = x.lambda;
    s.stretch = ev_.stretch;
    s.bend = ev_.bend;
    s.slide = ev_.slide;
    s.reaction = ev_.reaction;
    s.iterations = iterations;
    s.residual = ev_.relative_residual();
    s.negative_eigenvalues = negative_;
    s.event = event;
    arc_ += ds;
    s.arc_length = arc_;
    s.dlambda_ds = dlambda_ds;
    s.history = std::move(history);
    s.u = x.u;
    summary_.final_lambda = x.lambda;
    if (step_ > 0) summary_.steps = step_;
    if (event == Event::limit || event == Event::bifurcation)
      summary_.critical.push_back({step_, x.lambda, event, "followed"});
    ++step_;
    return observer_ ? observer_(s) : true;
  }

  bool crossed_end(double lambda) const { return (lambda - o_.lambda_end) * (o_.lambda_end > 0 ? 1 : -1) >= 0; }

  Summary riks(Point x0, Clock::time_point t0) {
    double ds = o_.step;
    int negative_prev = negative_;
    while (summary_.steps < o_.max_steps) {
      Point x = x0;
      for (int f = 0; f < m_.free(); ++f) x.u[m_.free_dofs[f]] += ds * tangent_.u[f];
      x.lambda += ds * tangent_.lambda;
      int its = 0;
      std::vector<double> hist;
      bool ok = correct(x, &tangent_, its, hist);
      bool last = false;
      if (ok && crossed_end(x.lambda)) {
        // Land exactly on lambda_end: Newton at fixed lambda from the interpolated state.
        const double t = (o_.lambda_end - x0.lambda) / (x.lambda - x0.lambda);
        Point y = x0;
        for (int f = 0; f < m_.free(); ++f) {
          const int d = m_.free_dofs[f];
          y.u[d] = x0.u[d] + t * (x.u[d] - x0.u[d]);
        }
        y.lambda = o_.lambda_end;
        int its2 = 0;
        ok = correct(y, nullptr, its2, hist);
        its += its2;
        x = std::move(y);
        last = ok;
      }
      if (!ok) {
        ++summary_.cutbacks;
        ds *= 0.5;
        if (ds < o_.min_step * o_.step)
          return finish(t0, Termination::no_convergence,
                        fmt::format("riks: no equilibrium found beyond lambda = {:.17g} (arc-length step cut "
                                    "back to {:.3g} < min_step * step; last relative residual {:.3g})",
                                    x0.lambda, ds, hist.empty() ? NAN : hist.back()));
        continue;
      }
      if (factorize() == linalg::FactorStatus::singular) {
        record(x, its, std::move(hist), Event::none, ds, 0);
        return finish(t0, Termination::singular,
                      fmt::format("K_ff is singular at lambda = {:.17g} (step {}): the path cannot be continued "
                                  "from this point",
                                  x.lambda, step_ - 1));
      }
      Tangent t1 = unit_tangent(velocity());
      if (wdot(t1.u, tangent_.u) + psi2_ * t1.lambda * tangent_.lambda < 0) flip(t1);  // never turn back
      Event event = Event::none;
      if ((t1.lambda > 0) != (tangent_.lambda > 0)) event = Event::limit;
      else if (negative_ != negative_prev) event = Event::bifurcation;
      const double advanced = std::sqrt(
          (wdot(sub(x, x0), sub(x, x0)) + psi2_ * (x.lambda - x0.lambda) * (x.lambda - x0.lambda)) / s0_);
      if (!record(x, its, std::move(hist), event, advanced, t1.lambda))
        return finish(t0, Termination::stopped, fmt::format("stopped at lambda = {:.17g}", x.lambda));
      if (last) return finish(t0, Termination::reached_end, fmt::format("the path reached lambda_end = {:.17g}", o_.lambda_end));
      ds *= std::clamp(std::sqrt(double(o_.target_iterations) / std::max(its, 1)), 0.5, 2.0);
      ds = std::clamp(ds, o_.min_step * o_.step, o_.max_step * o_.step);
      x0 = std::move(x);
      tangent_ = std::move(t1);
      negative_prev = negative_;
    }
    return finish(t0, Termination::step_limit,
                  fmt::format("max_steps = {} reached at lambda = {:.17g} before lambda_end", o_.max_steps, x0.lambda));
  }

  Summary newton(Point x0, Clock::time_point t0) {
    const double dir = o_.lambda_end > 0 ? 1 : -1;
    double dl = o_.step;
    int negative_prev = negative_;
    std::vector<double> v = velocity();  // du_f/dlambda at x0: the tangent predictor
    while (summary_.steps < o_.max_steps) {
      double l1 = x0.lambda + dir * dl;
      const bool last = crossed_end(l1);
      if (last) l1 = o_.lambda_end;
      Point x = x0;
      for (int f = 0; f < m_.free(); ++f) x.u[m_.free_dofs[f]] += (l1 - x0.lambda) * v[f];
      x.lambda = l1;
      int its = 0;
      std::vector<double> hist;
      if (!correct(x, nullptr, its, hist)) {
        ++summary_.cutbacks;
        dl *= 0.5;
        if (dl < o_.min_step * o_.step)
          return finish(t0, Termination::no_convergence,
                        fmt::format("newton (load control): no equilibrium found beyond lambda = {:.17g} "
                                    "(increment cut back to {:.3g}; last relative residual {:.3g}): the path "
                                    "likely turns back in lambda here (a limit point); method = \"riks\" passes it",
                                    x0.lambda, dl, hist.empty() ? NAN : hist.back()));
        continue;
      }
      if (factorize() == linalg::FactorStatus::singular) {
        record(x, its, std::move(hist), Event::none, 0, 0);
        return finish(t0, Termination::singular,
                      fmt::format("K_ff is singular at lambda = {:.17g}: load control cannot go on", x.lambda));
      }
      v = velocity();
      const Event event = negative_ != negative_prev ? Event::bifurcation : Event::none;
      if (!record(x, its, std::move(hist), event, std::abs(l1 - x0.lambda), dir))
        return finish(t0, Termination::stopped, fmt::format("stopped at lambda = {:.17g}", x.lambda));
      if (last) return finish(t0, Termination::reached_end, fmt::format("the path reached lambda_end = {:.17g}", o_.lambda_end));
      dl = std::min(2 * dl, o_.step);  // load control keeps the asked increment once it converges again
      x0 = std::move(x);
      negative_prev = negative_;
    }
    return finish(t0, Termination::step_limit,
                  fmt::format("max_steps = {} reached at lambda = {:.17g} before lambda_end", o_.max_steps, x0.lambda));
  }

  std::vector<double> sub(const Point& a, const Point& b) const {
    std::vector<double> d(m_.free());
    for (int f = 0; f < m_.free(); ++f) d[f] = a.u[m_.free_dofs[f]] - b.u[m_.free_dofs[f]];
    return d;
  }

  Summary finish(Clock::time_point t0, Termination t, std::string message) {
    summary_.termination = t;
    summary_.message = std::move(message);
    const auto& st = solver_.stats();
    summary_.analyze_seconds = st.analyze_seconds;
    summary_.factorize_seconds = st.factorize_seconds;
    summary_.solve_seconds = st.solve_seconds;
    summary_.factorizations = st.factorizations;
    summary_.solves = st.solves;
    summary_.factor_nonzeros = st.factor_nonzeros;
    summary_.ordering = st.ordering;
    summary_.total_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    return summary_;
  }

  const assembly::Model& m_;
  const scene::PathOptions& o_;
  const Observer& observer_;
  assembly::Assembler asm_;
  linalg::SparseSolver solver_;
  assembly::Evaluation ev_;
  std::vector<double> weight_, rhs_, du_;
  double psi2_ = 1, s0_ = 1, arc_ = 0;
  Tangent tangent_;
  int negative_ = 0, step_ = 0;
  Summary summary_;
};

}  // namespace

Summary trace(const assembly::Model& model, const scene::PathOptions& options, const Observer& observer) {
  Tracer tracer(model, options, observer);
  return tracer.run();
}

}  // namespace lagrain::continuation

module;
#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>
#include <fmt/format.h>
module lagrain.continuation;
import lagrain.energies;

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
  const std::string failures = broken.empty() ? "" : fmt::format(", {} failed interactions", broken.size());
  return fmt::format("{}: {} — {} steps to lambda = {:.6g}, {} iterations, {} cut-backs, {} limit / {} "
                     "bifurcation points{}, {:.3g} s",
                     method, ok() ? "reached lambda_end" : message, steps, final_lambda, iterations, cutbacks,
                     limits, bifs, failures, total_seconds);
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
  row("linear solver", solver_asked);
  row("threads (given / used)", fmt::format("{} / {}", threads_given > 0 ? std::to_string(threads_given) : "auto", threads_used));
  s += "\nDone\n";
  row("converged steps", fmt::format("{}", steps));
  row("final lambda", fmt::format("{:.17g}", final_lambda));
  row("corrector iterations", fmt::format("{}", iterations));
  row("cut-backs", fmt::format("{}", cutbacks));
  row("factorisations / solves", fmt::format("{} / {}", factorizations, solves));
  row("symbolic analyses", fmt::format("{}", analyses));
  row("factorisation used", fmt::format("{} (last); {} LL^T attempts fell back to LDL^T", solver_used, fallbacks));
  row("ordering", ordering);
  row("factor non-zeros", fmt::format("{:.0f}", factor_nonzeros));
  s += "\nTime (seconds)\n";
  row("assembly", fmt::format("{:.4f}", assemble_seconds));
  row("symbolic analysis", fmt::format("{:.4f}", analyze_seconds));
  row("numeric factorisation", fmt::format("{:.4f}", factorize_seconds));
  row("solves", fmt::format("{:.4f}", solve_seconds));
  row("total", fmt::format("{:.4f}", total_seconds));
  s += "\nFailure\n";
  row("interactions failed", fmt::format("{}", broken.size()));
  row("components pinned", fmt::format("{} (holding clusters cut loose)", pinned));
  if (std::isfinite(band_angle)) {
    row("band orientation", fmt::format("{:.1f} degrees from x", band_angle));
    row("band width", fmt::format("{:.3g} (twice the interquartile range across it)", band_width));
  }
  s += "\nCritical points\n";
  if (critical.empty()) s += "  none\n";
  for (const auto& c : critical)
    s += fmt::format("  step {:>6}  lambda {:>24.17g}  {:<12} {}\n", c.step, c.lambda, event_name(c.type), c.branch);
  s += fmt::format("\nTermination: {} — {}\n", termination_name(termination), message);
  return s;
}

Summary describe(const assembly::Model& model, const scene::PathOptions& options, int colours, std::string method) {
  Summary s;
  s.method = std::move(method);
  s.grains = static_cast<int>(model.grains.size());
  s.pairs = static_cast<int>(model.pairs.size());
  s.unknowns = model.dofs();
  s.free = model.free();
  s.colours = colours;
  s.lambda_end = options.lambda_end;
  s.tolerance = options.tolerance;
  s.initial_step = options.step;
  s.solver_asked = linalg::backend_name(linalg::SolverOptions{}.backend);  // trace's solvers take the defaults
  const linalg::Threads threads = linalg::threads();
  s.threads_given = threads.given;
  s.threads_used = threads.used;
  return s;
}

std::vector<double> free_weights(const assembly::Model& model) {
  std::vector<double> w(model.free());
  for (int f = 0; f < model.free(); ++f)
    w[f] = model.free_dofs[f] % 3 == 2 ? model.length_scale * model.length_scale : 1.0;
  return w;
}

void take_solver_stats(Summary& s, const linalg::SolverStats& st) {
  s.analyze_seconds = st.analyze_seconds;
  s.factorize_seconds = st.factorize_seconds;
  s.solve_seconds = st.solve_seconds;
  s.factorizations = st.factorizations;
  s.solves = st.solves;
  s.analyses = st.analyses;
  s.factor_nonzeros = st.factor_nonzeros;
  s.ordering = st.ordering;
  s.solver_used = st.used;
  s.fallbacks = st.fallbacks;
}

double load_displacement(const assembly::Model& model, const std::vector<double>& u) {
  double w = 0;
  for (int f = 0; f < model.free(); ++f) w += model.load[model.free_dofs[f]] * u[model.free_dofs[f]];
  return w;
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

// A converged equilibrium with what the solver learnt there.
struct Solved {
  Point x;
  int iterations = 0;
  std::vector<double> history;
  Tangent t;                // unit tangent, oriented by the tangent the step started from
  int negative = 0;         // negative eigenvalues of K_ff (not counting zero ones)
  bool singular = false;    // K_ff singular to working precision
  bool landed = false;      // lambda == lambda_end exactly
  double stretch = 0, bend = 0, slide = 0, reaction = 0, residual = 0;
  double contact = 0;       // contact energy (issue 11)
  int contacts = 0;         // active contacts (issue 11)
  double load_displacement = 0;  // f . u: what lambda f works through
  double mu = NAN;          // eigenvalue of K_ff nearest zero, when it was computed
  std::vector<double> mode; // its eigenvector (free components, unit 2-norm)
};

int sign(double v) { return v > 0 ? 1 : v < 0 ? -1 : 0; }

class Tracer {
 public:
  Tracer(const assembly::Model& model, const scene::PathOptions& options, const Observer& observer,
         const CheckpointSink& checkpoint)
      : m_(model), o_(options), observer_(observer), checkpoint_(checkpoint), riks_(options.method == scene::Method::riks),
        dir_(options.lambda_end > 0 ? 1 : -1), active_(model.pairs.size(), 1) {
    rebuild();
    summary_ = describe(m_, o_, asm_->colours(), riks_ ? "riks" : "newton");
  }

  Summary run() {
    start_ = Clock::now();
    Solved s0;
    s0.x = {std::vector<double>(m_.dofs(), 0.0), 0.0};
    if (!evaluate(s0.x)) return finish(Termination::no_convergence, "non-finite energy at the reference state");
    s0.history = {ev_.relative_residual()};
    if (factorize() == linalg::FactorStatus::singular) {
      keep(s0);
      s0.negative = negative_;
      record(s0, Event::none, 0);
      return finish(Termination::singular,
                    "K_ff is singular at the reference state: some grains or rigid-body motions are not held by "
                    "any constraint or interaction");
    }
    setup_norm();
    keep(s0);
    s0.t = tangent_;
    s0.negative = negative_;
    if (!record(s0, Event::none, 0)) return finish(Termination::stopped, "stopped after step 0");
    Loop loop{o_.step, s0.t, s0.negative, sign(s0.t.lambda), false, 0};
    return follow(std::move(s0), loop);
  }

  // Goes on from a checkpoint: the model's split and the failed pairs as they were, the last
  // equilibrium re-evaluated (the same numbers: assembly is deterministic), the loop state restored.
  Summary resume(const Checkpoint& c) {
    start_ = Clock::now();
    assembly::set_prescribed(m_, c.prescribed_dofs, c.ubar, c.u0);
    active_ = c.active;
    m_.intact = c.active;  // contact: failed pairs are candidates (issue 11)
    for (std::size_t p = 0; p < active_.size(); ++p)
      if (!active_[p]) m_.constants[p] = {0, 0, 0};
    rebuild();
    asm_->hold_contacts(c.contact_pattern);  // contact: the pattern the run had (issue 11)
    mode_ = c.mode;
    psi2_ = c.psi2;
    s0_ = c.s0;
    arc_ = c.arc;
    step_ = c.step;
    summary_.steps = c.steps;
    summary_.iterations = c.iterations;
    summary_.cutbacks = c.cutbacks;
    summary_.pinned = c.pinned;
    summary_.critical = c.critical;
    summary_.broken = c.broken;
    Solved s0;
    s0.x = {c.u, c.lambda};
    if (!evaluate(s0.x)) return finish(Termination::no_convergence, "the checkpoint's state is not finite");
    keep(s0);
    s0.singular = factorize() == linalg::FactorStatus::singular;
    s0.negative = negative_;
    s0.t = {c.tangent, c.tangent_lambda};
    summary_.final_lambda = c.lambda;
    Loop loop{c.ds, s0.t, c.neg_ref, c.lambda_sign, c.fresh_branch, c.refinements};
    return follow(std::move(s0), loop);
  }

  // The state of the path loop between steps.
  struct Loop {
    double ds;
    Tangent t0;
    int neg_ref, lambda_sign;
    bool fresh_branch;  // just switched: the first step sets the references
    int refinements;    // halvings of this step to separate crossings
  };

  void save(const Solved& s0, const Loop& l) const {
    if (!checkpoint_) return;
    Checkpoint c;
    c.step = step_, c.arc = arc_, c.ds = l.ds;
    c.neg_ref = l.neg_ref, c.lambda_sign = l.lambda_sign, c.refinements = l.refinements, c.fresh_branch = l.fresh_branch;
    c.lambda = s0.x.lambda, c.u = s0.x.u;
    c.tangent_lambda = l.t0.lambda, c.tangent = l.t0.u;
    c.mode = mode_, c.active = active_;
    c.prescribed_dofs = m_.prescribed_dofs, c.ubar = m_.ubar, c.u0 = m_.u0;
    c.psi2 = psi2_, c.s0 = s0_;
    c.steps = summary_.steps, c.iterations = summary_.iterations, c.cutbacks = summary_.cutbacks;
    c.pinned = summary_.pinned, c.critical = summary_.critical, c.broken = summary_.broken;
    c.contact_pattern = asm_->pattern_contacts();  // contact (issue 11)
    checkpoint_(c);
  }

 private:
  // ---- evaluation and linear algebra ----

  // Assembler, solver and norm weights for the current free/prescribed split (again after pinning).
  void rebuild() {
    if (solver_) past_.add(solver_->stats());
    asm_ = std::make_unique<assembly::Assembler>(m_);
    patterns_seen_ = asm_->patterns();
    solver_ = std::make_unique<linalg::SparseSolver>();
    weight_ = free_weights(m_);
    mode_.clear();
  }

  // Evaluates residual, K_ff and dr/dlambda at x; false if anything is not finite.
  bool evaluate(Point& x) {
    const auto t = Clock::now();
    assembly::apply_prescribed(m_, x.lambda, x.u);
    asm_->evaluate(x.u, x.lambda, true, ev_);
    summary_.assemble_seconds += std::chrono::duration<double>(Clock::now() - t).count();
    return std::isfinite(ev_.residual_norm) && std::isfinite(ev_.energy());
  }

  linalg::FactorStatus factorize() {
    if (m_.free() == 0) {  // everything prescribed (an assembly failed to pieces): nothing to factorise
      negative_ = 0;
      return linalg::FactorStatus::positive_definite;
    }
    if (asm_->patterns() != patterns_seen_) {  // contact grew K_ff's pattern (issue 11)
      solver_->new_pattern();
      patterns_seen_ = asm_->patterns();
    }
    const auto s = solver_->factorize(asm_->matrix());
    negative_ = solver_->negative_eigenvalues();
    return s;
  }

  double wdot(const std::vector<double>& a, const std::vector<double>& b) const {
    double s = 0;
    for (std::size_t f = 0; f < a.size(); ++f) s += weight_[f] * a[f] * b[f];
    return s;
  }
  double mdot(const Tangent& a, const Tangent& b) const { return wdot(a.u, b.u) + psi2_ * a.lambda * b.lambda; }

  // du_f/dlambda on the current factorisation: K_ff v = -dr/dlambda.
  std::vector<double> velocity() {
    rhs_.resize(ev_.dr_dlambda.size());
    for (std::size_t f = 0; f < rhs_.size(); ++f) rhs_[f] = -ev_.dr_dlambda[f];
    std::vector<double> v;
    solver_->solve(rhs_, v);
    return v;
  }

  Tangent normalised(Tangent t) const {
    const double n = std::sqrt(mdot(t, t) / s0_);
    for (double& c : t.u) c /= n;
    t.lambda /= n;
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
    tangent_ = normalised({v, 1.0});
    if (dir_ < 0) flip(tangent_);
  }

  static void flip(Tangent& t) {
    for (double& c : t.u) c = -c;
    t.lambda = -t.lambda;
  }

  // Inverse iteration on the current factorisation: the eigenvalue of K_ff nearest zero and its
  // vector, warm-started from `mode` (the previous one) when it has the right size.
  double nearest_eigenvalue(std::vector<double>& mode) {
    const int nf = m_.free();
    if (static_cast<int>(mode.size()) != nf) {
      mode.resize(nf);
      for (int f = 0; f < nf; ++f) mode[f] = 1.0 + 0.5 * std::sin(1.7 * f + 0.3);  // deterministic, generic
    }
    double n = linalg::norm(mode);
    for (double& c : mode) c /= n;
    std::vector<double> y;
    double estimate = 0;
    for (int it = 0; it < 60; ++it) {
      solver_->solve(mode, y);
      const double vy = linalg::dot(mode, y);
      const double next = 1.0 / vy;
      n = linalg::norm(y);
      for (int f = 0; f < nf; ++f) mode[f] = y[f] / n;
      if (it > 0 && std::abs(next - estimate) <= 1e-10 * std::abs(next)) break;
      estimate = next;
    }
    std::vector<double> Kv(nf);
    asm_->matrix().multiply(mode.data(), Kv.data());
    return linalg::dot(mode, Kv);  // Rayleigh quotient of the converged vector
  }

  // ---- one step ----

  // Newton corrector from x. With a plane (Riks), iterates in the hyperplane normal to it in the
  // scaled norm; without, at fixed lambda. Leaves ev_ evaluated (with K_ff) at the converged x.
  bool correct(Point& x, const Tangent* plane, int& iterations, std::vector<double>& history) {
    double previous = INFINITY;
    int growth = 0, its = 0;
    int contacts = -1, halvings = 0;  // contact (issue 11)
    Point before;
    for (;;) {
      if (!evaluate(x)) return false;
      const double rel = ev_.relative_residual();
      // Contact (issue 11): an update that switched contacts on or off and raised the residual is
      // halved (Newton cycles across the kink of a grazing contact otherwise).
      if (m_.contact && its > 0 && rel > previous && ev_.contacts != contacts && halvings < 20) {
        for (int f = 0; f < m_.free(); ++f) x.u[m_.free_dofs[f]] = 0.5 * (before.u[m_.free_dofs[f]] + x.u[m_.free_dofs[f]]);
        x.lambda = 0.5 * (before.lambda + x.lambda);
        ++halvings;
        continue;
      }
      history.push_back(rel);
      if (rel <= o_.tolerance) {
        iterations += its;
        return true;
      }
      if (its >= o_.max_iterations) return false;
      if (rel > previous && ++growth >= 3) return false;  // diverging: cut the step back
      previous = rel;
      if (m_.contact) contacts = ev_.contacts, before = x;
      if (factorize() == linalg::FactorStatus::singular) return false;
      rhs_.resize(ev_.residual.size());
      for (std::size_t f = 0; f < rhs_.size(); ++f) rhs_[f] = -ev_.residual[f];
      solver_->solve(rhs_, du_);
      double dl = 0;
      if (plane) {
        const auto v = velocity();
        dl = -wdot(plane->u, du_) / (wdot(plane->u, v) + psi2_ * plane->lambda);
        for (std::size_t f = 0; f < du_.size(); ++f) du_[f] += dl * v[f];
      }
      for (int f = 0; f < m_.free(); ++f) x.u[m_.free_dofs[f]] += du_[f];
      x.lambda += dl;
      ++its;
      ++summary_.iterations;
    }
  }

  bool crossed_end(double lambda) const { return (lambda - o_.lambda_end) * dir_ >= 0; }

  // From the equilibrium x0 with tangent t0, a step of length sigma: arc length (riks) or lambda
  // increment (newton). With `land`, a step that passes lambda_end is redone at lambda_end.
  bool advance(const Solved& s0, const Tangent& t0, double sigma, bool land, Solved& out) {
    const Point& x0 = s0.x;
    out = Solved{};
    Point x = x0;
    if (riks_) {
      for (int f = 0; f < m_.free(); ++f) x.u[m_.free_dofs[f]] += sigma * t0.u[f];
      x.lambda += sigma * t0.lambda;
      const Point predicted = x;
      if (!correct(x, &t0, out.iterations, out.history)) return false;
      if (jumped(x0, predicted, x)) return false;
      if (land && crossed_end(x.lambda)) {
        // Land exactly on lambda_end: Newton at fixed lambda from the interpolated state.
        const double t = (o_.lambda_end - x0.lambda) / (x.lambda - x0.lambda);
        for (int f = 0; f < m_.free(); ++f) {
          const int d = m_.free_dofs[f];
          x.u[d] = x0.u[d] + t * (x.u[d] - x0.u[d]);
        }
        x.lambda = o_.lambda_end;
        if (!correct(x, nullptr, out.iterations, out.history)) return false;
        out.landed = true;
      }
    } else {
      double l1 = x0.lambda + dir_ * sigma;
      // A running sum of increments misses lambda_end by round-off: that is the last step, not a
      // tiny extra one.
      if (land && (crossed_end(l1) || std::abs(l1 - o_.lambda_end) <= 1e-9 * o_.step)) {
        l1 = o_.lambda_end;
        out.landed = true;
      }
      for (int f = 0; f < m_.free(); ++f) x.u[m_.free_dofs[f]] += (l1 - x0.lambda) * t0.u[f] / t0.lambda;
      x.lambda = l1;
      if (!correct(x, nullptr, out.iterations, out.history)) return false;
    }
    // Contact (issue 11): a grain that would jump past another is a step too long.
    if (m_.contact && assembly::closest_approach(m_, x0.u, x.u) < assembly::closest_allowed) return false;
    out.x = std::move(x);
    keep(out);
    // A change of the contact set is a kink of the path, where the trapezoid does not hold (issue 11).
    if (!riks_ && s0.contacts == out.contacts && !same_branch(s0, out)) return false;
    if (factorize() == linalg::FactorStatus::singular) {
      out.negative = negative_;
      out.singular = true;
      out.t = t0;
      return true;
    }
    out.negative = negative_;
    out.t = normalised({velocity(), 1.0});
    if (mdot(out.t, t0) < 0) flip(out.t);  // never turn back
    return true;
  }

  // A corrector that moved the state farther than the predictor did has left the branch it started
  // on (a jump over a fold to another branch): the step is treated as not converged.
  bool jumped(const Point& x0, const Point& predicted, const Point& x) const {
    double moved = 0, corrected = 0;
    for (int f = 0; f < m_.free(); ++f) {
      const int d = m_.free_dofs[f];
      moved += weight_[f] * (predicted.u[d] - x0.u[d]) * (predicted.u[d] - x0.u[d]);
      corrected += weight_[f] * (x.u[d] - predicted.u[d]) * (x.u[d] - predicted.u[d]);
    }
    moved += psi2_ * (predicted.lambda - x0.lambda) * (predicted.lambda - x0.lambda);
    corrected += psi2_ * (x.lambda - predicted.lambda) * (x.lambda - predicted.lambda);
    return corrected > moved;
  }

  // Load control: along one branch the potential at equilibrium obeys dPi/dlambda = R - f.u, so
  // its increment must match the trapezoid of that; a jump over a fold to another branch releases
  // a finite energy that no small increment matches (the predictor is unbounded near the fold, so
  // the distance test of Riks cannot see it).
  bool same_branch(const Solved& a, const Solved& b) const {
    const double Pa = a.stretch + a.bend + a.slide + a.contact - a.x.lambda * a.load_displacement;
    const double Pb = b.stretch + b.bend + b.slide + b.contact - b.x.lambda * b.load_displacement;
    const double Ga = a.reaction - a.load_displacement, Gb = b.reaction - b.load_displacement;
    const double dl = b.x.lambda - a.x.lambda;
    const double mismatch = std::abs((Pb - Pa) - 0.5 * (Ga + Gb) * dl);
    return mismatch <= 0.05 * 0.5 * (std::abs(Ga) + std::abs(Gb)) * std::abs(dl) + 1e-12 * (std::abs(Pa) + std::abs(Pb));
  }

  // Copies the evaluation at the converged point (later evaluations overwrite ev_).
  void keep(Solved& s) const {
    s.load_displacement = load_displacement(m_, s.x.u);
    s.stretch = ev_.stretch;
    s.bend = ev_.bend;
    s.slide = ev_.slide;
    s.contact = ev_.contact, s.contacts = ev_.contacts;  // issue 11
    s.reaction = ev_.reaction;
    s.residual = ev_.relative_residual();
  }

  double lambda_scale(double lambda) const { return std::max(std::abs(lambda), 1e-6 * std::abs(o_.lambda_end)); }

  // ---- critical points ----

  // A fold between s0 (sigma = 0) and s1 (sigma = ds): regula falsi (Illinois) on dlambda/ds, until
  // |lambda - lambda_fold| <= max|dlambda/ds| * bracket <= 1e-7 |lambda|.
  Solved locate_limit(const Solved& s0, const Tangent& t0, double ds, Solved s1) {
    double a = 0, b = ds, fa = t0.lambda, fb = s1.t.lambda;
    Solved best = s1, before;
    bool a_interior = false;
    int side = 0;
    for (int it = 0; it < 60; ++it) {
      if (std::max(std::abs(fa), std::abs(fb)) * (b - a) <= 1e-7 * lambda_scale(best.x.lambda)) break;
      double c = b - fb * (b - a) / (fb - fa);
      if (!(c > a && c < b)) c = 0.5 * (a + b);
      Solved sc;
      if (!advance(s0, t0, c, false, sc)) {
        c = 0.5 * (a + b);
        if (!advance(s0, t0, c, false, sc)) break;
      }
      if (sc.singular) return sc;  // singular to working precision: the fold itself
      const double fc = sc.t.lambda;
      if (sign(fc) == sign(fb)) {
        b = c;
        fb = fc;
        if (side == -1) fa *= 0.5;
        side = -1;
      } else {
        a = c;
        fa = fc;
        if (side == 1) fb *= 0.5;
        side = 1;
        before = sc;
        a_interior = true;
      }
      if (std::abs(fc) <= std::abs(best.t.lambda)) best = std::move(sc);
    }
    return a_interior ? before : best;  // the before side, as for bifurcations
  }

  // A bifurcation between s0 and s1, which cross exactly one eigenvalue: the side of each trial point
  // is decided by its inertia; trial points come from the secant (Illinois) on the eigenvalue nearest
  // zero when its signs bracket as the crossing says, by bisection otherwise; until
  // |lambda_a - lambda_b| <= 1e-7 |lambda|. A trial point that is singular is the critical point.
  Solved locate_bifurcation(const Solved& s0, const Tangent& t0, double ds, Solved s1) {
    const int before = s0.negative, upward = s1.negative > before ? 1 : -1;
    s1.mu = nearest_eigenvalue(mode_);  // s1's factorisation is the current one
    s1.mode = mode_;
    Solved sa;
    if (!advance(s0, t0, 0.0, false, sa)) return s1;
    sa.mu = nearest_eigenvalue(mode_);
    sa.mode = mode_;
    double a = 0, b = ds, fa = sa.mu, fb = s1.mu;
    Solved sb = std::move(s1);
    bool a_interior = false;
    int side = 0;
    for (int it = 0; it < 100; ++it) {
      if (std::abs(sb.x.lambda - sa.x.lambda) <= 1e-7 * lambda_scale(sb.x.lambda)) break;
      double c = 0.5 * (a + b);
      if (upward * fa > 0 && upward * fb < 0) {  // the crossing eigenvalue goes from sign(upward) to -sign(upward)
        const double secant = b - fb * (b - a) / (fb - fa);
        if (secant > a && secant < b) c = secant;
      }
      Solved sc;
      if (!advance(s0, t0, c, false, sc)) break;
      if (sc.singular) return sc;
      sc.mu = nearest_eigenvalue(mode_);
      sc.mode = mode_;
      if (sc.negative == before) {
        a = c;
        fa = sc.mu;
        if (side == 1) fb *= 0.5;
        side = 1;
        sa = std::move(sc);
        a_interior = true;
      } else {
        b = c;
        fb = sc.mu;
        if (side == -1) fa *= 0.5;
        side = -1;
        sb = std::move(sc);
      }
    }
    // The before side: its inertia is the one the path had, and it is as close as the other.
    return a_interior ? sa : sb;
  }

  // The new branch at a simple bifurcation: the null vector, made M-orthogonal to the current
  // tangent, as the tangent; its sign makes the largest component positive (a choice, documented).
  Tangent switch_tangent(const Solved& sc) const {
    const Tangent& t = sc.t;
    const double c = wdot(sc.mode, t.u) / mdot(t, t);
    Tangent n{sc.mode, -c * t.lambda};
    for (std::size_t f = 0; f < n.u.size(); ++f) n.u[f] -= c * t.u[f];
    n = normalised(std::move(n));
    std::size_t big = 0;
    for (std::size_t f = 0; f < n.u.size(); ++f)
      if (std::abs(n.u[f]) > std::abs(n.u[big])) big = f;
    if (n.u[big] < 0) flip(n);
    return n;
  }

  // ---- failure of interactions ----

  // Contact (issue 11): past a fold of a failure's ramp there is no equilibrium nearby (a piece
  // resting on contacts snaps). Descends the potential at fixed lambda to the next stable state:
  // steps -(K_ff + mu W)^-1 r, kept when Pi does not grow, mu quartered after each kept step and
  // quadrupled after each refused one (Levenberg-Marquardt), so the end is Newton's.
  bool descend(Point& x, int& iterations, std::vector<double>& history) {
    if (!evaluate(x) || m_.free() == 0) return false;
    const auto potential = [&](const Point& p) { return ev_.energy() - p.lambda * load_displacement(m_, p.u); };
    double pi = potential(x), rel = ev_.relative_residual(), diagonal = 0;
    const auto& K0 = asm_->matrix();
    for (int f = 0; f < K0.n; ++f) diagonal += std::abs(K0.values[K0.colptr[f + 1] - 1]) / weight_[f];
    double mu = 1e-2 * diagonal / K0.n;
    for (int it = 0; it < 400; ++it) {
      history.push_back(rel);
      if (rel <= o_.tolerance) return true;
      linalg::SymmetricMatrix K = asm_->matrix();
      for (int f = 0; f < K.n; ++f) K.values[K.colptr[f + 1] - 1] += mu * weight_[f];  // diagonal: last of its column
      if (asm_->patterns() != patterns_seen_) solver_->new_pattern(), patterns_seen_ = asm_->patterns();
      if (solver_->factorize(K) != linalg::FactorStatus::positive_definite) {
        mu *= 4;
        continue;
      }
      rhs_.resize(ev_.residual.size());
      for (std::size_t f = 0; f < rhs_.size(); ++f) rhs_[f] = -ev_.residual[f];
      solver_->solve(rhs_, du_);
      Point y = x;
      for (int f = 0; f < m_.free(); ++f) y.u[m_.free_dofs[f]] += du_[f];
      ++summary_.iterations;
      const bool finite = evaluate(y);
      const double pi_y = potential(y), rel_y = ev_.relative_residual();
      // Near the minimum Pi changes below its own round-off: a smaller residual decides there.
      if (finite && (pi_y < pi || (rel_y < rel && pi_y <= pi + 1e-12 * std::abs(pi)))) {
        x = std::move(y), pi = pi_y, rel = rel_y, mu *= 0.25;
        ++iterations;
      } else {
        mu *= 4;
        evaluate(x);
      }
    }
    return false;
  }

  struct Overload {
    double ratio = 0;  // largest measure / threshold of the pair
    int pair = -1;
    const char* criterion = "none";
  };

  // The most loaded pair that can still fail at u; with `hits`, also every pair at >= at_least.
  Overload overload(const std::vector<double>& u, std::vector<Overload>* hits = nullptr,
                    double at_least = INFINITY) const {
    Overload worst;
    for (std::size_t p = 0; p < m_.pairs.size(); ++p) {
      if (!active_[p]) continue;
      const energies::PairState st = assembly::pair_state(m_, p, u);
      const auto& L = m_.limits[p];
      const auto e = energies::strains(m_.geometry[p], st);
      Overload o{0, static_cast<int>(p), "none"};
      const auto consider = [&](double measure, double limit, const char* name) {
        if (std::isfinite(limit) && measure / limit > o.ratio) o = {measure / limit, static_cast<int>(p), name};
      };
      consider(m_.stretch_both_signs ? std::abs(e.stretch) : e.stretch, L.stretch, "stretch");
      consider(std::abs(e.slide), L.slide, "slide");
      consider(std::abs(e.bend), L.bend, "bend");
      if (std::isfinite(L.energy)) consider(energies::energy(m_.geometry[p], m_.constants[p], st).total(), L.energy, "energy");
      if (hits && o.ratio >= at_least) hits->push_back(o);
      if (o.ratio > worst.ratio) worst = o;
    }
    return worst;
  }

  // The first threshold reached between s0 (below) and s1 (at or over): regula falsi (Illinois) on
  // the largest ratio minus one, until |lambda_a - lambda_b| <= 1e-7 |lambda|.
  Solved locate_failure(const Solved& s0, const Tangent& t0, double ds, Solved s1) {
    double a = 0, b = ds, fa = overload(s0.x.u).ratio - 1, fb = overload(s1.x.u).ratio - 1;
    Solved sa, sb = std::move(s1);
    int side = 0;
    for (int it = 0; it < 100; ++it) {
      const double la = a == 0 ? s0.x.lambda : sa.x.lambda;
      if (std::abs(sb.x.lambda - la) <= 1e-7 * lambda_scale(sb.x.lambda) || fb <= 1e-12) break;
      double c = b - fb * (b - a) / (fb - fa);
      if (!(c > a && c < b)) c = 0.5 * (a + b);
      Solved sc;
      if (!advance(s0, t0, c, false, sc) || sc.singular) break;
      const double fc = overload(sc.x.u).ratio - 1;
      if (fc >= 0) {
        b = c, fb = fc, sb = std::move(sc);
        if (side == -1) fa *= 0.5;
        side = -1;
      } else {
        a = c, fa = fc, sa = std::move(sc);
        if (side == 1) fb *= 0.5;
        side = 1;
      }
    }
    return a > 0 && -fa < fb ? sa : sb;
  }

  // Tangent components follow their unknowns when the free set changes.
  Tangent remap(const Tangent& t, const std::vector<int>& old_free_dofs) const {
    Tangent r{std::vector<double>(m_.free(), 0.0), t.lambda};
    for (std::size_t f = 0; f < old_free_dofs.size(); ++f)
      if (const int g = m_.free_index[old_free_dofs[f]]; g >= 0) r.u[g] = t.u[f];
    return r;
  }

  // From the located state sc: the pairs at their threshold fail; equilibrium is found again at the
  // same lambda by ramping their stiffness to zero (so a brittle break needs no dynamic jump), clusters
  // cut loose are pinned in their free rigid modes, and pairs the new state overloads fail in turn
  // (worst first) until none is. Each settled state is recorded with event = failure.
  bool settle(Solved& cur, Tangent& t0, std::string& why) {
    std::vector<Overload> hits;
    overload(cur.x.u, &hits, 1 - 1e-6);
    while (!hits.empty()) {
      std::vector<energies::PairConstants> k;
      for (const auto& h : hits) {
        active_[h.pair] = 0;
        m_.intact[h.pair] = 0;  // a contact candidate at once (issue 11)
        k.push_back(m_.constants[h.pair]);
      }
      Point x = cur.x;
      double tau = 0, dtau = 1;
      int its = 0;
      std::vector<double> hist;
      bool pinned = false, leapt = false;
      while (tau < 1) {
        const double next = std::min(1.0, tau + dtau);
        for (std::size_t h = 0; h < hits.size(); ++h)
          m_.constants[hits[h].pair] = {(1 - next) * k[h].a, (1 - next) * k[h].b, (1 - next) * k[h].c};
        if (next == 1 && !pinned) {
          pinned = true;
          const auto support = assembly::rigid_support(m_, active_, &x.u);  // contacts hold too (issue 11)
          if (!support.pins.empty()) {
            const auto old_free = m_.free_dofs;
            assembly::freeze(m_, support.pins, x.u);
            summary_.pinned += static_cast<int>(support.pins.size());
            rebuild();
            t0 = remap(t0, old_free);
          }
        }
        Point y = x;
        hist.clear();
        if (leapt ? descend(y, its, hist) : correct(y, nullptr, its, hist)) {
          x = std::move(y);
          tau = next;
          dtau = std::min(1.0, 2 * dtau);
        } else if ((dtau *= 0.5) < 1.0 / 1024) {
          // Contact (issue 11): a ramp that stalls has met a fold (a piece snaps): the rest at once,
          // by descent to the next stable state.
          if (m_.contact && !leapt) {
            leapt = true;
            dtau = 1 - tau;
            continue;
          }
          why = fmt::format("after pair {} failed at lambda = {:.17g}, no equilibrium was found with its stiffness "
                            "ramped down to {:.3g} of its value",
                            hits[0].pair, cur.x.lambda, 1 - tau);
          return false;
        }
      }
      Solved out;
      out.x = std::move(x);
      out.iterations = its;
      out.history = std::move(hist);
      keep(out);
      out.singular = factorize() == linalg::FactorStatus::singular;
      out.negative = negative_;
      out.t = t0;
      if (!out.singular && m_.free() > 0) {
        out.t = normalised({velocity(), 1.0});
        if (mdot(out.t, t0) < 0) flip(out.t);
      }
      std::vector<std::pair<int, std::string>> broken;
      for (const auto& h : hits) broken.push_back({h.pair, h.criterion});
      if (!record(out, Event::failure, 0, "", broken)) return false;
      cur = std::move(out);
      hits.clear();
      const Overload worst = overload(cur.x.u, &hits, 1.0);  // the cascade: the worst first
      std::erase_if(hits, [&](const Overload& h) { return h.ratio < worst.ratio * (1 - 1e-6); });
    }
    return true;
  }

  // Principal direction and spread of the broken pairs' reference midpoints.
  void measure_band() {
    const auto& b = summary_.broken;
    if (b.size() < 3) return;
    double mx = 0, my = 0;
    for (const auto& x : b) {
      mx += 0.5 * (m_.grains[m_.pairs[x.pair].i].x + m_.grains[m_.pairs[x.pair].j].x);
      my += 0.5 * (m_.grains[m_.pairs[x.pair].i].y + m_.grains[m_.pairs[x.pair].j].y);
    }
    mx /= b.size(), my /= b.size();
    double sxx = 0, syy = 0, sxy = 0;
    for (const auto& x : b) {
      const double dx = 0.5 * (m_.grains[m_.pairs[x.pair].i].x + m_.grains[m_.pairs[x.pair].j].x) - mx;
      const double dy = 0.5 * (m_.grains[m_.pairs[x.pair].i].y + m_.grains[m_.pairs[x.pair].j].y) - my;
      sxx += dx * dx, syy += dy * dy, sxy += dx * dy;
    }
    sxx /= b.size(), syy /= b.size(), sxy /= b.size();
    const double angle = 0.5 * std::atan2(2 * sxy, sxx - syy);  // principal axis
    summary_.band_angle = angle * 180 / M_PI;
    if (summary_.band_angle <= -90) summary_.band_angle += 180;
    // Width from the interquartile range of the offsets across the axis (w = 2 IQR for a uniform
    // band): scattered failures away from the band barely move it, unlike a standard deviation.
    std::vector<double> offset;
    for (const auto& x : b) {
      const double dx = 0.5 * (m_.grains[m_.pairs[x.pair].i].x + m_.grains[m_.pairs[x.pair].j].x) - mx;
      const double dy = 0.5 * (m_.grains[m_.pairs[x.pair].i].y + m_.grains[m_.pairs[x.pair].j].y) - my;
      offset.push_back(-std::sin(angle) * dx + std::cos(angle) * dy);
    }
    std::sort(offset.begin(), offset.end());
    const auto quantile = [&](double q) {
      const double at = q * (offset.size() - 1);
      const std::size_t k = static_cast<std::size_t>(at);
      return k + 1 < offset.size() ? offset[k] + (at - k) * (offset[k + 1] - offset[k]) : offset.back();
    };
    summary_.band_width = 2 * (quantile(0.75) - quantile(0.25));
  }

  // ---- the path ----

  Summary follow(Solved s0, Loop& loop) {
    auto& [ds, t0, neg_ref, lambda_sign, fresh_branch, refinements] = loop;
    while (summary_.steps < o_.max_steps) {
      save(s0, loop);
      Solved s1;
      if (!advance(s0, t0, ds, true, s1)) {
        ++summary_.cutbacks;
        ds *= 0.5;
        if (ds < o_.min_step * o_.step) {
          const double last = s1.history.empty() ? NAN : s1.history.back();
          return finish(Termination::no_convergence,
                        riks_ ? fmt::format("riks: no equilibrium found beyond lambda = {:.17g} (arc-length step "
                                            "cut back to {:.3g} < min_step * step; last relative residual {:.3g})",
                                            s0.x.lambda, ds, last)
                              : fmt::format("newton (load control): no equilibrium found beyond lambda = {:.17g} "
                                            "(increment cut back to {:.3g}; last relative residual {:.3g}): the "
                                            "path likely turns back in lambda here (a limit point); method = "
                                            "\"riks\" passes it",
                                            s0.x.lambda, ds, last));
        }
        continue;
      }
      if (s1.singular) {
        record(s1, Event::none, ds);
        return finish(Termination::singular,
                      fmt::format("K_ff is singular at lambda = {:.17g} (step {}): the path cannot be continued "
                                  "from there",
                                  s1.x.lambda, step_ - 1));
      }
      if (!m_.limits.empty() && overload(s1.x.u).ratio >= 1) {
        // A pair reaches its threshold within the step: cut it back to where it first does.
        Solved sc = locate_failure(s0, t0, ds, std::move(s1));
        if (!record(sc, Event::none, arc(s0, sc))) return stopped(sc);
        std::string why;
        t0 = sc.t;
        if (!settle(sc, t0, why)) return why.empty() ? stopped(sc) : finish(Termination::no_convergence, why);
        if (m_.free() == 0) return all_prescribed(sc);
        t0 = sc.t;
        neg_ref = sc.negative;
        lambda_sign = sign(sc.t.lambda);
        refinements = 0;
        s0 = std::move(sc);
        continue;
      }
      Event event = Event::none;
      if (!fresh_branch) {
        if (riks_ && sign(s1.t.lambda) != lambda_sign) event = Event::limit;
        else if (s1.negative != neg_ref) event = Event::bifurcation;
      }
      if (event == Event::limit) {
        Solved sc = locate_limit(s0, t0, ds, s1);
        const double along = arc(s0, sc);
        if (!record(sc, Event::limit, along, "passed")) return stopped(sc);
        lambda_sign = sign(s1.t.lambda);
        neg_ref = s1.negative;
        refinements = 0;
        t0 = sc.t;
        s0 = std::move(sc);
        continue;
      }
      if (event == Event::bifurcation && std::abs(s1.negative - neg_ref) > 1 && refinements < 40) {
        ds *= 0.5;  // one crossing per step, so that "simple" is judged from well-separated points
        ++refinements;
        continue;
      }
      if (event == Event::bifurcation) {
        Solved sc = locate_bifurcation(s0, t0, ds, s1);
        const bool simple = std::abs(s1.negative - neg_ref) == 1;
        const bool switching = riks_ && simple && o_.branch == scene::Branch::switch_branch;
        const char* branch = switching ? "switched" : !riks_ ? "stayed (load control cannot switch)"
                                       : !simple ? "stayed (not simple)" : "stayed";
        if (!record(sc, Event::bifurcation, arc(s0, sc), branch)) return stopped(sc);
        if (switching) {
          t0 = switch_tangent(sc);
          fresh_branch = true;
        } else {
          t0 = sc.t;
          neg_ref = s1.negative;
        }
        ds = std::min(std::ldexp(ds, refinements), o_.max_step * o_.step);  // undo the halvings that isolated it
        refinements = 0;
        s0 = std::move(sc);
        continue;
      }
      if (!record(s1, Event::none, arc(s0, s1))) return stopped(s1);
      if (s1.landed) return finish(Termination::reached_end, fmt::format("the path reached lambda_end = {:.17g}", o_.lambda_end));
      neg_ref = s1.negative;
      lambda_sign = sign(s1.t.lambda);
      fresh_branch = false;
      refinements = 0;
      if (riks_) {
        ds *= std::clamp(std::sqrt(double(o_.target_iterations) / std::max(s1.iterations, 1)), 0.5, 2.0);
        ds = std::clamp(ds, o_.min_step * o_.step, o_.max_step * o_.step);
      }  // load control keeps its increment; once cut back it stays cut back
      t0 = s1.t;
      s0 = std::move(s1);
    }
    return finish(Termination::step_limit, fmt::format("max_steps = {} reached at lambda = {:.17g} before lambda_end",
                                                       o_.max_steps, s0.x.lambda));
  }

  double arc(const Solved& a, const Solved& b) const {
    Tangent d{std::vector<double>(m_.free()), b.x.lambda - a.x.lambda};
    for (int f = 0; f < m_.free(); ++f) d.u[f] = b.x.u[m_.free_dofs[f]] - a.x.u[m_.free_dofs[f]];
    return std::sqrt(mdot(d, d) / s0_);
  }

  bool record(const Solved& sv, Event event, double ds, const char* branch = "",
              const std::vector<std::pair<int, std::string>>& broken = {}) {
    Step s;
    for (const auto& [pair, criterion] : broken) {
      s.broken.push_back(pair);
      s.criteria.push_back(criterion);
      summary_.broken.push_back({pair, step_, sv.x.lambda, criterion});
    }
    s.step = step_;
    s.lambda = sv.x.lambda;
    s.stretch = sv.stretch;
    s.bend = sv.bend;
    s.slide = sv.slide;
    s.contact = sv.contact, s.contacts = sv.contacts;  // issue 11
    s.reaction = sv.reaction;
    s.load_displacement = sv.load_displacement;
    s.iterations = sv.iterations;
    s.residual = sv.residual;
    s.negative_eigenvalues = sv.negative;
    s.event = event;
    arc_ += ds;
    s.arc_length = arc_;
    s.dlambda_ds = sv.t.lambda;
    s.history = sv.history;
    s.u = sv.x.u;
    summary_.final_lambda = sv.x.lambda;
    if (step_ > 0) summary_.steps = step_;
    if (event == Event::limit || event == Event::bifurcation)
      summary_.critical.push_back({step_, sv.x.lambda, event, branch});
    ++step_;
    return observer_ ? observer_(s) : true;
  }

  // Failure left no free unknown: the rest of the path is the prescribed motion alone.
  Summary all_prescribed(Solved s) {
    s.x.lambda = o_.lambda_end;
    evaluate(s.x);
    keep(s);
    s.negative = 0;
    if (!record(s, Event::none, 0)) return stopped(s);
    return finish(Termination::reached_end,
                  fmt::format("every remaining unknown is prescribed or pinned after failures; the path reached "
                              "lambda_end = {:.17g}", o_.lambda_end));
  }

  Summary stopped(const Solved& s) { return finish(Termination::stopped, fmt::format("stopped at lambda = {:.17g}", s.x.lambda)); }

  Summary finish(Termination t, std::string message) {
    summary_.termination = t;
    summary_.message = std::move(message);
    linalg::SolverStats st = past_;  // those of solvers replaced after pinning, plus this one's
    st.add(solver_->stats());
    take_solver_stats(summary_, st);
    measure_band();
    summary_.total_seconds = std::chrono::duration<double>(Clock::now() - start_).count();
    return summary_;
  }

  assembly::Model m_;  // a copy: failure removes pairs and pins what it cuts loose
  const scene::PathOptions& o_;
  const Observer& observer_;
  const CheckpointSink& checkpoint_;
  std::unique_ptr<assembly::Assembler> asm_;
  std::unique_ptr<linalg::SparseSolver> solver_;
  linalg::SolverStats past_;  // of solvers replaced after pinning
  assembly::Evaluation ev_;
  const bool riks_;
  const int dir_;
  std::vector<char> active_;  // per pair: not failed
  std::vector<double> weight_, rhs_, du_, mode_;
  double psi2_ = 1, s0_ = 1, arc_ = 0;
  Tangent tangent_;
  int negative_ = 0, step_ = 0;
  int patterns_seen_ = 0;  // the Assembler's pattern count the solver analysed (issue 11)
  Clock::time_point start_;
  Summary summary_;
};

}  // namespace

Summary trace(const assembly::Model& model, const PathOptions& options, const Observer& observer,
              const CheckpointSink& checkpoint, const Checkpoint* resume) {
  options.validate();
  if (options.method == scene::Method::relax) return relax(model, options, observer);
  Tracer tracer(model, options, observer, checkpoint);
  return resume ? tracer.resume(*resume) : tracer.run();
}

}  // namespace lagrain::continuation

// Failure of interactions: the most loaded pair, the point on the step where the first threshold
// is reached (the one root finder), and settling there: the pairs let go at fixed lambda, clusters
// cut loose pinned, the cascade of pairs the new state overloads.
module;
#include <memory>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>
#include <fmt/format.h>
module lagrain.continuation;
import :tracer;
import lagrain.energies;
import lagrain.assembly;
import lagrain.linalg;

namespace lagrain::continuation {

namespace {
// sum_f |K_ff| / W_f over the diagonal: the scale of the shifts K + mu W of a damped descent.
double scaled_diagonal(const linalg::SymmetricMatrix& K, const std::vector<double>& w) {
  double sum = 0;
  for (int f = 0; f < K.n; ++f) sum += std::abs(K.values[K.colptr[f + 1] - 1]) / w[f];  // diagonal: last of its column
  return sum;
}

linalg::SymmetricMatrix shifted(linalg::SymmetricMatrix K, double mu, const std::vector<double>& w) {
  for (int f = 0; f < K.n; ++f) K.values[K.colptr[f + 1] - 1] += mu * w[f];
  return K;
}
}  // namespace

bool hold_where(assembly::FrictionState& start, const assembly::FrictionState& other, bool held) {
  bool any = false;
  for (auto& c : start.contacts) {
    if (!c.slipping || c.holds) continue;
    const auto at = std::lower_bound(other.contacts.begin(), other.contacts.end(), c,
                                     [](const auto& a, const auto& b) { return a.i < b.i || (a.i == b.i && a.j < b.j); });
    if (at != other.contacts.end() && at->i == c.i && at->j == c.j && (held ? at->holds : !at->slipping)) c.holds = any = true;
  }
  return any;
}

// The most loaded pair that can still fail at u; with `hits`, also every pair at >= at_least.
Overload Tracer::overload(const std::vector<double>& u, std::vector<Overload>* hits, double at_least) const {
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

// From the located state sc: the pairs at their threshold fail; equilibrium is found again at the
// same lambda by ramping their stiffness to zero (so a brittle break needs no dynamic jump), clusters
// cut loose are left to the assembly's pins, and pairs the new state overloads fail in turn
// (worst first) until none is. Each settled state is recorded with event = failure.
bool Tracer::settle(Solved& cur, Tangent& t0, std::string& why) {
  std::vector<Overload> hits;
  overload(cur.x.u, &hits, 1 - simultaneous_failure);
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
    bool leapt = false;
    while (tau < 1) {
      const double next = std::min(1.0, tau + dtau);
      for (std::size_t h = 0; h < hits.size(); ++h)
        m_.constants[hits[h].pair] = {(1 - next) * k[h].a, (1 - next) * k[h].b, (1 - next) * k[h].c};
      // K_ff lost stiffness: a factor from before is a stale preconditioner (issue 12). What the
      // failed pairs leave unheld is pinned by the assembly (docs/model.md, "Zero modes") once they are gone.
      ++model_version_;
      Point y = x;
      hist.clear();
      if (leapt ? descend(y, its, hist) : correct(y, nullptr, its, hist)) {
        x = std::move(y);
        tau = next;
        dtau = std::min(1.0, 2 * dtau);
      } else if ((dtau *= 0.5) < min_ramp) {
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
    out.singular = factorize(Refactor::equilibrium) == linalg::FactorStatus::singular;
    out.negative = negative_;
    oriented_tangent(out, t0);
    toward_end(out);
    std::vector<std::pair<int, std::string>> broken;
    for (const auto& h : hits) broken.push_back({h.pair, h.criterion});
    if (!record(out, Event::failure, 0, "", broken)) return false;
    cur = std::move(out);
    hits.clear();
    const Overload worst = overload(cur.x.u, &hits, 1.0);  // the cascade: the worst first
    std::erase_if(hits, [&](const Overload& h) { return h.ratio < worst.ratio * (1 - simultaneous_failure); });
  }
  return true;
}

// Contact (issue 11): past a fold of a failure's ramp there is no equilibrium nearby (a piece
// resting on contacts snaps). Descends the potential at fixed lambda to the next stable state:
// steps -(K_ff + mu W)^-1 r, kept when Pi does not grow, mu quartered (with friction halved) after
// each kept step and quadrupled after each refused one (Levenberg-Marquardt), so the end is Newton's.
// Friction: Pi of an increment adds the work its slip since the increment's start dissipates, and
// each kept step of the descent ends an increment (the snap's history, as an overdamped DEM has it):
// the next starts there, where Pi's slope is the residual exactly, so that every damped step short
// enough lowers it, and Pi plus the work dissipated falls from step to step. The caller's increment
// to x (a jump of the prescribed grains, a kick, a ramp) ends at x, so that the first step is one too.
double Tracer::potential(const Point& x) const {
  return ev_.energy() + ev_.friction_work - x.lambda * load_displacement(m_, x.u);
}

bool Tracer::descend(Point& x, int& iterations, std::vector<double>& history) {
  if (!evaluate(x) || m_.free() == 0) return false;
  const bool frictional = m_.friction > 0;
  if (frictional) restart_friction(x, ev_.contacts > 0);
  double pi = potential(x), rel = ev_.relative_residual();
  std::uint64_t signature = asm_->contact_signature();
  double mu = 1e-2 * scaled_diagonal(asm_->matrix(), weight_) / asm_->matrix().n;
  const auto take = [&](Point& to) {  // to, evaluated, is the descent's next point
    const auto before = std::move(x.friction);
    x = std::move(to);
    if (frictional) restart_friction(x, ev_.contacts > 0, before.get());
    pi = potential(x), rel = ev_.relative_residual();
    signature = asm_->contact_signature();
    ++iterations;
  };
  // A snap can carry a piece far, across many contacts: the budget renews while Pi keeps falling.
  // With friction the piece creeps as it slides, and its release is small beside Pi: the budget
  // renews too while that release goes on, or the residual halves.
  double mark = pi, mark_rel = rel;
  const double pi_start = pi;
  std::vector<double> r_x;  // friction: the residual at x
  assembly::FrictionState trial;  // friction: the state a step reached
  for (int it = 0, last = 0; it - last < descent_iterations && it < descent_limit; ++it) {
    if (pi < mark - descent_progress * std::abs(mark)) mark = pi, last = it;
    if (frictional && pi < mark - descent_progress * (pi_start - pi)) mark = pi, last = it;
    if (frictional && rel < 0.5 * mark_rel) mark_rel = rel, last = it;
    history.push_back(rel);
    if (rel <= o_.tolerance) return true;
    if (factorize(shifted(asm_->matrix(), mu, weight_), Refactor::descent, true) != linalg::FactorStatus::positive_definite) {
      mu *= 4;
      continue;
    }
    rhs_.resize(ev_.residual.size());
    for (std::size_t f = 0; f < rhs_.size(); ++f) rhs_[f] = -ev_.residual[f];
    solver_->solve(rhs_, du_);
    add_couplings({&du_});  // friction's slipping contacts: the damped step of the whole Jacobian
    Point y = x;
    for (int f = 0; f < m_.free(); ++f) y.u[m_.free_dofs[f]] += du_[f];
    ++summary_.iterations;
    if (frictional) r_x = ev_.residual;
    // Friction: Pi's change along a step to `to` (evaluated) by the trapezoid of r . du, exact to third
    // order where Pi's slope is r (x starts its increment) and free of Pi's round-off.
    const auto work = [&](const Point& to) {
      double w = 0;
      for (int f = 0; f < m_.free(); ++f) w += 0.5 * (r_x[f] + ev_.residual[f]) * (to.u[m_.free_dofs[f]] - x.u[m_.free_dofs[f]]);
      return w;
    };
    // A grain that would pass through another on the way is a step too long, as on the path.
    const bool finite = (!m_.contact || assembly::closest_approach(m_, x.u, y.u) >= assembly::closest_allowed) && evaluate(y);
    if (frictional && finite) trial = asm_->friction_state();
    const double pi_y = finite ? potential(y) : INFINITY, rel_y = finite ? ev_.relative_residual() : INFINITY;
    // Near the minimum Pi changes below its own round-off: a smaller residual decides there (with
    // friction, the work along the step).
    const double noise = 1e-12 * std::abs(pi);
    const auto lowers = [&](const Point& to, double pi_to) {  // after evaluate(to)
      return frictional ? pi_to < pi - noise || (pi_to <= pi + noise && work(to) < 0) : pi_to < pi;
    };
    if (finite && (lowers(y, pi_y) || (!frictional && rel_y < rel && pi_y <= pi + noise))) {
      mu *= frictional ? descent_relax_friction : descent_relax;
      take(y);
      continue;
    }
    // A step refused across a kink of contact: the smooth piece's model holds up to the first contact
    // that opens or closes on the way, so the step cut just past it lowers Pi, and the next one sees
    // the new set (else a grazing contact makes the damping grow without end).
    if (finite && m_.contact && asm_->contact_signature() != signature) {
      const double t = assembly::first_contact_change(m_, x.u, y.u);
      Point z = x;
      const double cut = std::min(1.0, t * (1 + 1e-9));
      for (int f = 0; f < m_.free(); ++f) z.u[m_.free_dofs[f]] += cut * du_[f];
      if (t < 1 && evaluate(z) && lowers(z, potential(z))) {
        take(z);
        continue;
      }
    }
    // Friction: contacts at the bound whose slip the refused step reversed hold in the next model
    // (K_ff their spring, the side of the kink the step went to), at the same damping, and in the
    // descent's later increments wherever they start at the bound again.
    if (auto start = frictional && finite ? std::make_shared<assembly::FrictionState>(*x.friction) : nullptr;
        start && hold_where(*start, trial, false)) {
      x.friction = std::move(start);
      evaluate(x);
      signature = asm_->contact_signature();
      continue;
    }
    mu *= 4;
    evaluate(x);
  }
  return false;
}

// A direction of negative curvature of K_ff at x (evaluated there) whose eigenvalue nearest zero is
// positive: the shift alpha of K_ff + alpha W where the inertia just turns positive (bisection on the
// factorisations' inertia), then inverse iteration on that factor, whose eigenvalue nearest zero is
// the negative one shifted. Returns v^T K_ff v of the unit vector (NAN if no shift is found).
double Tracer::negative_mode(const Point& x, std::vector<double>& mode) {
  const double diagonal = scaled_diagonal(asm_->matrix(), weight_) / std::max(asm_->matrix().n, 1);
  const auto definite = [&](double a) {
    return factorize(shifted(asm_->matrix(), a, weight_), Refactor::descent, true) == linalg::FactorStatus::positive_definite;
  };
  double lo = 0, hi = 1e-9 * diagonal;
  while (!definite(hi)) {
    lo = hi;
    if ((hi *= 10) > diagonal) return NAN;
  }
  for (int k = 0; k < shift_bisections; ++k) {
    const double mid = lo > 0 ? std::sqrt(lo * hi) : 0.5 * hi;
    (definite(mid) ? hi : lo) = mid;
  }
  definite(hi);
  mode.clear();
  return nearest_eigenvalue(x, mode);
}

// An unstable state where Riks stalls (its branch ends in a corner of contact, with no smooth way
// on) snaps, as it would under displacement control: a kick along its unstable mode (the nearest
// eigenvalue's, else the path's tangent), the sign that lowers the potential, then descent at fixed
// lambda to an equilibrium below it. Leaves out evaluated there. `held`: no kick along a negative
// mode lowered the potential (contacts at its kinks hold the state).
bool Tracer::snap(const Solved& s0, const Tangent& t0, Solved& out, bool& held) {
  Point x = s0.x;
  held = false;
  if (!evaluate(x) || m_.free() == 0 || factorize(Refactor::descent) == linalg::FactorStatus::singular) return false;
  const double pi0 = potential(x);
  std::vector<double> mode;
  double ev = nearest_eigenvalue(x, mode);
  if (!(ev < 0)) ev = negative_mode(x, mode);
  if (!(ev < 0)) mode = t0.u;
  const double size = std::sqrt(wdot(mode, mode) / s0_);
  if (!(size > 0)) return false;
  for (double kick = snap_kick * o_.step; kick >= 1e-3 * snap_kick * o_.step; kick *= 0.1) {
    Point best;
    double lowest = pi0;
    for (const double side : {1.0, -1.0}) {
      Point y = x;
      for (int f = 0; f < m_.free(); ++f) y.u[m_.free_dofs[f]] += side * kick / size * mode[f];
      if (!evaluate(y)) continue;
      if (const double pi = potential(y); pi < lowest) lowest = pi, best = std::move(y);
    }
    if (best.u.empty()) continue;
    int its = 0;
    std::vector<double> hist;
    if (!descend(best, its, hist)) return false;
    out = Solved{};
    out.x = std::move(best);
    out.iterations = its;
    out.history = std::move(hist);
    keep(out);
    return true;
  }
  held = ev < 0;  // a negative eigenvalue that no kick along its mode can use: grazing contacts hold it
  return false;
}

// The first threshold reached between s0 (below) and s1 (at or over): Illinois on the largest
// ratio minus one, until |lambda_a - lambda_b| <= locate_tolerance |lambda|.
Solved Tracer::locate_failure(const Solved& s0, const Tangent& t0, double ds, Solved s1) {
  Solved sa, sb = std::move(s1);
  bool a_interior = false;
  RootSearch search;
  Bracket br{0, ds, overload(s0.x.u).ratio - 1, overload(sb.x.u).ratio - 1};
  search.done = [&](const Bracket& now) {
    const double la = a_interior ? sa.x.lambda : s0.x.lambda;
    return std::abs(sb.x.lambda - la) <= locate_tolerance * lambda_scale(sb.x.lambda) || now.fb <= overload_resolved;
  };
  search.trial = [&](double c, double& fc) {
    Solved sc;
    if (!advance(s0, t0, c, false, sc)) return Side::failed;
    if (sc.singular) return Side::stop;
    fc = overload(sc.x.u).ratio - 1;
    if (fc >= 0) {
      sb = std::move(sc);
      return Side::upper;
    }
    sa = std::move(sc);
    a_interior = true;
    return Side::lower;
  };
  br = illinois(br, search);
  return a_interior && -br.fa < br.fb ? sa : sb;
}

}  // namespace lagrain::continuation

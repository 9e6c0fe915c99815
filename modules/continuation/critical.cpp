// Critical points: a fold (dlambda/ds changes sign) and a bifurcation (the inertia of K_ff changes
// with dlambda/ds keeping its sign) are located between two converged steps by the one root
// finder; at a simple bifurcation the path may leave the known branch (AUTO-07p style switching).
module;
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <utility>
#include <vector>
module lagrain.continuation;
import :tracer;

namespace lagrain::continuation {

// A fold between s0 (sigma = 0) and s1 (sigma = ds): Illinois on dlambda/ds, until
// |lambda - lambda_fold| <= max|dlambda/ds| * bracket <= locate_tolerance |lambda|.
// With `on_branch`, a trial point whose tangent turned as far as max_turn from t0 is refused (it
// converged onto the other branch through a branch point).
Solved Tracer::locate_limit(const Solved& s0, const Tangent& t0, double ds, Solved s1, bool on_branch) {
  Solved best = s1, before, fold;
  bool a_interior = false, singular = false;
  const int after_sign = sign(s1.t.lambda);
  RootSearch search;
  search.max_trials = limit_trials;
  search.done = [&](const Bracket& br) {
    return std::max(std::abs(br.fa), std::abs(br.fb)) * (br.b - br.a) <= locate_tolerance * lambda_scale(best.x.lambda);
  };
  search.trial = [&](double c, double& fc) {
    Solved sc;
    if (!advance(s0, t0, c, false, sc) || (on_branch && mdot(sc.t, t0) < max_turn * s0_)) return Side::failed;
    if (sc.singular) {  // the fold itself, to working precision; a singular factor miscounts the
      sc.negative = s0.negative;  // other eigenvalues' signs, which are those of the side it came from
      fold = std::move(sc);
      singular = true;
      return Side::stop;
    }
    fc = sc.t.lambda;
    const Side side = sign(fc) == after_sign ? Side::upper : Side::lower;
    if (side == Side::lower) before = sc, a_interior = true;
    if (std::abs(fc) <= std::abs(best.t.lambda)) best = std::move(sc);
    return side;
  };
  illinois({0, ds, t0.lambda, s1.t.lambda}, search);
  if (singular) return fold;
  return a_interior ? before : best;  // the before side, as for bifurcations
}

// A bifurcation between s0 and s1, which cross exactly one eigenvalue: the side of each trial point
// is decided by its inertia; trial points come from the secant (Illinois) on the eigenvalue nearest
// zero when its signs bracket as the crossing says, by bisection otherwise; until
// |lambda_a - lambda_b| <= locate_tolerance |lambda|. A trial point that is singular is the point.
// With `beyond`, also the closest point on the far side (a path that stays goes on from there, so
// that its next step does not cross the same eigenvalue again).
Solved Tracer::locate_bifurcation(const Solved& s0, const Tangent& t0, double ds, Solved s1, Solved* beyond) {
  const int before = s0.negative, upward = s1.negative > before ? 1 : -1;
  s1.mu = nearest_eigenvalue(mode_);  // s1's factorisation is the current one
  s1.mode = mode_;
  Solved sa;
  if (!advance(s0, t0, 0.0, false, sa)) return s1;
  sa.mu = nearest_eigenvalue(mode_);
  sa.mode = mode_;
  Solved sb = std::move(s1), point;
  bool a_interior = false, singular = false;
  RootSearch search;
  search.done = [&](const Bracket&) {
    return std::abs(sb.x.lambda - sa.x.lambda) <= locate_tolerance * lambda_scale(sb.x.lambda);
  };
  // The crossing eigenvalue goes from sign(upward) to -sign(upward): otherwise bisect.
  search.secant_ok = [&](const Bracket& br) { return upward * br.fa > 0 && upward * br.fb < 0; };
  search.trial = [&](double c, double& fc) {
    Solved sc;
    if (!advance(s0, t0, c, false, sc)) return Side::failed;
    if (sc.singular) {  // the point itself, to working precision; a singular factor miscounts the
      sc.negative = before;  // other eigenvalues' signs, which are those of the side it came from
      sc.mu = 0;
      sc.mode = mode_;
      point = std::move(sc);
      singular = true;
      return Side::stop;
    }
    sc.mu = nearest_eigenvalue(mode_);
    sc.mode = mode_;
    fc = sc.mu;
    if (sc.negative == before) {
      sa = std::move(sc);
      a_interior = true;
      return Side::lower;
    }
    sb = std::move(sc);
    return Side::upper;
  };
  illinois({0, ds, sa.mu, sb.mu}, search);
  if (singular) {
    if (beyond) *beyond = point, beyond->negative = sb.negative;  // going on, it is on the far side
    return point;
  }
  if (beyond) *beyond = sb;
  // The before side: its inertia is the one the path had, and it is as close as the other.
  return a_interior ? sa : sb;
}

// At a bifurcation point the bordered matrix is singular (its null space is two-dimensional:
// the known branch's tangent and the new one), so the tangent computed there is an arbitrary
// mixture of the two. Both branches' directions lie in span{t, (phi, 0)} for the mode phi of the
// eigenvalue nearest zero: the known branch's is the member of that plane nearest the tangent t0
// the step came along, the new branch's the member M-orthogonal to it.
Tangent Tracer::known_tangent(const Solved& sc, const Tangent& t0) const {
  const auto [e1, e2] = null_plane(sc);
  const double k1 = mdot(t0, e1) / s0_, k2 = mdot(t0, e2) / s0_;
  return normalised(combine(e1, k1, e2, k2));
}

// The new branch at a simple bifurcation: the direction of the null plane M-orthogonal to the
// known tangent. Its sign makes the largest component positive (a choice, documented); the other
// half of the branch is its opposite.
Tangent Tracer::switch_tangent(const Solved& sc, const Tangent& known) const {
  const auto [e1, e2] = null_plane(sc);
  const double k1 = mdot(known, e1) / s0_, k2 = mdot(known, e2) / s0_;
  Tangent n = normalised(combine(e1, -k2, e2, k1));
  std::size_t big = 0;
  for (std::size_t f = 0; f < n.u.size(); ++f)
    if (std::abs(n.u[f]) > std::abs(n.u[big])) big = f;
  if (n.u[big] < 0) flip(n);
  return n;
}

// a x + b y, component by component.
Tangent Tracer::combine(const Tangent& x, double a, const Tangent& y, double b) {
  Tangent r{std::vector<double>(x.u.size()), a * x.lambda + b * y.lambda};
  for (std::size_t f = 0; f < r.u.size(); ++f) r.u[f] = a * x.u[f] + b * y.u[f];
  return r;
}

// span{(phi, 0), t} at sc, M-orthonormalised (Gram-Schmidt from phi, which is exact).
std::pair<Tangent, Tangent> Tracer::null_plane(const Solved& sc) const {
  const Tangent e1 = normalised({sc.mode, 0.0});
  const Tangent e2 = normalised(combine(sc.t, 1.0, e1, -mdot(sc.t, e1) / s0_));
  return {e1, e2};
}

// Whether s, the first state of a new branch from the bifurcation point b, has left the known
// branch: its distance from the known tangent line through b exceeds its distance along it (on
// the known branch the first is of second order in the second).
bool Tracer::left_branch(const Solved& b, const Tangent& known, const Solved& s) const {
  Tangent d{std::vector<double>(m_.free()), s.x.lambda - b.x.lambda};
  for (int f = 0; f < m_.free(); ++f) d.u[f] = s.x.u[m_.free_dofs[f]] - b.x.u[m_.free_dofs[f]];
  const double along = mdot(d, known) / mdot(known, known);
  const double off2 = mdot(d, d) / s0_ - along * along * mdot(known, known) / s0_;
  return std::sqrt(std::max(off2, 0.0)) > std::abs(along) * std::sqrt(mdot(known, known) / s0_);
}

// The first step of a new branch from the bifurcation point b: predictor b + ds n, corrector in the
// hyperplane at distance ds from b along n, parallel to the known tangent (n is M-orthogonal to
// it), so the known branch can meet it only far away. Halved until the state has left the known
// branch; false if it never did.
bool Tracer::leave(const Solved& b, Loop& loop, Solved& out) {
  for (int attempt = 0; attempt <= switch_tries; ++attempt, loop.ds *= 0.5) {
    if (!advance(b, loop.t0, loop.ds, true, out) || out.singular) continue;
    if (left_branch(b, loop.known, out)) return true;
  }
  return false;
}

}  // namespace lagrain::continuation

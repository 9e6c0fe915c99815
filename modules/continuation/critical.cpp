// Critical points: what a step crossed (the sign of the bordered determinant and the inertia),
// and the location of a fold (dlambda/ds changes sign) or a bifurcation (the inertia of K_ff
// changes) between two converged steps by the one root finder.
module;
#include <memory>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <utility>
#include <vector>
module lagrain.continuation;
import :tracer;

namespace lagrain::continuation {

// While a critical point is located the corrector is direct: there K_ff is singular by construction,
// and GMRES on the factor of a nearby state leaves errors its near-null mode magnifies (a symmetric
// path located at a symmetry-breaking bifurcation drifted off symmetry by 1.8e-6 instead of 5e-10).
struct DirectOnly {
  bool& flag;
  bool was;
  explicit DirectOnly(bool& f) : flag(f), was(std::exchange(f, true)) {}
  ~DirectOnly() { flag = was; }
};

// A fold between s0 (sigma = 0) and s1 (sigma = ds): Illinois on dlambda/ds, until
// |lambda - lambda_fold| <= max|dlambda/ds| * bracket <= locate_tolerance |lambda|.
// With `on_branch`, a trial point whose tangent turned as far as max_turn from t0 is refused (it
// converged onto the other branch through a branch point).
Solved Tracer::locate_limit(const Solved& s0, const Tangent& t0, double ds, Solved s1, bool on_branch) {
  const DirectOnly direct(direct_only_);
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
  const DirectOnly direct(direct_only_);
  const int before = s0.negative, after = s1.negative, upward = after > before ? 1 : -1;
  s1.mu = nearest_eigenvalue(s1.x, mode_);  // s1's factorisation is the current one
  s1.mode = mode_;
  Solved sa;
  if (!advance(s0, t0, 0.0, false, sa)) return s1;
  sa.mu = nearest_eigenvalue(sa.x, mode_);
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
    sc.mu = nearest_eigenvalue(sc.x, mode_);
    sc.mode = mode_;
    fc = sc.mu;
    // Within a factorisation's round-off of zero (eps times K's entries, times a growth allowance) the
    // inertia may count the crossing eigenvalue on the wrong side; mu, exact to its own size, says,
    // when it is the crossing eigenvalue: the bracket's ends have its two signs and their modes are
    // this one (past several crossings another eigenvalue can be nearer zero).
    const auto same_mode = [&](const Solved& e) {
      return e.mode.size() == sc.mode.size() && std::abs(linalg::dot(e.mode, sc.mode)) >= same_mode_overlap;
    };
    if ((sc.negative == before || sc.negative == after) && upward * sa.mu > 0 && upward * sb.mu < 0 &&
        same_mode(sa) && same_mode(sb) && std::abs(sc.mu) <= inertia_round_off * largest_entry())
      sc.negative = upward * sc.mu > 0 ? before : after;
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


// What the step from the loop's references to s1 crossed. The sign of the bordered Jacobian's
// determinant is (-1)^(negative eigenvalues) sign(dlambda/ds): at a fold both factors change, at a
// branch point one. A branch point where dlambda/ds turns (the inertia unchanged) is where a
// switched branch meets another: an asymmetric branch of a symmetric arch rejoining its symmetric
// path, whose two halves meet there.
Crossing Tracer::crossing(const Solved& s1, const Loop& loop) const {
  const bool turned = riks_ && sign(s1.t.lambda) != loop.lambda_sign;
  const int crossed = std::abs(s1.negative - loop.neg_ref);
  if (turned && crossed == 1) return Crossing::fold;
  if (turned && crossed == 0) return Crossing::turning_branch_point;
  if (turned && loop.refinements >= max_refinements) return crossed % 2 ? Crossing::fold : Crossing::branch_point;
  return turned || crossed > 0 ? Crossing::branch_point : Crossing::none;
}

}  // namespace lagrain::continuation

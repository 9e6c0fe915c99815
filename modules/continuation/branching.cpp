// Branch switching, AUTO-07p style: the null plane at a bifurcation point, the known branch's
// tangent and the new direction in it, the first step that must leave the known branch, and the
// path's events at a bifurcation (switch or stay) and where two branches meet.
module;
#include <memory>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <optional>
#include <utility>
#include <vector>
#include <fmt/format.h>
module lagrain.continuation;
import :tracer;
import lagrain.scene;
import lagrain.linalg;

namespace lagrain::continuation {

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

std::optional<Summary> Tracer::on_bifurcation(Solved& s0, Solved s1, Loop& loop) {
  const int before = loop.neg_ref, after = s1.negative;
  const bool turned = riks_ && sign(s1.t.lambda) != loop.lambda_sign;  // with several crossings: separate them
  if ((std::abs(after - before) > 1 || turned) && loop.refinements < max_refinements) {
    loop.ds *= 0.5;  // one crossing per step, so that "simple" is judged from well-separated points
    ++loop.refinements;
    return std::nullopt;
  }
  Solved far;
  Solved sc = locate_bifurcation(s0, loop.t0, loop.ds, std::move(s1), &far);
  sc.t = known_tangent(sc, loop.t0);  // the tangent computed at the point itself is not defined
  const bool simple = std::abs(after - before) == 1;
  const bool switching = riks_ && simple && o_.branch == scene::Branch::switch_branch;
  const char* what = switching ? "switched" : !riks_ ? "stayed (load control cannot switch)"
                                : !simple ? "stayed (not simple)" : "stayed";
  if (!record(sc, Event::bifurcation, arc(s0, sc), what, {}, before, after)) return stopped(sc);
  loop.ds = std::min(std::ldexp(loop.ds, loop.refinements), o_.max_step * o_.step);  // undo the isolating halvings
  loop.refinements = 0;
  if (riks_ && simple) {
    Loop seed = loop;
    seed.t0 = switch_tangent(sc, sc.t);
    seed.known = sc.t;
    summary_.branch_points.push_back(branch_point(sc, seed, after));
  }
  if (switching) {
    loop.known = sc.t;  // the references are set by the switch's first step
    loop.t0 = switch_tangent(sc, sc.t);
    s0 = std::move(sc);
  } else {  // from the far side, along the known branch
    far.t = sc.t;
    const int lambda_sign = sign(sc.t.lambda);
    go_on(s0, std::move(far), loop, after, lambda_sign);
  }
  return std::nullopt;
}

// A branch point where dlambda/ds turns and the inertia does not: located as a fold is (on
// dlambda/ds, with trial points that fell onto the other branch refused); with branch = "switch"
// the path takes the other branch through it, the half leading away from where the arriving
// branch began; otherwise it goes on through it along the branch it came on.
std::optional<Summary> Tracer::on_turning_branch_point(Solved& s0, Solved s1, Loop& loop) {
  const int negative = s1.negative, lambda_sign = sign(s1.t.lambda);
  Solved sc = locate_limit(s0, loop.t0, loop.ds, std::move(s1), true);
  evaluate(sc.x);  // its factorisation, for the mode (a singular one keeps the last mode)
  if (factorize(Refactor::mode) != linalg::FactorStatus::singular) sc.mu = nearest_eigenvalue(sc.x, mode_);
  sc.mode = mode_;
  sc.t = known_tangent(sc, loop.t0);
  const bool switching = o_.branch == scene::Branch::switch_branch;
  const char* what = switching ? "switched (branches meet)" : "passed (branches meet; stayed)";
  if (!record(sc, Event::bifurcation, arc(s0, sc), what, {}, loop.neg_ref, negative)) return stopped(sc);
  Loop seed = loop;
  seed.t0 = switch_tangent(sc, sc.t);
  // The half that leads away from where the arriving branch began (the tangent it arrived with is
  // orthogonal to the other branch there and cannot tell).
  Tangent away{std::vector<double>(m_.free()), sc.x.lambda - loop.origin.lambda};
  for (int f = 0; f < m_.free(); ++f)
    away.u[f] = sc.x.u[m_.free_dofs[f]] - (loop.origin.u.empty() ? 0.0 : loop.origin.u[m_.free_dofs[f]]);
  if (mdot(seed.t0, away) < 0) flip(seed.t0);
  seed.known = sc.t;
  summary_.branch_points.push_back(branch_point(sc, seed, negative));
  if (switching) {
    loop.known = seed.known;
    loop.t0 = seed.t0;
    s0 = std::move(sc);
  } else {
    go_on(s0, std::move(sc), loop, negative, lambda_sign);
  }
  return std::nullopt;
}

// The first step of a switched branch; if it never leaves the known branch, the path stays on it.
std::optional<Summary> Tracer::on_switch(Solved& s0, Loop& loop) {
  const double ds = loop.ds;
  Solved s1;
  if (leave(s0, loop, s1)) {
    loop.known = {};
    loop.origin = s0.x;  // the new branch begins at the bifurcation point
    return on_regular(s0, std::move(s1), loop);  // the references of the new branch, from its first state
  }
  if (summary_.critical.empty())  // a branch point of the diagram: there is nothing to stay on
    return finish(Termination::no_convergence,
                  fmt::format("the first step from the branch point at lambda = {:.17g} did not leave the known "
                              "branch (tried down to arc length {:.3g})",
                              s0.x.lambda, loop.ds));
  auto& point = summary_.critical.back();
  point.branch = "switch failed (the first step fell back onto the known branch): stayed";
  loop.t0 = loop.known;
  loop.known = {};
  loop.ds = ds;
  loop.neg_ref = point.after;
  loop.lambda_sign = sign(loop.t0.lambda);
  return std::nullopt;
}

// A new branch's start at a bifurcation: a path state that begins a record of its own.
PathState Tracer::branch_point(const Solved& sc, const Loop& seed, int after) const {
  PathState c = state(sc, seed);
  c.step = 0, c.arc = 0, c.steps = 0, c.iterations = 0, c.cutbacks = 0;
  c.critical.clear();
  c.broken.clear();
  c.neg_ref = after, c.lambda_sign = sign(seed.t0.lambda);
  c.mode = sc.mode;
  return c;
}

}  // namespace lagrain::continuation

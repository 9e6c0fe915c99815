// The path loop: from the reference state (or a path state), one step after another, each
// converged step recorded, the events that end a step (a failure threshold, a fold, a bifurcation,
// the first step of a switched branch) each handled by a function of its own; and the path state.
module;
#include <memory>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <optional>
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

Summary Tracer::run() {
  start_ = Clock::now();
  Solved s0;
  s0.x = {std::vector<double>(m_.dofs(), 0.0), 0.0};
  if (!evaluate(s0.x)) return finish(Termination::no_convergence, "non-finite energy at the reference state");
  if (m_.friction > 0) keep(s0);  // friction: the contacts there start their history (K_ff with them)
  s0.history = {ev_.relative_residual()};
  if (factorize(Refactor::reference) == linalg::FactorStatus::singular) {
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
  Loop loop{o_.step, s0.t, s0.negative, sign(s0.t.lambda), 0, {}, {}};
  return follow(std::move(s0), loop);
}

// Goes on from a path state: the model's split and the failed pairs as they were, the last
// equilibrium re-evaluated (the same numbers: assembly is deterministic), the loop state restored.
// A state with step 0 (a branch point) starts a new record: its equilibrium is step 0.
Summary Tracer::start(const PathState& c) {
  start_ = Clock::now();
  if (c.u.size() != static_cast<std::size_t>(m_.dofs()) || c.active.size() != m_.pairs.size())
    return finish(Termination::no_convergence,
                  fmt::format("the path state ({} unknowns, {} pairs) is not one of this model ({}, {})", c.u.size(),
                              c.active.size(), m_.dofs(), m_.pairs.size()));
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
  if (m_.friction > 0) {
    auto state = std::make_shared<assembly::FrictionState>(c.friction);
    state->u = c.u;  // the path state's u is the friction state's
    s0.x.friction = std::move(state);
  }
  if (!evaluate(s0.x)) return finish(Termination::no_convergence, "the path state's equilibrium is not finite");
  keep(s0);
  if (s0.pinned != c.pins)
    return finish(Termination::no_convergence,
                  fmt::format("the path state pins {} components, this model pins {} at its equilibrium: it is "
                              "not a state of this model", c.pins.size(), s0.pinned.size()));
  s0.singular = factorize(Refactor::reference) == linalg::FactorStatus::singular;
  s0.negative = negative_;
  s0.t = {c.tangent, c.tangent_lambda};
  s0.history = {s0.residual};
  summary_.final_lambda = c.lambda;
  if (c.step == 0 && !record(s0, Event::none, 0)) return stopped(s0);
  Loop loop{c.ds, s0.t, c.neg_ref, c.lambda_sign, c.refinements, {c.known, c.known_lambda}, {c.origin, c.origin_lambda}};
  return follow(std::move(s0), loop);
}

PathState Tracer::state(const Solved& s0, const Loop& l) const {
  PathState c;
  c.step = step_, c.arc = arc_, c.ds = l.ds;
  c.neg_ref = l.neg_ref, c.lambda_sign = l.lambda_sign, c.refinements = l.refinements;
  c.lambda = s0.x.lambda, c.u = s0.x.u;
  c.tangent_lambda = l.t0.lambda, c.tangent = l.t0.u;
  c.mode = mode_, c.active = active_;
  c.prescribed_dofs = m_.prescribed_dofs, c.ubar = m_.ubar, c.u0 = m_.u0;
  c.psi2 = psi2_, c.s0 = s0_;
  c.steps = summary_.steps, c.iterations = summary_.iterations, c.cutbacks = summary_.cutbacks;
  c.pinned = summary_.pinned, c.critical = summary_.critical, c.broken = summary_.broken;
  c.pins = s0.pinned;
  c.known_lambda = l.known.lambda, c.known = l.known.u;
  c.contact_pattern = asm_->pattern_contacts();  // contact (issue 11)
  if (s0.x.friction) c.friction.contacts = s0.x.friction->contacts, c.friction.dissipated = s0.x.friction->dissipated;
  c.origin_lambda = l.origin.lambda, c.origin = l.origin.u;
  return c;
}

// The next step starts from `next`, along its tangent, with its inertia and lambda direction.
void Tracer::go_on(Solved& s0, Solved next, Loop& loop, int negative, int lambda_sign) {
  loop.t0 = next.t;
  loop.neg_ref = negative;
  loop.lambda_sign = lambda_sign;
  loop.refinements = 0;
  s0 = std::move(next);
}

Summary Tracer::follow(Solved s0, Loop& loop) {
  while (summary_.steps < o_.max_steps) {
    if (checkpoint_) checkpoint_(state(s0, loop));
    std::optional<Summary> end;
    if (!loop.known.u.empty()) {
      end = on_switch(s0, loop);
    } else {
      Solved s1;
      if (!advance(s0, loop.t0, loop.ds, true, s1)) {
        end = on_cut_back(s0, s1, loop);
      } else if (s1.singular) {
        record(s1, Event::none, loop.ds);
        return finish(Termination::singular,
                      fmt::format("K_ff is singular at lambda = {:.17g} (step {}): the path cannot be continued "
                                  "from there",
                                  s1.x.lambda, step_ - 1));
      } else if (riks_ && !s1.kinked && mdot(s1.t, loop.t0) < max_turn * s0_ && loop.refinements < max_refinements) {
        // (a kink of contact turns the tangent too, by what a pinned or released grain does: no corner)
        ++loop.refinements;  // the tangent turned too far within one step: it may have cut a corner
        loop.ds *= 0.5;      // from one branch to another at a branch point; take it in smaller steps
      } else if (!m_.limits.empty() && overload(s1.x.u).ratio >= 1) {
        end = on_failure(s0, std::move(s1), loop);
      } else if (snapping_ && s1.negative > 0 && s0.negative == 0) {
        end = on_instability(s0, std::move(s1), loop);
      } else if (const Crossing c = crossing(s1, loop); c != Crossing::none && s1.kinked) {
        end = on_kink_crossing(s0, std::move(s1), loop);
      } else if (c == Crossing::fold) {
        end = on_limit(s0, std::move(s1), loop);
      } else if (c == Crossing::turning_branch_point) {
        end = on_turning_branch_point(s0, std::move(s1), loop);
      } else if (c == Crossing::branch_point) {
        end = on_bifurcation(s0, std::move(s1), loop);
      } else {
        end = on_regular(s0, std::move(s1), loop);
      }
    }
    if (end) return *end;
  }
  return finish(Termination::step_limit, fmt::format("max_steps = {} reached at lambda = {:.17g} before lambda_end",
                                                     o_.max_steps, s0.x.lambda));
}

// A path whose Riks steps shrink at kinks of contact (contacts that open and close within a step,
// grains pinned and released). Stable: the next state at fixed lambda, `step` further, by descent of
// the potential from the last one, as a quasi-static DEM increment would find it; a failure threshold
// passed on the way is located by bisection on the increment, then settled as any other. Unstable:
// it snaps (Tracer::snap) at its lambda.
bool Tracer::descent_step(Solved& s0, Loop& loop, std::optional<Summary>& end) {
  const double room = o_.lambda_end - s0.x.lambda;
  double dl = std::min(std::abs(o_.step * loop.t0.lambda), std::abs(room));
  const auto at = [&](double increment, Solved& out) {
    Point y = s0.x;
    y.lambda = std::abs(increment) == std::abs(room) ? o_.lambda_end : s0.x.lambda + dir_ * increment;
    int its = 0;
    std::vector<double> hist;
    if (!descend(y, its, hist)) return false;
    out = Solved{};
    out.x = std::move(y);
    out.iterations = its;
    out.history = std::move(hist);
    keep(out);
    out.landed = out.x.lambda == o_.lambda_end;
    return true;
  };
  Solved s1;
  bool failing = false, held = false;
  const bool snapped = s0.negative > 0 && snap(s0, loop.t0, s1, held);
  if (s0.negative > 0 && !snapped && !held) return false;
  if (snapped) {  // unstable: it snaps, and the thresholds it passes fail where it lands
    failing = !m_.limits.empty() && overload(s1.x.u).ratio >= 1;
    ++summary_.snaps;
  } else {
    // Stable, or unstable in its contact set but held by grazing contacts (no kick along its mode
    // lowers the potential: a minimum of the potential with its kinks): on at the next lambda.
    if (!(dl > 0) || (!held && sign(loop.t0.lambda) * sign(room) < 0)) return false;
    for (int h = 0; !at(dl, s1); ++h) {
      if (h == descent_halvings) return false;
      dl *= 0.5;
    }
    failing = !m_.limits.empty() && overload(s1.x.u).ratio >= 1;
    ++summary_.descents;
  }
  if (failing && !snapped) {  // the first threshold on the way, to locate_tolerance in lambda
    double lo = 0, hi = dl;
    Solved below = s0;
    while (hi - lo > locate_tolerance * lambda_scale(s0.x.lambda + hi)) {
      const double mid = 0.5 * (lo + hi);
      Solved sm;
      if (!at(mid, sm)) break;
      if (overload(sm.x.u).ratio >= 1) hi = mid, s1 = std::move(sm);
      else lo = mid, below = std::move(sm);
    }
  }
  s1.landed = s1.landed && !failing;
  s1.reached = snapped ? Reached::snap : Reached::descent;
  s1.singular = factorize(Refactor::equilibrium) == linalg::FactorStatus::singular;
  s1.negative = negative_;
  oriented_tangent(s1, loop.t0);
  toward_end(s1);
  loop.ds = o_.step;
  if (failing) {
    if (!record(s1, Event::none, arc(s0, s1))) return end = stopped(s1), true;
    std::string why;
    Tangent t0 = s1.t;
    if (!settle(s1, t0, why)) return end = why.empty() ? stopped(s1) : finish(Termination::no_convergence, why), true;
    const int negative = s1.negative, lambda_sign = sign(s1.t.lambda);
    go_on(s0, std::move(s1), loop, negative, lambda_sign);
    return true;
  }
  end = on_regular(s0, std::move(s1), loop);
  loop.ds = o_.step;
  return true;
}

std::optional<Summary> Tracer::on_cut_back(Solved& s0, const Solved& s1, Loop& loop) {
  ++summary_.cutbacks;
  loop.ds *= 0.5;
  if (riks_ && m_.contact && loop.ds < descent_below * o_.step && loop.known.u.empty()) {
    std::optional<Summary> end;
    if (descent_step(s0, loop, end)) return end;
  }
  if (loop.ds >= o_.min_step * o_.step) return std::nullopt;
  const double last = s1.history.empty() ? NAN : s1.history.back();
  return finish(Termination::no_convergence,
                riks_ ? fmt::format("riks: no equilibrium found beyond lambda = {:.17g} (arc-length step cut back "
                                    "to {:.3g} < min_step * step; last relative residual {:.3g})",
                                    s0.x.lambda, loop.ds, last)
                      : fmt::format("newton (load control): no equilibrium found beyond lambda = {:.17g} (increment "
                                    "cut back to {:.3g}; last relative residual {:.3g}): the path likely turns back "
                                    "in lambda here (a limit point); method = \"riks\" passes it",
                                    s0.x.lambda, loop.ds, last));
}

std::optional<Summary> Tracer::on_regular(Solved& s0, Solved s1, Loop& loop) {
  if (!record(s1, Event::none, arc(s0, s1))) return stopped(s1);
  if (s1.landed)
    return finish(Termination::reached_end, fmt::format("the path reached lambda_end = {:.17g}", o_.lambda_end));
  if (riks_) {
    // Iterations spent on a kink of contact say nothing of the path's curvature: no shrinking for them.
    const double growth = std::sqrt(double(o_.target_iterations) / std::max(s1.iterations, 1));
    loop.ds *= std::clamp(s1.kinked ? std::max(growth, 1.0) : growth, min_growth, max_growth);
    loop.ds = std::clamp(loop.ds, o_.min_step * o_.step, o_.max_step * o_.step);
  }  // load control keeps its increment; once cut back it stays cut back
  const int negative = s1.negative, lambda_sign = sign(s1.t.lambda);
  go_on(s0, std::move(s1), loop, negative, lambda_sign);
  return std::nullopt;
}

// A pair reaches its threshold within the step: cut it back to where it first does, and settle.
std::optional<Summary> Tracer::on_failure(Solved& s0, Solved s1, Loop& loop) {
  Solved sc = locate_failure(s0, loop.t0, loop.ds, std::move(s1));
  if (!record(sc, Event::none, arc(s0, sc))) return stopped(sc);
  std::string why;
  Tangent t0 = sc.t;
  if (!settle(sc, t0, why)) return why.empty() ? stopped(sc) : finish(Termination::no_convergence, why);
  if (m_.free() == 0) return all_prescribed(sc);
  const int negative = sc.negative, lambda_sign = sign(sc.t.lambda);
  go_on(s0, std::move(sc), loop, negative, lambda_sign);
  std::optional<Summary> end;
  if (snapping_ && negative > 0) descent_step(s0, loop, end);  // the failures left it unstable: it snaps
  return end;
}

// unstable = "snap": the step lost stability. Its first unstable state, to kink_resolution in arc
// length (bisection on the step: the inertia has no root to interpolate), is recorded and snaps to
// the stable state below at its lambda; where no descent finds one, the path follows the branch.
std::optional<Summary> Tracer::on_instability(Solved& s0, Solved s1, Loop& loop) {
  double lo = 0, hi = loop.ds;
  while (hi - lo > kink_resolution * o_.step) {
    const double mid = 0.5 * (lo + hi);
    Solved sm;
    if (!advance(s0, loop.t0, mid, false, sm) || sm.singular) break;
    if (sm.negative > 0) hi = mid, s1 = std::move(sm);
    else lo = mid;
  }
  if (!record(s1, Event::none, arc(s0, s1))) return stopped(s1);
  const int negative = s1.negative, lambda_sign = sign(s1.t.lambda);
  go_on(s0, std::move(s1), loop, negative, lambda_sign);
  std::optional<Summary> end;
  descent_step(s0, loop, end);
  return end;
}

// A step across a kink of contact that changed the inertia or turned lambda: first made short enough
// to tell a critical point of a smooth stretch (a shorter step separates it from the kink) from the
// kink itself; at kink_resolution the change is the kink's, neither a fold nor a bifurcation, and the
// path goes on with the new inertia and direction.
std::optional<Summary> Tracer::on_kink_crossing(Solved& s0, Solved s1, Loop& loop) {
  if (loop.ds > kink_resolution * o_.step) {
    loop.ds *= 0.5;
    return std::nullopt;
  }
  ++summary_.kink_crossings;
  return on_regular(s0, std::move(s1), loop);
}

std::optional<Summary> Tracer::on_limit(Solved& s0, Solved s1, Loop& loop) {
  Solved sc = locate_limit(s0, loop.t0, loop.ds, s1);
  if (!record(sc, Event::limit, arc(s0, sc), "passed", {}, loop.neg_ref, s1.negative)) return stopped(sc);
  go_on(s0, std::move(sc), loop, s1.negative, sign(s1.t.lambda));  // the references of the far side
  return std::nullopt;
}

bool Tracer::record(const Solved& sv, Event event, double ds, const char* branch,
                    const std::vector<std::pair<int, std::string>>& broken, int before, int after) {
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
  s.reached = sv.reached;
  arc_ += ds;
  s.arc_length = arc_;
  s.dlambda_ds = sv.t.lambda;
  s.tangent = sv.t.u;
  s.history = sv.history;
  s.u = sv.x.u;
  s.pinned = sv.pinned, s.pin_causes = sv.pin_causes;
  s.friction = sv.x.friction, s.slipping = sv.slipping;
  if (sv.x.friction)
    summary_.slipping = sv.slipping, summary_.frictional_contacts = static_cast<int>(sv.x.friction->contacts.size()),
    summary_.dissipated = sv.x.friction->dissipated;
  summary_.pinned_rotation = static_cast<int>(std::count(sv.pin_causes.begin(), sv.pin_causes.end(), 0));
  summary_.pinned_rattler = static_cast<int>(std::count(sv.pin_causes.begin(), sv.pin_causes.end(), 1));
  summary_.pinned_floppy = static_cast<int>(std::count(sv.pin_causes.begin(), sv.pin_causes.end(), 2));
  summary_.pinned = std::max(summary_.pinned, static_cast<int>(sv.pinned.size()));
  summary_.final_lambda = sv.x.lambda;
  if (step_ > 0) summary_.steps = step_;
  if (event == Event::limit || event == Event::bifurcation)
    summary_.critical.push_back({step_, sv.x.lambda, event, branch, before, after});
  ++step_;
  return observer_ ? observer_(s) : true;
}

// Failure left no free unknown: the rest of the path is the prescribed motion alone.
Summary Tracer::all_prescribed(Solved s) {
  s.x.lambda = o_.lambda_end;
  evaluate(s.x);
  keep(s);
  s.negative = 0;
  if (!record(s, Event::none, 0)) return stopped(s);
  return finish(Termination::reached_end,
                fmt::format("every remaining unknown is prescribed or pinned after failures; the path reached "
                            "lambda_end = {:.17g}", o_.lambda_end));
}

Summary trace(const assembly::Model& model, const scene::PathOptions& options, const Observer& observer,
              const CheckpointSink& checkpoint, const PathState* start) {
  options.validate();
  if (options.method == scene::Method::relax) return relax(model, options, observer);
  Tracer tracer(model, options, observer, checkpoint);
  return start ? tracer.start(*start) : tracer.run();
}

}  // namespace lagrain::continuation

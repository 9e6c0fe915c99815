// One step of the path: the Newton corrector (in the hyperplane normal to the predictor for Riks,
// at fixed lambda for load control), the predictor of each strategy, landing on lambda_end, and
// the tests that reject a step which jumped to another branch.
module;
#include <memory>
#include <algorithm>
#include <cstdint>
#include <cmath>
#include <utility>
#include <vector>
module lagrain.continuation;
import :tracer;
import lagrain.linalg;
import lagrain.assembly;
import lagrain.energies;

namespace lagrain::continuation {

// Newton corrector from x. With a plane (Riks), iterates in the hyperplane normal to it in the
// scaled norm; without, at fixed lambda. Leaves ev_ evaluated (with K_ff) at the converged x.
bool Tracer::correct(Point& x, const Tangent* plane, int& iterations, std::vector<double>& history) {
  double previous = INFINITY;
  int growth = 0, its = 0;
  std::uint64_t contacts = 0;  // contact (issue 11): the active set and the pins, as a signature
  int halvings = 0;
  Point before;
  kinked_ = false;
  for (;;) {
    if (!evaluate(x)) return false;
    const double rel = ev_.relative_residual();
    const bool switched = m_.contact && its > 0 && asm_->contact_signature() != contacts;
    kinked_ |= switched;
    // Contacts that open or close within the contact law's round-off band move the residual by up to
    // their force there, k e (r_i + r_j) each: a rise below that is the law's round-off, not divergence.
    const double band = switched ? m_.contact_stiffness * energies::contact_round_off * 2 * m_.length_scale *
                                       std::sqrt(std::max(ev_.contacts, 1)) / ev_.reference_norm
                                 : 0.0;
    const bool rose = rel > previous + band;
    // Contact (issue 11): an update that switched contacts on or off (or one on and another off, or
    // pinned another component) and raised the residual is halved (Newton cycles across the kink of a
    // grazing contact otherwise).
    if (switched && rose && halvings < 20) {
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
    if (rose && ++growth >= diverging_growths) return false;  // diverging: cut the step back
    previous = rel;
    if (m_.contact) contacts = asm_->contact_signature(), before = x;
    double dl = 0;
    if (!newton_update(plane, rel, dl)) return false;
    for (int f = 0; f < m_.free(); ++f) x.u[m_.free_dofs[f]] += du_[f];
    x.lambda += dl;
    ++its;
    ++summary_.iterations;
  }
}

bool Tracer::crossed_end(double lambda) const { return (lambda - o_.lambda_end) * dir_ >= 0; }

// From the equilibrium x0 with tangent t0, a step of length sigma: arc length (riks) or lambda
// increment (newton). With `land`, a step that passes lambda_end is redone at lambda_end.
bool Tracer::advance(const Solved& s0, const Tangent& t0, double sigma, bool land, Solved& out) {
  const Point& x0 = s0.x;
  out = Solved{};
  Point x = x0;
  if (riks_ && land && land_at_end(s0, t0, sigma, out)) {
    x = out.x;
  } else if (riks_) {
    out = Solved{};
    pin_reference_ = &s0.pinned, pins_moved_ = false;
    for (int f = 0; f < m_.free(); ++f) x.u[m_.free_dofs[f]] += sigma * t0.u[f];
    x.lambda += sigma * t0.lambda;
    const Point predicted = x;
    const bool converged = correct(x, &t0, out.iterations, out.history);
    pin_reference_ = nullptr;
    if (!converged) return false;
    // A component pinned or released within the step (docs/model.md, Zero modes) moves as the tangent could
    // not foresee: a kink of the path, as a contact that opens, not a jump to another branch.
    if (jumped(x0, predicted, x) && !pins_moved_) return false;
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
    if (land && (crossed_end(l1) || std::abs(l1 - o_.lambda_end) <= land_roundoff * o_.step)) {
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
  out.kinked = kinked_ || (m_.contact && out.signature != s0.signature);
  // A change of the contact set is a kink of the path, where the trapezoid does not hold (issue 11).
  if (!riks_ && s0.contacts == out.contacts && !same_branch(s0, out)) return false;
  out.singular = factorize(Refactor::equilibrium) == linalg::FactorStatus::singular;
  out.negative = negative_;
  oriented_tangent(out, t0);
  if (out.kinked) orient_at_kink(s0, out);
  return true;
}

// A Riks step whose predictor passes lambda_end, first as Newton at lambda_end itself from the
// predictor cut there (no longer than the arc asked): Riks there converges to another lambda and
// lands with a Newton solve more. It stands only on the same branch (the energy's trapezoid, as
// load control's steps); else the step goes by Riks. Leaves out.x, out.landed and the counts.
bool Tracer::land_at_end(const Solved& s0, const Tangent& t0, double sigma, Solved& out) {
  const double dl = o_.lambda_end - s0.x.lambda;
  if (!(t0.lambda * dl > 0) || !crossed_end(s0.x.lambda + sigma * t0.lambda)) return false;
  Point x = s0.x;
  for (int f = 0; f < m_.free(); ++f) x.u[m_.free_dofs[f]] += dl / t0.lambda * t0.u[f];
  x.lambda = o_.lambda_end;
  if (!correct(x, nullptr, out.iterations, out.history)) return false;
  out.x = std::move(x);
  keep(out);
  if (!same_branch(s0, out)) return false;
  out.landed = true;
  return true;
}

// A corrector that moved the state farther than the predictor did has left the branch it started
// on (a jump over a fold to another branch): the step is treated as not converged.
bool Tracer::jumped(const Point& x0, const Point& predicted, const Point& x) const {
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
bool Tracer::same_branch(const Solved& a, const Solved& b) const {
  // Friction: the work the prescribed motion does is stored or dissipated.
  const auto spent = [](const Solved& s) { return s.x.friction ? s.x.friction->dissipated : 0.0; };
  const double Pa = a.stretch + a.bend + a.slide + a.contact + spent(a) - a.x.lambda * a.load_displacement;
  const double Pb = b.stretch + b.bend + b.slide + b.contact + spent(b) - b.x.lambda * b.load_displacement;
  const double Ga = a.reaction - a.load_displacement, Gb = b.reaction - b.load_displacement;
  const double dl = b.x.lambda - a.x.lambda;
  const double mismatch = std::abs((Pb - Pa) - 0.5 * (Ga + Gb) * dl);
  // The reactions are known to the residual's tolerance (grains pushed at zero force leave only that).
  double ubar = 0;
  for (double v : m_.ubar) ubar += v * v;
  const double known = o_.tolerance * std::max(a.reference, b.reference) * std::sqrt(ubar) * std::abs(dl);
  return mismatch <= energy_mismatch * 0.5 * (std::abs(Ga) + std::abs(Gb)) * std::abs(dl) + known +
                         1e-12 * (std::abs(Pa) + std::abs(Pb));  // plus the energies' round-off
}

// The step between two states in the scaled norm.
double Tracer::arc(const Solved& a, const Solved& b) const {
  Tangent d{std::vector<double>(m_.free()), b.x.lambda - a.x.lambda};
  for (int f = 0; f < m_.free(); ++f) d.u[f] = b.x.u[m_.free_dofs[f]] - a.x.u[m_.free_dofs[f]];
  return std::sqrt(mdot(d, d) / s0_);
}

}  // namespace lagrain::continuation

// Critical points: bifurcations of a perfect Euler column against an eigen-analysis of its trivial
// path and against the elastica; folds of an arch; methods that must fail there, failing well.
#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <vector>
import lagrain.scene;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.continuation;
import lagrain.testing;

using namespace lagrain;
using testing::trace_all;
using testing::Traced;
using scene::SelectKind;

namespace {

// A vertical chain of n touching grains (spacing 1): the base clamped, the top pushed down by
// `shortening` * lambda, free to move sideways and to turn (Euler's clamped-free column).
// EI = b * spacing: the rotational spring b over one spacing.
scene::Scene column(int n, double shortening, double a = 1e5, double b = 1.0, double c = 1e5) {
  auto sc = testing::lattice(1, n);
  sc.interactions.a = a;
  sc.interactions.b = b;
  sc.interactions.c = c;
  sc.constraints.push_back(testing::constrain(SelectKind::bottom, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(SelectKind::top, {}, std::nullopt, -shortening, std::nullopt));
  return sc;
}

// Negative eigenvalues of K_ff on the column's trivial path (uniform compression), by dense eigen-solve.
int trivial_inertia(const assembly::Model& m, int n, double shortening, double lambda) {
  std::vector<double> u(m.dofs(), 0.0);
  for (int k = 0; k < n; ++k) u[3 * k + 1] = -lambda * shortening * k / (n - 1);
  assembly::Assembler as(m);
  assembly::Evaluation ev;
  as.evaluate(u, lambda, true, ev);
  // The trivial path is an equilibrium at every lambda, to the round-off a * eps * L of its forces.
  REQUIRE(ev.relative_residual() < 1e-9);
  const auto eig = linalg::dense_eigenvalues(as.matrix());
  return static_cast<int>(std::count_if(eig.begin(), eig.end(), [](double e) { return e < 0; }));
}

// The lambda where the trivial path's inertia first exceeds `count`, by bisection to 1e-13.
double trivial_critical(const assembly::Model& m, int n, double shortening, int count) {
  double lo = 0, hi = 1e-9;
  while (trivial_inertia(m, n, shortening, hi) <= count) hi *= 2;
  while (hi - lo > 1e-13 * hi) {
    const double mid = 0.5 * (lo + hi);
    (trivial_inertia(m, n, shortening, mid) <= count ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

std::vector<const continuation::Step*> events(const Traced& t, continuation::Event e) {
  std::vector<const continuation::Step*> out;
  for (const auto& s : t.steps)
    if (s.event == e) out.push_back(&s);
  return out;
}

void require_equilibria_with_true_inertia(const assembly::Model& m, const Traced& t, double tolerance) {
  REQUIRE(testing::first_false_step(m, t.steps, tolerance) == "");
}

// The arch in series with a soft T of cantilevers: pulling the T's tips down, the prescribed
// displacement itself has to go back while the arch snaps (a snap-back).
assembly::Model snap_back_arch() {
  auto sc = testing::arch(21, 40.0, 10);
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {31, 41}, std::nullopt, -8.0, std::nullopt));
  sc.contact.enabled = false;  // the T's arms lie 0.0125 above the arch and would rest on it: a spring at the crown only
  return assembly::build_model(sc);
}

}  // namespace

TEST_CASE("EulerColumnBifurcatesWhereTheEigenAnalysisOfItsTrivialPathSays") {
  const int n = 21;
  const double shortening = 6.0;
  const auto m = assembly::build_model(column(n, shortening));
  const double exact = trivial_critical(m, n, shortening, 0);
  scene::PathOptions o;
  o.step = 0.01;
  o.lambda_end = 0.2;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  const auto bif = events(t, continuation::Event::bifurcation);
  REQUIRE(bif.size() == 1);
  REQUIRE(std::abs(bif[0]->lambda - exact) <= 1e-6 * exact);
  REQUIRE(t.summary.critical.size() == 1);
  REQUIRE(t.summary.critical[0].branch == "switched");
  // On the new branch the column deflects sideways and is stable.
  const auto& last = t.steps.back();
  REQUIRE(std::abs(last.u[3 * (n - 1)]) > 1.0);
  REQUIRE(last.negative_eigenvalues == 0);
  require_equilibria_with_true_inertia(m, t, o.tolerance);
}

TEST_CASE("EulerCriticalLoadConvergesToPiSquaredEIOver4LSquared") {
  // P_cr = a * (compression per pair) at the first crossing; EI = b * spacing, L = (n - 1) * spacing.
  const double a = 1e5, b = 1.0, shortening = 1.0;
  double previous_error = 1;
  for (int n : {6, 11, 21, 41}) {
    const auto m = assembly::build_model(column(n, shortening, a, b));
    const double lambda = trivial_critical(m, n, shortening, 0);
    const double P = a * lambda * shortening / (n - 1);
    const double L = n - 1.0;
    const double euler = M_PI * M_PI * b / (4 * L * L);
    const double error = std::abs(P / euler - 1);
    INFO("n = " << n << ": P_cr / Euler = " << P / euler);
    REQUIRE(error < previous_error / 3);  // second-order convergence: about 4x per halving
    previous_error = error;
  }
  REQUIRE(previous_error < 1e-3);
}

TEST_CASE("PostBucklingReactionFollowsTheInextensibleElastica") {
  // Clamped-free elastica with tip angle theta0, k = sin(theta0/2): P / P_cr = (2 K(k) / pi)^2 and
  // shortening / L = 2 (1 - E(k) / K(k)) (complete elliptic integrals of modulus k).
  const int n = 41;
  const double L = n - 1.0, shortening = 0.3 * L;
  const auto m = assembly::build_model(column(n, shortening));
  scene::PathOptions o;
  o.step = 0.01;
  o.max_step = 5;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  const auto bif = events(t, continuation::Event::bifurcation);
  REQUIRE(bif.size() == 1);
  const double P_cr = bif[0]->reaction / shortening;  // R = P * shortening under this ubar
  int compared = 0;
  for (const auto& s : t.steps) {
    const double ratio = s.lambda * shortening / L;
    if (s.lambda <= bif[0]->lambda || ratio < 0.01) continue;
    double lo = 1e-9, hi = 0.999;  // solve for k
    for (int it = 0; it < 100; ++it) {
      const double k = 0.5 * (lo + hi);
      (2 * (1 - std::comp_ellint_2(k) / std::comp_ellint_1(k)) < ratio ? lo : hi) = k;
    }
    const double K = std::comp_ellint_1(0.5 * (lo + hi));
    const double elastica = P_cr * 4 * K * K / (M_PI * M_PI);
    const double P = s.reaction / shortening;
    INFO("lambda " << s.lambda << " shortening/L " << ratio << " P/P_cr " << P / P_cr << " elastica "
                   << elastica / P_cr);
    REQUIRE(P == Approx(elastica).epsilon(0.02));
    ++compared;
  }
  REQUIRE(compared >= 5);
}

TEST_CASE("StayingOnTheTrivialPathFindsTheSecondBifurcation") {
  const int n = 11;
  const double shortening = 1.0;
  const auto m = assembly::build_model(column(n, shortening));
  const double first = trivial_critical(m, n, shortening, 0);
  const double second = trivial_critical(m, n, shortening, 1);
  scene::PathOptions o;
  o.branch = scene::Branch::stay;
  o.step = 0.5 * (first + second);
  o.lambda_end = 1.2 * second;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  const auto bif = events(t, continuation::Event::bifurcation);
  REQUIRE(bif.size() == 2);
  REQUIRE(std::abs(bif[0]->lambda - first) <= 1e-6 * first);
  REQUIRE(std::abs(bif[1]->lambda - second) <= 1e-6 * second);
  REQUIRE(t.steps.back().negative_eigenvalues == 2);
  REQUIRE(t.summary.critical[1].branch == "stayed");
  require_equilibria_with_true_inertia(m, t, o.tolerance);
}

namespace {

scene::Scene crown_loaded_arch() {
  auto sc = testing::arch(21, 40.0);
  scene::Load load;
  load.select.kind = SelectKind::ids;
  load.select.ids = {10};
  load.fy = -1.0;
  sc.loads.push_back(load);
  return sc;
}

// Vertex of the parabola through three (s, lambda) samples: an estimate of the fold's lambda with
// an error of third order in the spacing, independent of the solver's own location.
double parabola_vertex(double s0, double l0, double s1, double l1, double s2, double l2) {
  const double d1 = (l1 - l0) / (s1 - s0), d2 = (l2 - l1) / (s2 - s1), c = (d2 - d1) / (s2 - s0);
  const double b = d1 - c * (s0 + s1);
  const double a = l0 - b * s0 - c * s0 * s0;
  return a - b * b / (4 * c);
}

}  // namespace

TEST_CASE("RiksLocatesAndPassesTheFoldOfASnappingArch") {
  const auto m = assembly::build_model(crown_loaded_arch());
  scene::PathOptions o;
  o.step = 0.05;
  o.lambda_end = 3.0;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  const auto folds = events(t, continuation::Event::limit);
  REQUIRE(folds.size() == 2);
  const double top = folds[0]->lambda, bottom = folds[1]->lambda;
  REQUIRE(bottom < top);
  for (const auto& s : t.steps) {
    if (s.step > folds[0]->step && s.step < folds[1]->step) {
      REQUIRE(s.lambda < top);            // lambda decreases after the fold ...
      REQUIRE(s.lambda > bottom);
      REQUIRE(s.negative_eigenvalues == 1);  // ... on the unstable part
    }
    if (s.step < folds[0]->step) REQUIRE(s.lambda < top);
  }
  REQUIRE(t.steps.back().lambda == 3.0);  // and increases again on the far side
  REQUIRE(t.steps.back().negative_eigenvalues == 0);
  require_equilibria_with_true_inertia(m, t, o.tolerance);

  // The located fold against a fine, independent sampling of the same path.
  scene::PathOptions fine = o;
  fine.step = 2e-4;
  fine.max_step = 1;
  std::vector<continuation::Step> samples;
  continuation::trace(m, fine, [&](const continuation::Step& s) {
    if (s.event == continuation::Event::none) samples.push_back(s);
    return s.lambda > 0.9 * top || s.dlambda_ds > 0;  // stop once well past the fold
  });
  std::size_t k = 1;
  for (std::size_t j = 1; j + 1 < samples.size(); ++j)
    if (samples[j].lambda > samples[k].lambda) k = j;
  REQUIRE(k + 1 < samples.size());
  REQUIRE(samples[k + 1].lambda < samples[k].lambda);  // the sampling passed the fold
  const double sampled = parabola_vertex(samples[k - 1].arc_length, samples[k - 1].lambda, samples[k].arc_length,
                                         samples[k].lambda, samples[k + 1].arc_length, samples[k + 1].lambda);
  INFO("located " << top << " sampled " << sampled);
  REQUIRE(std::abs(top - sampled) <= 1e-6 * top);
}

TEST_CASE("LoadControlStopsAtTheFoldAndKeepsEveryStep") {
  const auto m = assembly::build_model(crown_loaded_arch());
  scene::PathOptions riks;
  riks.lambda_end = 3.0;
  const double top = events(trace_all(m, riks), continuation::Event::limit).at(0)->lambda;
  scene::PathOptions o;
  o.method = scene::Method::newton;
  o.step = 0.002;
  o.lambda_end = 3.0;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.termination == continuation::Termination::no_convergence);
  REQUIRE(t.summary.message.find("limit point") != std::string::npos);
  REQUIRE(t.summary.message.find("riks") != std::string::npos);
  REQUIRE(t.steps.size() >= 15);  // every converged step before the fold was handed out
  REQUIRE(t.steps.back().lambda <= top * (1 + 1e-6));  // the fold is located to 1e-6
  REQUIRE(t.steps.back().lambda > top - o.step);       // it got as close as one increment
  REQUIRE(t.summary.cutbacks > 10);              // it tried down to min_step before giving up
  require_equilibria_with_true_inertia(m, t, o.tolerance);
}

TEST_CASE("RiksTracesASnapBackUnderDisplacementControlAndUnstableSnapJumpsItAtTheFold") {
  const auto m = snap_back_arch();
  scene::PathOptions o;
  o.step = 0.02;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  const auto folds = events(t, continuation::Event::limit);
  REQUIRE(folds.size() == 2);
  REQUIRE(folds[1]->lambda < folds[0]->lambda);  // lambda, a displacement, turned back
  REQUIRE(folds[1]->reaction < folds[0]->reaction);
  require_equilibria_with_true_inertia(m, t, o.tolerance);
  // Load control of the same displacement cannot pass the first fold.
  scene::PathOptions newton = o;
  newton.method = scene::Method::newton;
  newton.step = 0.01;
  const auto n = trace_all(m, newton);
  REQUIRE(n.summary.termination == continuation::Termination::no_convergence);
  REQUIRE(n.steps.back().lambda <= folds[0]->lambda * (1 + 1e-6));
  for (std::size_t k = 1; k < n.steps.size(); ++k)  // and it did not jump to the far branch
    REQUIRE(std::abs(n.steps[k].reaction - n.steps[k - 1].reaction) < 0.05);
  // With unstable = "snap" the state that loses stability (at the first fold) snaps at that lambda
  // to the stable state below, by a kick along the unstable mode and descent; the branch it lands on
  // is the one Riks reaches by going round both folds, so both paths end in the same equilibrium.
  o.unstable = scene::Unstable::snap;
  const auto snap = trace_all(m, o);
  REQUIRE(snap.summary.ok());
  REQUIRE(snap.summary.snaps == 1);
  REQUIRE(events(snap, continuation::Event::limit).empty());
  require_equilibria_with_true_inertia(m, snap, o.tolerance);
  // One unstable state, the first past the fold, then the snapped one at the same lambda.
  std::size_t k = 0;
  while (snap.steps[k].negative_eigenvalues == 0) ++k;
  REQUIRE(k + 1 < snap.steps.size());
  REQUIRE(snap.steps[k].negative_eigenvalues == 1);
  REQUIRE(snap.steps[k].lambda == Approx(folds[0]->lambda).epsilon(1e-6));
  REQUIRE(snap.steps[k + 1].lambda == snap.steps[k].lambda);
  REQUIRE(snap.steps[k + 1].negative_eigenvalues == 0);
  REQUIRE(snap.steps[k + 1].reaction < folds[0]->reaction);  // the load it carried dropped: it jumped
  for (std::size_t q = k + 1; q < snap.steps.size(); ++q) REQUIRE(snap.steps[q].negative_eigenvalues == 0);
  // lambda never goes back, and the end is Riks's far-branch state, component by component.
  for (std::size_t q = 1; q < snap.steps.size(); ++q) REQUIRE(snap.steps[q].lambda >= snap.steps[q - 1].lambda);
  const auto& a = snap.steps.back();
  const auto& b = t.steps.back();
  REQUIRE(a.lambda == b.lambda);
  double size = 0, diff = 0;
  for (std::size_t d = 0; d < a.u.size(); ++d) size = std::max(size, std::abs(b.u[d])), diff = std::max(diff, std::abs(a.u[d] - b.u[d]));
  REQUIRE(diff <= 1e-7 * size);
  REQUIRE(a.reaction == Approx(b.reaction).epsilon(1e-8));
}

TEST_CASE("StiffnessRatiosOf1e8StillGiveExactEquilibria") {
  auto sc = testing::lattice(6, 4, scene::Lattice::hexagonal);
  sc.interactions = {1e4, 1e-4, 1.0, {true, true, true, 0.3, 5}};
  sc.constraints.push_back(testing::constrain(SelectKind::bottom, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(SelectKind::top, {}, 1.0, 0.0, 0.0));
  const auto m = assembly::build_model(sc);
  scene::PathOptions o;
  o.step = 0.1;
  const auto t = trace_all(m, o);
  INFO(t.summary.full());
  REQUIRE(t.summary.ok());
  require_equilibria_with_true_inertia(m, t, o.tolerance);
}

TEST_CASE("SeveralTurnsRollAChainIntoARingThreeTimesAround") {
  const int n = 25;
  const double b = 0.1, turns = 3;
  auto sc = testing::lattice(n, 1);
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {0}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {n - 1}, std::nullopt, std::nullopt, 2 * M_PI * turns));
  sc.contact.enabled = false;  // three turns pass the chain through itself: the pair law alone
  const auto m = assembly::build_model(sc);
  scene::PathOptions o;
  o.step = 0.05;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  const double theta = 2 * M_PI * turns / (n - 1);
  REQUIRE(t.steps.back().energy() == Approx(0.5 * b * theta * theta * (n - 1)).epsilon(1e-9));
  REQUIRE(t.steps.back().u[3 * (n - 1) + 2] == Approx(6 * M_PI));
  // Grain k sits on the circle through grain 0: k * theta of its turns wind three times round.
  for (int k = 0; k < n; ++k) REQUIRE(t.steps.back().u[3 * k + 2] == Approx(theta * k).margin(1e-9));
}

TEST_CASE("AFarTooLargeStepIsCutBackAndTheRunStillArrives") {
  const int n = 13;
  auto sc = testing::lattice(n, 1);
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {0}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {n - 1}, std::nullopt, std::nullopt, 2 * M_PI));
  sc.contact.enabled = false;  // the closed ring puts the last grain onto the first: the pair law alone
  const auto m = assembly::build_model(sc);
  scene::PathOptions o;
  o.step = 25.0;  // the whole path is 1 in lambda: the first predictor turns the end 50 pi
  o.max_iterations = 10;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  REQUIRE(t.summary.cutbacks >= 1);
  const double theta = 2 * M_PI / (n - 1);
  REQUIRE(t.steps.back().energy() == Approx(0.5 * 0.1 * theta * theta * (n - 1)).epsilon(1e-9));
}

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
using scene::SelectKind;

namespace {

struct Traced {
  continuation::Summary summary;
  std::vector<continuation::Step> steps;
};

Traced trace_all(const assembly::Model& m, const scene::PathOptions& o) {
  Traced t;
  t.summary = continuation::trace(m, o, [&](const continuation::Step& s) {
    t.steps.push_back(s);
    return true;
  });
  return t;
}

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
  for (const auto& s : t.steps) {
    INFO("step " << s.step << " lambda " << s.lambda);
    REQUIRE(testing::check_state(m, s.u, s.lambda).relative_residual <= tolerance);
    assembly::Assembler as(m);
    assembly::Evaluation ev;
    as.evaluate(s.u, s.lambda, true, ev);
    // Eigenvalues within round-off of zero (at a located critical point) may count either way.
    const auto eig = linalg::dense_eigenvalues(as.matrix());
    const double zero = 1e-12 * std::max(std::abs(eig.front()), std::abs(eig.back()));
    REQUIRE(s.negative_eigenvalues >= std::count_if(eig.begin(), eig.end(), [&](double e) { return e < -zero; }));
    REQUIRE(s.negative_eigenvalues <= std::count_if(eig.begin(), eig.end(), [&](double e) { return e < zero; }));
  }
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

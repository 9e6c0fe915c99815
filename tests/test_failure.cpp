// Failure of interactions: thresholds reached exactly, cascades, pieces cut loose, and every state
// an equilibrium of the pairs that remain.
#include <catch2/catch.hpp>
#include <array>
#include <algorithm>
#include <cmath>
#include <optional>
#include <vector>
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.testing;

using namespace lagrain;
using testing::trace_all;
using testing::Traced;
using scene::SelectKind;

namespace {

// nx by ny square lattice, left column clamped, right column pulled along x by delta * lambda.
// With only_ux, the right column is free to move sideways and to turn.
scene::Scene pulled(int nx, int ny, double delta, double limit, double scatter, std::uint64_t seed,
                    bool only_ux = false) {
  auto sc = testing::lattice(nx, ny);
  sc.failure.stretch = limit;
  sc.failure.scatter = {true, false, false, false, scatter, seed};
  sc.constraints.push_back(testing::constrain(SelectKind::left, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(only_ux ? testing::constrain(SelectKind::right, {}, delta, std::nullopt, std::nullopt)
                                   : testing::constrain(SelectKind::right, {}, delta, 0.0, 0.0));
  return sc;
}

// Every state an equilibrium of the pairs not yet failed; broken pairs never come back.
void require_equilibria_of_remaining_pairs(const assembly::Model& m, const Traced& t, double tolerance) {
  std::vector<char> active(m.pairs.size(), 1);
  for (const auto& s : t.steps) {
    for (int p : s.broken) {
      REQUIRE(active[p]);
      active[p] = 0;
    }
    INFO("step " << s.step << " lambda " << s.lambda);
    const auto c = testing::check_state(m, s.u, s.lambda, active);
    // Pinned components hold only free rigid modes of unloaded pieces: they carry no force either,
    // so the residual over the scene's own free components is still an equilibrium's.
    REQUIRE(c.relative_residual <= tolerance);
    REQUIRE(s.energy() == Approx(c.energy).epsilon(1e-10).margin(1e-20));
  }
  REQUIRE(std::count(active.begin(), active.end(), 0) == static_cast<long>(t.summary.broken.size()));
}

}  // namespace

TEST_CASE("AChainInTensionBreaksAtItsWeakestLinkAtTheLambdaDerived") {
  const int n = 11;
  const double delta = 0.2;
  const auto m = assembly::build_model(pulled(n, 1, delta, 0.01, 0.2, 4, true));
  // Uniform tension: every pair stretches by delta lambda / (n-1); the weakest limit goes first.
  const auto weakest = std::min_element(m.limits.begin(), m.limits.end(),
                                        [](const auto& a, const auto& b) { return a.stretch < b.stretch; });
  const double expected = weakest->stretch * (n - 1) / delta;
  scene::PathOptions o;
  o.step = 0.05;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  REQUIRE(t.summary.broken.size() == 1);
  REQUIRE(t.summary.broken[0].pair == weakest - m.limits.begin());
  REQUIRE(t.summary.broken[0].criterion == "stretch");
  REQUIRE(std::abs(t.summary.broken[0].lambda - expected) <= 1e-6 * expected);
  // The step before the failure holds the chain at its threshold; the failure step has none left:
  // both pieces are unstrained (the right one slides with its end, pinned in the modes it lost).
  const auto it = std::find_if(t.steps.begin(), t.steps.end(),
                               [](const auto& s) { return s.event == continuation::Event::failure; });
  REQUIRE(it != t.steps.end());
  const auto& before = *(it - 1);
  REQUIRE(before.lambda == it->lambda);
  const double dl = weakest->stretch;
  REQUIRE(before.energy() == Approx(0.5 * (n - 1) * 1.0 * dl * dl).epsilon(1e-6));
  REQUIRE(it->energy() < 1e-20);
  REQUIRE(t.steps.back().energy() < 1e-20);
  REQUIRE(t.summary.pinned == 2);  // the right piece lost its y and its turn: one pin each
  require_equilibria_of_remaining_pairs(m, t, o.tolerance);
}

TEST_CASE("EqualThresholdsBreakTogetherAndLeaveAFullyDisconnectedAssembly") {
  const int n = 8;
  const auto m = assembly::build_model(pulled(n, 1, 0.1, 0.005, 0.0, 1));
  scene::PathOptions o;
  o.step = 0.1;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  REQUIRE(t.summary.broken.size() == static_cast<std::size_t>(n - 1));  // every pair, at once
  for (const auto& b : t.summary.broken) {
    REQUIRE(b.step == t.summary.broken[0].step);
    REQUIRE(b.lambda == Approx(0.005 * (n - 1) / 0.1).epsilon(1e-6));
  }
  REQUIRE(t.steps.back().lambda == 1.0);
  REQUIRE(t.steps.back().energy() == 0.0);
  require_equilibria_of_remaining_pairs(m, t, o.tolerance);
}

TEST_CASE("AFailureCascadesAcrossALadderAtTheSameLambda") {
  // Two rows joined by rungs: when one row's weakest pair fails, its load crosses to the other row,
  // whose pair at that section then carries about twice its share and fails at the same lambda.
  const auto m = assembly::build_model(pulled(8, 2, 0.1, 0.005, 0.1, 9));
  scene::PathOptions o;
  o.step = 0.1;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  std::vector<const continuation::Step*> failures;
  for (const auto& s : t.steps)
    if (s.event == continuation::Event::failure) failures.push_back(&s);
  REQUIRE(failures.size() >= 2);
  REQUIRE(failures[1]->lambda == failures[0]->lambda);  // resolved before the path went on
  REQUIRE(failures[1]->step == failures[0]->step + 1);
  REQUIRE(t.steps.back().energy() < 1e-12 * failures[0]->energy() + 1e-20);
  require_equilibria_of_remaining_pairs(m, t, o.tolerance);
}

TEST_CASE("ShearedHeterogeneousMembraneFailsAlongABandAndSoftens") {
  auto sc = testing::shear_block(16, 8, 1.0);
  sc.failure.slide = 0.03;
  sc.failure.scatter = {false, true, false, false, 0.5, 2};
  const auto m = assembly::build_model(sc);
  scene::PathOptions o;
  o.step = 0.02;
  o.max_step = 1;
  o.max_steps = 2000;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  REQUIRE(t.summary.broken.size() >= 5);
  // The band's orientation and width recomputed here from the broken pairs' reference midpoints:
  // the direction by search (the one across which the midpoints spread least), the width as twice
  // the interquartile range of the offsets across it.
  std::vector<std::array<double, 2>> mid;
  for (const auto& b : t.summary.broken) {
    const auto& pr = m.pairs[b.pair];
    mid.push_back({0.5 * (m.grains[pr.i].x + m.grains[pr.j].x), 0.5 * (m.grains[pr.i].y + m.grains[pr.j].y)});
  }
  double cx = 0, cy = 0;
  for (const auto& q : mid) cx += q[0] / mid.size(), cy += q[1] / mid.size();
  const auto offsets = [&](double degrees) {
    const double a = degrees * M_PI / 180;
    std::vector<double> o;
    for (const auto& q : mid) o.push_back(-std::sin(a) * (q[0] - cx) + std::cos(a) * (q[1] - cy));
    return o;
  };
  double best = 0, least = INFINITY;
  for (double deg = -89.99; deg <= 90; deg += 0.01) {
    double var = 0;
    for (double o : offsets(deg)) var += o * o;
    if (var < least) least = var, best = deg;
  }
  auto across = offsets(best);
  std::sort(across.begin(), across.end());
  const auto quartile = [&](double q) {
    const double at = q * (across.size() - 1);
    const auto k = static_cast<std::size_t>(at);
    return k + 1 < across.size() ? across[k] + (at - k) * (across[k + 1] - across[k]) : across.back();
  };
  const double width = 2 * (quartile(0.75) - quartile(0.25));
  INFO("band " << t.summary.band_angle << " degrees, width " << t.summary.band_width << "; recomputed " << best
               << " degrees, width " << width << ", from " << mid.size() << " broken pairs");
  REQUIRE(t.summary.band_angle == Approx(best).margin(0.02));
  REQUIRE(t.summary.band_width == Approx(width).epsilon(1e-3).margin(1e-3));
  // Shear between the bottom and top rows: the failures lie along x, in a band narrower than the
  // membrane's height (8 rows).
  REQUIRE(std::abs(t.summary.band_angle) < 15);
  REQUIRE(t.summary.band_width < 4);
  // Softening: the reaction per unit lambda at the end is below its initial slope.
  const double initial_slope = t.steps[1].reaction / t.steps[1].lambda;
  REQUIRE(t.steps.back().reaction < 0.8 * initial_slope * t.steps.back().lambda);
  require_equilibria_of_remaining_pairs(m, t, o.tolerance);
}

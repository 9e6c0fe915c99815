// Frictionless contact (issue 11): the law against finite differences on both sides of touching,
// its assembly against differences of the assembled residual, and exact paths (two grains pressed
// together, a column compressed between clamped ends, a grain pushed into a pocket), with both methods.
#include <catch2/catch.hpp>
#include <algorithm>
#include <array>
#include <cmath>
#include <optional>
#include <random>
#include <string>
#include <vector>
import lagrain.energies;
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.testing;

using namespace lagrain;

namespace {

// A scene from TOML text with a packing file beside it.
scene::Scene scene_of(const testing::TempDir& dir, const std::string& packing, const std::string& toml) {
  dir.write("packing.csv", packing);
  return scene::parse_scene(toml, dir.path / "scene.toml");
}

scene::PathOptions path(scene::Method method, double step = 0.05) {
  scene::PathOptions o;
  o.method = method;
  o.step = step;
  o.max_step = 1;
  o.tolerance = 1e-12;
  return o;
}

// The contact energy of (x_i, y_i, x_j, y_j).
double contact_energy(double ri, double rj, double k, const std::array<double, 4>& u) {
  return energies::contact(ri, rj, k, u[2] - u[0], u[3] - u[1], nullptr, nullptr).energy;
}

}  // namespace

TEST_CASE("ContactGradientAndHessianMatchCentralDifferencesOnBothSidesOfTouching") {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> U(-1, 1);
  const double h = 1e-6;
  int inside = 0, outside = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const double ri = 0.3 + 0.2 * (U(rng) + 1), rj = 0.3 + 0.2 * (U(rng) + 1), k = 1 + U(rng) * 0.5;
    // Centre distances from 0.5 to 1.5 of r_i + r_j: overlaps up to half the sum, and gaps.
    const double L = (ri + rj) * (1 + 0.5 * U(rng)), th = 3.2 * U(rng);
    const std::array<double, 4> u = {U(rng), U(rng), 0, 0};
    std::array<double, 4> v = u;
    v[2] = u[0] + L * std::cos(th), v[3] = u[1] + L * std::sin(th);
    if (std::abs(L - ri - rj) < 1e-4) continue;  // the kink itself: differences straddle it
    energies::Vec4 g;
    energies::Mat4 H;
    const auto e = energies::contact(ri, rj, k, v[2] - v[0], v[3] - v[1], &g, &H);
    (e.active() ? inside : outside) += 1;
    REQUIRE(e.overlap == Approx(ri + rj - L).margin(1e-14));
    REQUIRE(e.energy == Approx(e.active() ? 0.5 * k * e.overlap * e.overlap : 0.0).margin(1e-300));
    for (int p = 0; p < 4; ++p) {
      auto a = v, b = v;
      a[p] += h, b[p] -= h;
      REQUIRE(g[p] == Approx((contact_energy(ri, rj, k, a) - contact_energy(ri, rj, k, b)) / (2 * h)).margin(1e-8));
      energies::Vec4 ga, gb;
      energies::contact(ri, rj, k, a[2] - a[0], a[3] - a[1], &ga, nullptr);
      energies::contact(ri, rj, k, b[2] - b[0], b[3] - b[1], &gb, nullptr);
      for (int q = 0; q < 4; ++q) {
        REQUIRE(H[p * 4 + q] == Approx((ga[q] - gb[q]) / (2 * h)).margin(1e-7));
        REQUIRE(H[p * 4 + q] == H[q * 4 + p]);
      }
    }
  }
  REQUIRE(inside > 100);
  REQUIRE(outside > 100);
}

TEST_CASE("ContactCurvatureIsTheHessianAlongAVector") {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> U(-1, 1);
  int inside = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const double ri = 0.3 + 0.2 * (U(rng) + 1), rj = 0.3 + 0.2 * (U(rng) + 1), k = 1 + U(rng) * 0.5;
    const double L = (ri + rj) * (1 + 0.5 * U(rng)), th = 3.2 * U(rng);
    const energies::Vec4 w = {U(rng), U(rng), U(rng), U(rng)};
    energies::Mat4 H;
    const auto e = energies::contact(ri, rj, k, L * std::cos(th), L * std::sin(th), nullptr, &H);
    inside += e.active();
    double wHw = 0;
    for (int p = 0; p < 4; ++p)
      for (int q = 0; q < 4; ++q) wHw += w[p] * H[p * 4 + q] * w[q];
    REQUIRE(energies::contact_curvature(ri, rj, k, L * std::cos(th), L * std::sin(th), w) ==
            Approx(wHw).epsilon(1e-12).margin(1e-14));
    energies::Vec4 Hw;
    energies::contact_apply(ri, rj, k, L * std::cos(th), L * std::sin(th), w, Hw);
    for (int p = 0; p < 4; ++p) {
      double row = 0;
      for (int q = 0; q < 4; ++q) row += H[p * 4 + q] * w[q];
      REQUIRE(Hw[p] == Approx(row).epsilon(1e-12).margin(1e-14));
    }
  }
  REQUIRE(inside > 100);
}

TEST_CASE("AssembledContactResidualAndStiffnessMatchDifferencesAndThePatternGrowsOnlyWhenNeeded") {
  // Grain 2 is pushed into the pocket between the clamped grains 0 and 1 through its bond to grain 3.
  testing::TempDir dir;
  const auto sc = scene_of(dir, "x,y,radius\n-0.7,0,0.5\n0.7,0,0.5\n0,1.2,0.5\n0,2.2,0.5\n", R"(
[grains]
lattice = "file"
file = "packing.csv"
[contact]
stiffness = 2.0
[[constraint]]
select = "ids"
ids = [0, 1]
ux = 0.0
uy = 0.0
rotation = 0.0
[[constraint]]
select = "ids"
ids = [3]
ux = 0.0
uy = -0.5
rotation = 0.0
)");
  const auto m = assembly::build_model(sc);
  REQUIRE(m.pairs.size() == 1);
  REQUIRE(m.contact_stiffness == 2.0);
  assembly::Assembler as(m);
  REQUIRE(as.patterns() == 1);  // the pocket's grains are more than pattern_reach apart
  std::vector<double> u(m.dofs(), 0.0);
  assembly::Evaluation ev;
  as.evaluate(u, 0.0, true, ev);
  REQUIRE(ev.contacts == 0);
  REQUIRE(as.patterns() == 1);
  // Into the pocket, off the axis and turned: two contacts.
  assembly::apply_prescribed(m, 1.0, u);
  u[3 * 2] = 0.03, u[3 * 2 + 1] = -0.52, u[3 * 2 + 2] = 0.2;
  as.evaluate(u, 1.0, true, ev);
  REQUIRE(ev.contacts == 2);
  REQUIRE(as.patterns() == 2);  // grown once
  as.evaluate(u, 1.0, true, ev);
  REQUIRE(as.patterns() == 2);  // and not again while the candidates stay inside it
  const auto contacts = assembly::active_contacts(m, u);
  REQUIRE(contacts.size() == 2);
  double ec = 0;
  for (const auto& c : contacts) ec += c.energy;
  REQUIRE(ev.contact == Approx(ec).epsilon(1e-14));
  const auto K = as.matrix();
  const auto r0 = ev.residual;
  const double h = 1e-7;
  for (int f = 0; f < m.free(); ++f) {
    auto up = u, um = u;
    up[m.free_dofs[f]] += h, um[m.free_dofs[f]] -= h;
    assembly::Evaluation ep, em;
    as.evaluate(up, 1.0, false, ep);
    as.evaluate(um, 1.0, false, em);
    REQUIRE(r0[f] == Approx((ep.energy() - em.energy()) / (2 * h)).margin(1e-7));
    std::vector<double> e(m.free(), 0.0), Ke(m.free());
    e[f] = 1;
    K.multiply(e.data(), Ke.data());
    for (int g = 0; g < m.free(); ++g) REQUIRE(Ke[g] == Approx((ep.residual[g] - em.residual[g]) / (2 * h)).margin(1e-6));
  }
  // The strain-form curvature (the locator's Rayleigh quotient) is v^T K_ff v, contacts included.
  as.evaluate(u, 1.0, true, ev);
  std::vector<double> v(m.free()), Kv(m.free());
  for (int f = 0; f < m.free(); ++f) v[f] = std::cos(1.3 * f + 0.4);
  as.matrix().multiply(v.data(), Kv.data());
  double vKv = 0;
  for (int f = 0; f < m.free(); ++f) vKv += v[f] * Kv[f];
  REQUIRE(as.curvature(u, v) == Approx(vKv).epsilon(1e-12));
  std::vector<double> applied;
  as.apply(u, v, applied);
  for (int f = 0; f < m.free(); ++f) REQUIRE(applied[f] == Approx(Kv[f]).epsilon(1e-12).margin(1e-13));
}

TEST_CASE("TwoUnbondedGrainsPressedTogetherHaveTheExactEnergyAndReactionAtEveryStep") {
  // Grain 0 clamped; grain 1 slides along x, pushed through its bond by grain 2 (ux = -0.3 lambda):
  // after the gap g closes, the bond (a) and the contact (k) share the approach in series.
  testing::TempDir dir;
  const double g = 0.1, a = 1.0, k = 2.0, ubar = 0.3;
  const auto sc = scene_of(dir, "0,0,0.5\n1.1,0,0.5\n2.1,0,0.5\n", R"(
[grains]
lattice = "file"
file = "packing.csv"
[interactions]
a = 1.0
[contact]
stiffness = 2.0
[[constraint]]
select = "ids"
ids = [0]
ux = 0.0
uy = 0.0
rotation = 0.0
[[constraint]]
select = "ids"
ids = [1]
uy = 0.0
rotation = 0.0
[[constraint]]
select = "ids"
ids = [2]
ux = -0.3
uy = 0.0
rotation = 0.0
)");
  const auto m = assembly::build_model(sc);
  REQUIRE(m.pairs.size() == 1);
  for (const auto method : {scene::Method::riks, scene::Method::newton}) {
    const auto t = testing::trace_all(m, path(method));
    INFO("method " << (method == scene::Method::riks ? "riks" : "newton"));
    REQUIRE(t.summary.ok());
    int touching = 0;
    for (const auto& s : t.steps) {
      const double approach = std::max(0.0, s.lambda * ubar - g);
      const double delta = a * approach / (a + k);
      INFO("step " << s.step << " lambda " << s.lambda);
      REQUIRE(s.contacts == (delta > 0 ? 1 : 0));
      REQUIRE(s.contact == Approx(0.5 * k * delta * delta).margin(1e-13));
      REQUIRE(s.energy() == Approx(a * k * approach * approach / (2 * (a + k))).margin(1e-13));
      REQUIRE(s.reaction == Approx(a * k * approach * ubar / (a + k)).margin(1e-12));
      REQUIRE(s.u[3] == Approx(-std::min(s.lambda * ubar, g) - delta).margin(1e-12));
      REQUIRE(s.negative_eigenvalues == 0);
      touching += delta > 0;
    }
    REQUIRE(touching >= 5);
  }
}

TEST_CASE("AColumnCompressedBetweenClampedEndsHasUniformOverlapAndTheExactEnergy") {
  // Six touching grains whose bonds fail at the first compression of 0.01 (stretch_sign = "both"):
  // from then on contact alone carries the load, and the interior grains are held by their contacts
  // (nothing is pinned), so every overlap is the same: delta = lambda * 0.5 / 5.
  const int n = 6;
  const double ubar = 0.5, a = 1.0, k = 2.0;
  auto sc = testing::lattice(n, 1);
  sc.interactions.a = a;
  sc.contact.stiffness = k;
  sc.failure.stretch = 0.01;
  sc.failure.both_signs = true;
  sc.constraints.push_back(testing::constrain(scene::SelectKind::ids, {0}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(scene::SelectKind::ids, {n - 1}, -ubar, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(scene::SelectKind::all, {}, std::nullopt, 0.0, 0.0));
  const auto m = assembly::build_model(sc);
  for (const auto method : {scene::Method::riks, scene::Method::newton}) {
    const auto t = testing::trace_all(m, path(method));
    INFO("method " << (method == scene::Method::riks ? "riks" : "newton"));
    REQUIRE(t.summary.ok());
    REQUIRE(t.summary.broken.size() == static_cast<std::size_t>(n - 1));
    REQUIRE(t.summary.pinned == 0);
    bool failed = false;
    int after = 0;
    for (const auto& s : t.steps) {
      failed = failed || !s.broken.empty();
      const double c = s.lambda * ubar / (n - 1);  // the compression of each gap
      const double p = failed ? c - energies::contact_round_off : c;  // contact acts beyond round-off (r_i + r_j = 1)
      INFO("step " << s.step << " lambda " << s.lambda);
      REQUIRE(s.energy() == Approx((n - 1) * 0.5 * (failed ? k : a) * p * p).epsilon(1e-10).margin(1e-15));
      REQUIRE(s.contacts == (failed ? n - 1 : 0));
      for (int g = 1; g < n; ++g)  // uniform: grain g moved by g c
        REQUIRE(s.u[3 * g] == Approx(-g * c).margin(1e-12));
      after += failed;
    }
    REQUIRE(after >= 10);
  }
}

TEST_CASE("AGrainPushedIntoAPocketComesToItsExactEquilibrium") {
  // Grains 0 and 1 clamped 1.4 apart; grain 2 free, pushed down by its bond to grain 3 (uy = -0.5
  // lambda). Symmetric: x = rotation = 0, and y solves -a s - 2 k delta y / L = 0 with the bond's
  // stretch s = (y_3 - y) - 1, L = sqrt(0.7^2 + y^2), delta = 1 - L (bisection below).
  testing::TempDir dir;
  const double a = 1.0, k = 2.0, d = 0.7;
  const auto sc = scene_of(dir, "-0.7,0,0.5\n0.7,0,0.5\n0,1,0.5\n0,2,0.5\n", R"(
[grains]
lattice = "file"
file = "packing.csv"
[interactions]
a = 1.0
[contact]
stiffness = 2.0
[[constraint]]
select = "ids"
ids = [0, 1]
ux = 0.0
uy = 0.0
rotation = 0.0
[[constraint]]
select = "ids"
ids = [3]
ux = 0.0
uy = -0.5
rotation = 0.0
)");
  const auto m = assembly::build_model(sc);
  const double onset = std::sqrt(1 - d * d);
  const auto exact_y = [&](double lambda) {
    const double y3 = 2 - 0.5 * lambda;
    if (y3 - 1 >= onset) return y3 - 1;  // not yet touching: carried rigidly
    const auto f = [&](double y) {
      const double L = std::hypot(d, y);
      return -a * ((y3 - y) - 1) - 2 * k * (1 - L) * y / L;
    };
    double lo = y3 - 1, hi = onset;  // f(lo) < 0 < f(hi)
    for (int it = 0; it < 200; ++it) (f(0.5 * (lo + hi)) < 0 ? lo : hi) = 0.5 * (lo + hi);
    return 0.5 * (lo + hi);
  };
  for (const auto method : {scene::Method::riks, scene::Method::newton}) {
    const auto t = testing::trace_all(m, path(method));
    INFO("method " << (method == scene::Method::riks ? "riks" : "newton") << ": " << t.summary.message);
    REQUIRE(t.summary.ok());
    int touching = 0;
    for (const auto& s : t.steps) {
      INFO("step " << s.step << " lambda " << s.lambda);
      REQUIRE(s.u[6] == Approx(0.0).margin(1e-12));
      REQUIRE(s.u[8] == Approx(0.0).margin(1e-12));
      REQUIRE(1 + s.u[7] == Approx(exact_y(s.lambda)).epsilon(1e-10));
      touching += s.contacts == 2;
      REQUIRE(s.contacts == (1 + s.u[7] < onset ? 2 : 0));
    }
    REQUIRE(touching >= 5);
  }
}

// The jump test's pair search is bounded by the step's relative motion (an affine fit plus its rest),
// not by the largest motion of any grain: against every pair of grains by brute force, for steps
// that shear, turn and carry the membrane by far more than a grain's size.
TEST_CASE("TheJumpTestFindsTheClosestApproachOfEveryPairThatCanTouch") {
  auto m = assembly::build_model(testing::shear_block(12, 8, 1.0));  // its constraints play no part
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  for (int trial = 0; trial < 40; ++trial) {
    m.intact.assign(m.pairs.size(), 0);
    for (auto& f : m.intact) f = unit(rng) > 0 ? 1 : 0;
    const double shear = 0.6 * unit(rng), turn = 0.4 * unit(rng), carry = 50 * unit(rng);
    const double rest = trial < 10 ? 0.0 : 0.3 * std::abs(unit(rng));
    std::vector<double> u0(m.dofs(), 0.0), u1 = u0;
    for (std::size_t k = 0; k < m.grains.size(); ++k) {
      const double x = m.grains[k].x, y = m.grains[k].y;
      u0[3 * k] = 0.05 * unit(rng), u0[3 * k + 1] = 0.05 * unit(rng);
      u1[3 * k] = u0[3 * k] + shear * y + std::cos(turn) * x - std::sin(turn) * y - x + carry + rest * unit(rng);
      u1[3 * k + 1] = u0[3 * k + 1] + std::sin(turn) * x + std::cos(turn) * y - y - 0.5 * carry + rest * unit(rng);
    }
    double brute = INFINITY;
    for (std::size_t i = 0; i < m.grains.size(); ++i)
      for (std::size_t j = i + 1; j < m.grains.size(); ++j) {
        bool bonded = false;
        for (std::size_t p = 0; p < m.pairs.size(); ++p)
          bonded |= m.pairs[p].i == static_cast<int>(i) && m.pairs[p].j == static_cast<int>(j) && m.intact[p];
        if (bonded) continue;
        const auto at = [&](const std::vector<double>& u, int c) {
          return (c == 0 ? m.grains[j].x - m.grains[i].x : m.grains[j].y - m.grains[i].y) + (u[3 * j + c] - u[3 * i + c]);
        };
        const double ax = at(u0, 0), ay = at(u0, 1), ex = at(u1, 0) - ax, ey = at(u1, 1) - ay;
        const double ee = ex * ex + ey * ey;
        const double t = ee > 0 ? std::clamp(-(ax * ex + ay * ey) / ee, 0.0, 1.0) : 0.0;
        brute = std::min(brute, std::hypot(ax + t * ex, ay + t * ey) / (m.grains[i].radius + m.grains[j].radius));
      }
    INFO("trial " << trial << ": shear " << shear << ", turn " << turn << ", carry " << carry << ", rest " << rest);
    const double found = assembly::closest_approach(m, u0, u1);
    if (brute < 1) {
      REQUIRE(found == Approx(brute).epsilon(1e-12));
    } else {
      REQUIRE(found >= 1);
    }
  }
}

TEST_CASE("TheFirstContactChangeOfAStraightMoveIsWhereTheActiveSetFirstDiffers") {
  // The damped descent cuts a refused step there (docs/model.md, Kinks of contact). Checked against the
  // active set itself: the same as at the start just before the fraction found, another just after, and
  // the same at 400 fractions before it.
  auto m = assembly::build_model(testing::shear_block(12, 8, 1.0));
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const auto pairs_at = [&](const std::vector<double>& u0, const std::vector<double>& u1, double t) {
    std::vector<double> u(u0.size());
    for (std::size_t d = 0; d < u.size(); ++d) u[d] = u0[d] + t * (u1[d] - u0[d]);
    std::vector<std::array<int, 2>> set;
    for (const auto& c : assembly::active_contacts(m, u)) set.push_back({c.i, c.j});
    return set;
  };
  int inside = 0;
  for (int trial = 0; trial < 40; ++trial) {
    m.intact.assign(m.pairs.size(), 0);
    for (auto& f : m.intact) f = unit(rng) > 0 ? 1 : 0;
    std::vector<double> u0(m.dofs(), 0.0), u1 = u0;
    const double spread = trial < 20 ? 0.02 : 0.1;  // small moves: few changes; larger: many
    for (std::size_t k = 0; k < m.grains.size(); ++k)
      for (int c = 0; c < 2; ++c) u0[3 * k + c] = 0.05 * unit(rng), u1[3 * k + c] = u0[3 * k + c] + spread * unit(rng);
    const double t = assembly::first_contact_change(m, u0, u1);
    INFO("trial " << trial << ": first change at " << t);
    REQUIRE(t > 0);
    REQUIRE(t <= 1);
    const auto start = pairs_at(u0, u1, 0);
    for (int q = 0; q < 400; ++q) REQUIRE(pairs_at(u0, u1, t * q / 400.0 * (1 - 1e-9)) == start);
    if (t < 1) {
      ++inside;
      REQUIRE(pairs_at(u0, u1, t * (1 - 1e-9)) == start);
      REQUIRE(pairs_at(u0, u1, t * (1 + 1e-9)) != start);
    } else {
      REQUIRE(pairs_at(u0, u1, 1) == start);
    }
  }
  REQUIRE(inside >= 20);  // most moves change the set on the way
  // Without contact nothing changes.
  m.contact = false;
  std::vector<double> u0(m.dofs(), 0.0), u1(m.dofs(), 0.5);
  u1[0] = 3;
  REQUIRE(assembly::first_contact_change(m, u0, u1) == 1.0);
}

TEST_CASE("ContactOffLetsGrainsPassAndAJumpPastIsCutBack") {
  const auto m0 = [] {
    auto sc = testing::lattice(3, 1);
    sc.failure.stretch = 0.01;
    sc.failure.both_signs = true;
    sc.constraints.push_back(testing::constrain(scene::SelectKind::ids, {0}, 0.0, 0.0, 0.0));
    sc.constraints.push_back(testing::constrain(scene::SelectKind::ids, {2}, -1.5, 0.0, 0.0));
    sc.constraints.push_back(testing::constrain(scene::SelectKind::all, {}, std::nullopt, 0.0, 0.0));
    return sc;
  }();
  // The straight motion of two grains through each other comes as close as its chord.
  auto m = assembly::build_model(m0);
  std::vector<double> u0(m.dofs(), 0.0), u1 = u0;
  m.intact.assign(m.pairs.size(), 0);
  u1[3 * 2] = u1[3 * 1] = -1.0;  // grain 1 onto grain 0's centre
  REQUIRE(assembly::closest_approach(m, u0, u1) == Approx(0.0).margin(1e-15));
  u1[3 * 2] = u1[3 * 1] = -0.1;
  REQUIRE(assembly::closest_approach(m, u0, u1) == Approx(0.9).epsilon(1e-14));
  // With contact on, the column compressed by 1.5 (beyond what the grains can take without
  // overlapping by more than 0.2 (r_i + r_j)) stops with every step kept; with it off it passes.
  const auto t_on = testing::trace_all(assembly::build_model(m0), path(scene::Method::riks));
  REQUIRE(t_on.summary.termination == continuation::Termination::no_convergence);
  for (const auto& s : t_on.steps) {
    REQUIRE(s.u[3 * 2] - s.u[3 * 1] + 1 >= 0.8);
    REQUIRE(s.u[3 * 1] - s.u[0] + 1 >= 0.8);
  }
  auto off = m0;
  off.contact.enabled = false;
  const auto t_off = testing::trace_all(assembly::build_model(off), path(scene::Method::riks));
  REQUIRE(t_off.summary.ok());
  REQUIRE(t_off.steps.back().contacts == 0);
  REQUIRE(t_off.steps.back().contact == 0.0);
}

TEST_CASE("ContactKeysHaveTheirDefaultsAndBadValuesNameTheKey") {
  const auto base = std::string("[interactions]\na = 3.0\n[[constraint]]\nselect = 'left'\nux = 0.0\nuy = 0.0\nrotation = 0.0\n"
                                "[[constraint]]\nselect = 'right'\nux = 1.0\n");
  const auto sc = scene::parse_scene(base, "c.toml");
  REQUIRE(sc.contact.enabled);
  REQUIRE(!sc.contact.stiffness);
  const auto m = assembly::build_model(sc);
  REQUIRE(m.contact);
  REQUIRE(m.contact_stiffness == 3.0);  // [interactions] a
  const auto off = scene::parse_scene(base + "[contact]\nenabled = false\nstiffness = 7\n", "c.toml");
  REQUIRE(!off.contact.enabled);
  REQUIRE(*off.contact.stiffness == 7.0);
  REQUIRE_THROWS_WITH(scene::parse_scene(base + "[contact]\nstiffness = 0.0\n", "c.toml"),
                      Catch::Contains("c.toml:12: key 'contact.stiffness'"));
  REQUIRE_THROWS_WITH(scene::parse_scene(base + "[contact]\nenabled = 1\n", "c.toml"), Catch::Contains("enabled"));
  REQUIRE_THROWS_WITH(scene::parse_scene(base + "[contact]\nstiffnes = 1.0\n", "c.toml"), Catch::Contains("stiffness"));
}

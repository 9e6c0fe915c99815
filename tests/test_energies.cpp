// The pair law: exact derivatives against central finite differences, invariance under rigid
// motions, and the strain measures of simple deformations.
#include <catch2/catch.hpp>
#include <cmath>
#include <optional>
#include <random>
#include <vector>
import lagrain.energies;
import lagrain.scene;
import lagrain.assembly;
import lagrain.testing;

using namespace lagrain;
using energies::PairConstants;
using energies::PairGeometry;
using energies::PairState;

namespace {

// Unknowns u = (x_i, y_i, alpha_i, x_j, y_j, alpha_j) as absolute centres and rotations.
PairState state_of(const std::array<double, 6>& u) { return {u[3] - u[0], u[4] - u[1], u[2], u[5]}; }

struct RandomPair {
  PairGeometry g;
  PairConstants k;
  std::array<double, 6> u;
};

// A pair with random radii, orientation and gap, deformed by a random large motion; rotations
// reach beyond two full turns.
RandomPair random_pair(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> U(-1, 1);
  RandomPair p;
  const double ri = 0.3 + 0.4 * (U(rng) + 1), rj = 0.3 + 0.4 * (U(rng) + 1), a0 = 3.2 * U(rng);
  const double gap = 0.1 * (U(rng) + 1);
  p.g = {ri, rj, std::cos(a0), std::sin(a0), gap};
  p.k = {1 + U(rng) * 0.5, 0.2 + U(rng) * 0.1, 0.7 + U(rng) * 0.3};
  const double L0 = ri + rj + gap;
  const double xi = U(rng), yi = U(rng);
  const double turn = 4.0 * U(rng);  // rigid turn of the pair plus relative deformation
  const double L = L0 * (1 + 0.3 * U(rng));
  p.u = {xi, yi, 7.0 * U(rng) + 2 * M_PI,
         xi + L * std::cos(a0 + turn), yi + L * std::sin(a0 + turn), -9.0 * U(rng) - 2 * M_PI};
  return p;
}

double total_energy(const RandomPair& p, const std::array<double, 6>& u) {
  return energies::energy(p.g, p.k, state_of(u)).total();
}

}  // namespace

TEST_CASE("PairGradientMatchesCentralDifferences") {
  std::mt19937_64 rng(12345);
  for (int trial = 0; trial < 200; ++trial) {
    const auto p = random_pair(rng);
    energies::Vec6 g;
    energies::evaluate(p.g, p.k, state_of(p.u), &g, nullptr);
    for (int a = 0; a < 6; ++a) {
      const double h = 1e-6;
      auto up = p.u, um = p.u;
      up[a] += h;
      um[a] -= h;
      const double fd = (total_energy(p, up) - total_energy(p, um)) / (2 * h);
      REQUIRE(g[a] == Approx(fd).epsilon(1e-6).margin(1e-8));
    }
  }
}

TEST_CASE("PairHessianMatchesCentralDifferencesOfGradient") {
  std::mt19937_64 rng(777);
  for (int trial = 0; trial < 200; ++trial) {
    const auto p = random_pair(rng);
    energies::Vec6 g;
    energies::Mat6 H;
    energies::evaluate(p.g, p.k, state_of(p.u), &g, &H);
    for (int b = 0; b < 6; ++b) {
      const double h = 1e-6;
      auto up = p.u, um = p.u;
      up[b] += h;
      um[b] -= h;
      energies::Vec6 gp, gm;
      energies::evaluate(p.g, p.k, state_of(up), &gp, nullptr);
      energies::evaluate(p.g, p.k, state_of(um), &gm, nullptr);
      for (int a = 0; a < 6; ++a) {
        REQUIRE(H[a * 6 + b] == Approx((gp[a] - gm[a]) / (2 * h)).epsilon(1e-6).margin(1e-7));
        REQUIRE(H[a * 6 + b] == H[b * 6 + a]);  // exactly symmetric, as assembled
      }
    }
  }
}

TEST_CASE("PairCurvatureIsTheHessianAlongAVectorAndTheGradientsDifferenceAlongIt") {
  std::mt19937_64 rng(4242);
  std::uniform_real_distribution<double> U(-1, 1);
  for (int trial = 0; trial < 200; ++trial) {
    const auto p = random_pair(rng);
    energies::Vec6 v;
    for (double& c : v) c = U(rng);
    energies::Mat6 H;
    energies::evaluate(p.g, p.k, state_of(p.u), nullptr, &H);
    double vHv = 0;
    for (int a = 0; a < 6; ++a)
      for (int b = 0; b < 6; ++b) vHv += v[a] * H[a * 6 + b] * v[b];
    const double c = energies::curvature(p.g, p.k, state_of(p.u), v);
    REQUIRE(c == Approx(vHv).epsilon(1e-12).margin(1e-12));
    energies::Vec6 Hv;
    energies::apply(p.g, p.k, state_of(p.u), v, Hv);
    for (int a = 0; a < 6; ++a) {
      double row = 0;
      for (int b = 0; b < 6; ++b) row += H[a * 6 + b] * v[b];
      REQUIRE(Hv[a] == Approx(row).epsilon(1e-12).margin(1e-11));
    }
    // The gradient's central difference along v, dotted with v: the energy's own second difference
    // loses 1e-6 to round-off here (the random turns make the bending energy about 100).
    const double h = 1e-5;
    auto up = p.u, um = p.u;
    for (int a = 0; a < 6; ++a) up[a] += h * v[a], um[a] -= h * v[a];
    energies::Vec6 gp, gm;
    energies::evaluate(p.g, p.k, state_of(up), &gp, nullptr);
    energies::evaluate(p.g, p.k, state_of(um), &gm, nullptr);
    double along = 0;
    for (int a = 0; a < 6; ++a) along += v[a] * (gp[a] - gm[a]) / (2 * h);
    REQUIRE(c == Approx(along).epsilon(1e-7).margin(1e-9));
  }
}

TEST_CASE("PairCurvatureAlongARigidTurnOfAStiffCompressedPairIsExactToItsOwnRoundOff") {
  // Touching grains r = 1/2 along an axis, shortened by delta = 2^-27 (exact in binary, as every
  // coordinate here), a = c = 1e5 >> b = 1; v turns the pair rigidly about grain i. Along the straight
  // line u + t v the stretch is -delta + (1 - delta) t^2/2 + O(t^4), the slide O(t^3) and the bend 0,
  // so E''(0) = -a delta (1 - delta): 1e-8 of the terms a |v|^2 that v^T (H v) adds up and cancels.
  const double a = 1e5, delta = std::ldexp(1.0, -27), L = 1 - delta;
  const double axes[4][2] = {{1, 0}, {0, 1}, {-1, 0}, {0, -1}};
  for (const auto& n : axes) {
    const PairGeometry g{0.5, 0.5, n[0], n[1], 0.0, n[0], n[1]};
    const PairState st{L * n[0], L * n[1], 0.0, 0.0};
    const energies::Vec6 v = {0, 0, 1, -L * n[1], L * n[0], 1};
    CHECK(energies::curvature(g, {a, 1.0, a}, st, v) == Approx(-a * delta * (1 - delta)).epsilon(1e-13));
  }
}

TEST_CASE("EnergyPartsAreTheQuadraticLawOfTheStrains") {
  // Eqs. (1)-(4) written out here with angles (atan2): beta_k = alpha_k + alpha0 - alpha_bar, an
  // independent route to what the pair law computes with the addition formulas.
  std::mt19937_64 rng(99);
  for (int trial = 0; trial < 50; ++trial) {
    const auto p = random_pair(rng);
    const double alpha0 = std::atan2(p.g.n0y, p.g.n0x);
    const double dx = p.u[3] - p.u[0], dy = p.u[4] - p.u[1], alpha_bar = std::atan2(dy, dx);
    const double bi = p.u[2] + alpha0 - alpha_bar, bj = p.u[5] + alpha0 - alpha_bar;
    const double dl = std::hypot(dx, dy) - p.g.ri * std::cos(bi) - p.g.rj * std::cos(bj) - p.g.l0;
    const double db = p.u[5] - p.u[2];
    const double dg = p.g.ri * std::sin(bi) + p.g.rj * std::sin(bj);
    INFO("trial " << trial << ": dl " << dl << ", db " << db << ", dg " << dg);
    const auto s = energies::strains(p.g, state_of(p.u));
    REQUIRE(s.stretch == Approx(dl).epsilon(1e-12).margin(1e-13));
    REQUIRE(s.bend == Approx(db).epsilon(1e-15));
    REQUIRE(s.slide == Approx(dg).epsilon(1e-12).margin(1e-13));
    const auto e = energies::energy(p.g, p.k, state_of(p.u));
    REQUIRE(e.stretch == Approx(0.5 * p.k.a * dl * dl).epsilon(1e-11).margin(1e-14));
    REQUIRE(e.bend == Approx(0.5 * p.k.b * db * db).epsilon(1e-14));
    REQUIRE(e.slide == Approx(0.5 * p.k.c * dg * dg).epsilon(1e-11).margin(1e-14));
    // evaluate() gives the same energy as energy().
    REQUIRE(energies::evaluate(p.g, p.k, state_of(p.u), nullptr, nullptr).total() == Approx(e.total()).epsilon(1e-14));
  }
}

TEST_CASE("StrainsOfSimpleMotionsAreExact") {
  const PairGeometry g{0.5, 0.5, 1, 0, 0};  // touching grains along x
  // Pulling apart by 0.1: pure stretch.
  auto s = energies::strains(g, {1.1, 0, 0, 0});
  REQUIRE(s.stretch == Approx(0.1).epsilon(1e-15));
  REQUIRE(s.slide == Approx(0).margin(1e-16));
  // Turning grain j by t about its centre: bend t, slide r sin t, stretch r (1 - cos t).
  const double t = 0.3;
  s = energies::strains(g, {1, 0, 0, t});
  REQUIRE(s.bend == Approx(t));
  REQUIRE(s.slide == Approx(0.5 * std::sin(t)).epsilon(1e-15));
  REQUIRE(s.stretch == Approx(0.5 * (1 - std::cos(t))).epsilon(1e-14));
  // Whole turns are whole turns: the measures do not wrap angles.
  s = energies::strains(g, {1, 0, 0, 4 * M_PI});
  REQUIRE(s.bend == Approx(4 * M_PI));
  REQUIRE(std::abs(s.slide) < 1e-14);
}

TEST_CASE("RigidMotionsOfAnAssemblyGiveZeroEnergyAndForce") {
  auto sc = testing::lattice(6, 5, scene::Lattice::hexagonal, 0.5);
  sc.constraints.push_back(testing::constrain(scene::SelectKind::bottom, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(scene::SelectKind::top, {}, 1.0, std::nullopt, std::nullopt));
  const auto m = assembly::build_model(sc);
  for (double theta : {0.0, 0.7, -2.5, 7.3, 40.0}) {
    std::vector<double> u(m.dofs());
    const double cx = 1.3, cy = -0.4, tx = 2.1, ty = -5.0;  // rotate about (cx, cy), then translate
    for (std::size_t k = 0; k < m.grains.size(); ++k) {
      const double X = m.grains[k].x - cx, Y = m.grains[k].y - cy;
      u[3 * k] = cx + std::cos(theta) * X - std::sin(theta) * Y + tx - m.grains[k].x;
      u[3 * k + 1] = cy + std::sin(theta) * X + std::cos(theta) * Y + ty - m.grains[k].y;
      u[3 * k + 2] = theta;
    }
    const auto c = testing::check_state(m, u, 0.0);
    INFO("theta = " << theta);
    REQUIRE(c.energy < 1e-26);
    REQUIRE(c.max_force < 1e-13);  // every force and moment, free or prescribed
    REQUIRE(std::abs(c.reaction) < 1e-14);
  }
}

TEST_CASE("ScatterKeepsEachPairsFactorsWhicheverFieldsAreScattered") {
  auto sc = testing::lattice(4, 3);
  sc.constraints.push_back(testing::constrain(scene::SelectKind::bottom, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(scene::SelectKind::top, {}, 1.0, 0.0, 0.0));
  sc.interactions.scatter.amplitude = 0.3;
  sc.interactions.scatter.seed = 7;
  sc.interactions.scatter.c = true;
  const auto only_c = assembly::build_model(sc);
  sc.interactions.scatter.a = true;
  const auto a_and_c = assembly::build_model(sc);
  for (std::size_t p = 0; p < only_c.pairs.size(); ++p) {
    REQUIRE(only_c.constants[p].c == a_and_c.constants[p].c);
    REQUIRE(only_c.constants[p].a == 1.0);
    REQUIRE(std::abs(a_and_c.constants[p].a - 1.0) <= 0.3);
    REQUIRE(std::abs(a_and_c.constants[p].c - 0.5) <= 0.5 * 0.3);
  }
}

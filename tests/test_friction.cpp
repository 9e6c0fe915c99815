// Coulomb friction at contacts (docs/model.md, "Friction"): a grain pressed onto a fixed grain and
// pulled through a bond sticks, then slips, and every step is the equilibrium that the law, replayed
// here from the step before by a scalar solve of our own, gives; friction = 0 is the frictionless path.
#include <catch2/catch.hpp>
#include <algorithm>
#include <array>
#include <utility>
#include <cmath>
#include <optional>
#include <random>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.energies;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.continuation;
import lagrain.continuation.options;
import lagrain.testing;

using namespace lagrain;
using scene::SelectKind;

namespace {

// Three grains of radius 0.5 from a file: 0 at the origin, 1 just above it (a gap of 1e-9: not bonded),
// 2 at (x2, just as high); a, b, c = 1, 0.1, 0.5, contact stiffness 10 (k_t alike), friction mu; Newton
// to lambda = 1 at a tight tolerance.
scene::Scene three_grains(const testing::TempDir& dir, double x2, double mu) {
  scene::Scene s = testing::lattice(1, 1);
  s.grains.lattice = scene::Lattice::file;
  s.grains.file = dir.write("pack.csv", "x,y,radius\n0,0,0.5\n0,1.000000001,0.5\n" + std::to_string(x2) + ",1.000000001,0.5\n");
  s.grains.contact_tolerance = 0;
  s.interactions = {1.0, 0.1, 0.5, {}};
  s.contact.stiffness = 10;
  s.contact.friction = mu;
  s.path.method = continuation::Method::newton;
  s.path.tolerance = 1e-12;
  return s;
}

// Grain 0 fixed; grain 1 just above it (not bonded: a gap of 1e-9), pressed down by its prescribed y;
// grain 2 bonded to 1 and pulled along x (its y and rotation move with 1's). Grain 1's x is free, its
// rotation free only with `rolling`.
scene::Scene pressed_and_pulled(const testing::TempDir& dir, bool rolling, double mu) {
  scene::Scene s = three_grains(dir, 1, mu);
  s.constraints.push_back(testing::constrain(SelectKind::ids, {0}, 0.0, 0.0, 0.0));
  s.constraints.push_back(testing::constrain(SelectKind::ids, {1}, std::nullopt, -0.02,
                                             rolling ? std::nullopt : std::optional<double>(0.0)));
  s.constraints.push_back(testing::constrain(SelectKind::ids, {2}, 0.1, -0.02, 0.0));
  s.path.step = 0.02;
  s.path.max_step = 1;  // times step: even steps
  return s;
}

// The contact of grains 0 and 1 at grain 1's centre (x, y), written out here: the normal force k (overlap
// - e) along n and, from the tangential force f0 reached where the centre difference was d0, the
// increment's slip L alpha (no rotations) against k_t, bounded by mu f_n. Returns the force on 1 along x.
struct Law {
  double k = 10, kt = 10, mu = 0.2;
  double force_x(double x, double y, double f0, double x0, double y0, bool frictional, double* ft = nullptr,
                 bool* slips = nullptr) const {
    const double L = std::hypot(x, y), beyond = 1 - L - 1e-12;
    if (!(beyond > 0)) return 0;
    const double fn = k * beyond, nx = x / L, ny = y / L;
    double f = 0;
    bool slipping = false;
    if (frictional) {
      const double alpha = std::atan2(x0 * y - y0 * x, x0 * x + y0 * y);
      const double trial = f0 - kt * L * alpha;
      slipping = !(std::abs(trial) < mu * fn);
      f = slipping ? std::copysign(mu * fn, trial) : trial;
    }
    if (ft) *ft = f;
    if (slips) *slips = slipping;
    return fn * nx + f * (-ny);
  }
};

// Grain 0 fixed; grain 1 just above it, pressed down by its prescribed y (rotation held); grain 2 left of
// 1 at a gap of 0.001, moved right along x (y with 1's): it starts to push 1 along x by contact once
// the press has begun, so that the tangential demand on 0-1 starts later than its bound and passes it.
scene::Scene pressed_and_pushed(const testing::TempDir& dir) {
  auto s = three_grains(dir, -1.001, 0.2);
  s.constraints.push_back(testing::constrain(SelectKind::ids, {0}, 0.0, 0.0, 0.0));
  s.constraints.push_back(testing::constrain(SelectKind::ids, {1}, std::nullopt, -0.02, 0.0));
  s.constraints.push_back(testing::constrain(SelectKind::ids, {2}, 0.01, -0.02, 0.0));
  s.path.step = 0.01;
  s.path.max_step = 1;
  return s;
}

// The push of grain 2 on grain 1 along x (both at one height): k (overlap - e), no friction between
// them (their contact point moves alike on both: no slip).
double push_x(double x1, double x2) {
  const double beyond = 1 - (x1 - x2) - 1e-12;
  return beyond > 0 ? 10 * beyond : 0.0;
}

// The bond's force on grain 1 along x (the pair law itself) with 1 at x1 and 2 at x2, both at height y.
double bond_x(const assembly::Model& m, double x1, double x2, double y) {
  std::vector<double> u(9, 0.0);
  u[3] = x1, u[6] = x2 - 1, u[4] = u[7] = y - 1.000000001;  // reference centres (0, ...) and (1, ...)
  energies::Vec6 g;
  energies::evaluate(m.geometry[0], m.constants[0], assembly::pair_state(m, 0, u), &g, nullptr);
  return -g[0];
}

}  // namespace

TEST_CASE("AGrainPressedOntoAFixedGrainAndPushedSidewaysSticksThenSlipsAsTheLawReplayedStepByStepSays") {
  // By load control in even steps, and by Riks in the steps it chooses (dr/dlambda holds the
  // couplings' prescribed columns: without them Riks crept at 1e-6 in lambda a step while slipping).
  const bool riks = GENERATE(false, true);
  INFO((riks ? "riks" : "newton"));
  const testing::TempDir dir;
  auto sc = pressed_and_pushed(dir);
  if (riks) sc.path.method = continuation::Method::riks, sc.path.max_step = 10, sc.path.max_steps = 100;
  const auto m = assembly::build_model(sc);
  REQUIRE(m.pairs.empty());
  const auto t = testing::trace_all(m, sc.path);
  INFO(t.summary.message);
  REQUIRE(t.summary.ok());
  const Law law;
  int sticking = 0, slipping = 0;
  double f0 = 0, x0 = 0, y0 = 1.000000001;  // grain 1 at the step before, and 0-1's force there
  for (std::size_t k = 1; k < t.steps.size(); ++k) {
    const auto& s = t.steps[k];
    INFO("step " << s.step << " lambda " << s.lambda);
    const double y = 1.000000001 + s.u[4], x2 = -1.001 + s.u[6];
    REQUIRE(s.u[5] == 0.0);
    REQUIRE(s.friction);
    if (s.contacts < 2) {  // not pushed yet: grain 1 stays where it is (pinned while nothing holds it)
      CHECK(s.u[3] == 0.0);
      f0 = s.contacts == 1 ? s.friction->contacts[0].ft : 0.0, x0 = 0, y0 = y;
      continue;
    }
    // Grain 1's x by bisection on the balance of the push and the contact, from the step before (a
    // contact that closes in a step starts from f_t = 0 where the step began).
    const auto balance = [&](double x) { return push_x(x, x2) + law.force_x(x, y, f0, x0, y0, true); };
    double lo = s.u[3] - 0.05, hi = s.u[3] + 0.05;
    REQUIRE(balance(lo) * balance(hi) < 0);
    for (int it = 0; it < 200; ++it) {
      const double mid = 0.5 * (lo + hi);
      (balance(mid) * balance(lo) > 0 ? lo : hi) = mid;
    }
    CHECK(s.u[3] == Approx(0.5 * (lo + hi)).margin(1e-10));
    double ft = 0;
    bool slips = false;
    law.force_x(s.u[3], y, f0, x0, y0, true, &ft, &slips);
    REQUIRE(s.friction->contacts.size() == 2);
    const auto& c01 = s.friction->contacts[0];
    REQUIRE((c01.i == 0 && c01.j == 1));
    CHECK(c01.ft == Approx(ft).epsilon(1e-8).margin(1e-14));
    CHECK(c01.slipping == slips);
    CHECK(s.friction->contacts[1].ft == 0.0);  // 1-2: no slip between them
    (slips ? slipping : sticking) += 1;
    f0 = c01.ft, x0 = s.u[3], y0 = y;
  }
  CHECK(sticking >= 2);
  CHECK(slipping >= 5);
  CHECK(t.steps.back().dissipated() > 0);
}

TEST_CASE("AGrainFreeToRollTurnsUntilTheBondsMomentBalancesTheFrictionTorqueExactly") {
  const testing::TempDir dir;
  auto sc = pressed_and_pulled(dir, true, 0.2);
  const auto m = assembly::build_model(sc);
  const auto t = testing::trace_all(m, sc.path);
  INFO(t.summary.message);
  REQUIRE(t.summary.ok());
  int frictional = 0;
  for (const auto& s : t.steps) {
    if (!s.friction || s.friction->contacts.empty()) continue;
    INFO("step " << s.step);
    // Grain 1's balance, written here: the bond's gradient plus the contact's normal force and its
    // tangential force at the middle of the overlap (lever arm 0.5 (1 + L) - 0.5 from 1's centre).
    energies::Vec6 g;
    energies::evaluate(m.geometry[0], m.constants[0], assembly::pair_state(m, 0, s.u), &g, nullptr);
    const double x = s.u[3], y = 1.000000001 + s.u[4], L = std::hypot(x, y), fn = 10 * (1 - L - 1e-12);
    const double nx = x / L, ny = y / L, ft = s.friction->contacts[0].ft, lever = L - 0.5 * L;
    CHECK(g[0] - (fn * nx - ft * ny) == Approx(0).margin(1e-12));
    CHECK(g[2] + lever * ft == Approx(0).margin(1e-12));  // torque: -lever f_t from the contact
    CHECK(std::abs(ft) <= 0.2 * fn * (1 + 1e-12));
    frictional += ft != 0;
  }
  CHECK(frictional >= 5);
  CHECK(std::abs(t.steps.back().u[5]) > 1e-4);  // it rolled
}

TEST_CASE("FrictionZeroIsTheFrictionlessPathBitForBit") {
  const testing::TempDir dir;
  auto with = pressed_and_pulled(dir, true, 0.0), without = with;
  without.contact.friction = 0;
  with.contact.tangential_stiffness = 3.0;  // no effect without friction
  const auto a = testing::trace_all(assembly::build_model(with), with.path);
  const auto b = testing::trace_all(assembly::build_model(without), without.path);
  REQUIRE(a.steps.size() == b.steps.size());
  for (std::size_t k = 0; k < a.steps.size(); ++k) {
    CHECK(a.steps[k].u == b.steps[k].u);
    CHECK(a.steps[k].lambda == b.steps[k].lambda);
    CHECK_FALSE(a.steps[k].friction);
  }
}

namespace {

// The path of a scene of one increment (step 1 to lambda = 1), which must take that one step.
testing::Traced one_increment(const assembly::Model& m, const scene::Scene& sc) {
  auto t = testing::trace_all(m, sc.path);
  INFO(t.summary.message);
  REQUIRE(t.summary.ok());
  REQUIRE(t.steps.size() == 2);
  return t;
}

// Grain 1 on clamped grain 0, pressed down by its prescribed y (rotation held), bonded to clamped
// grain 2 beside it (a spring along x: a loaded piece must be held by its constraints, so a block
// free along x is refused), pushed along x by a load h. In one increment from lambda = 0 it balances
// h + bond_x(x) + f_n x / L - f_t y / L = 0 with f_t = k_t L atan(x / y) while it sticks (the slip is L
// times the turn of the line of centres): it stands while that f_t is within mu f_n.
scene::Scene block(const testing::TempDir& dir, double h) {
  scene::Scene s = three_grains(dir, 1, 0.5);
  s.constraints.push_back(testing::constrain(SelectKind::ids, {0, 2}, 0.0, 0.0, 0.0));
  s.constraints.push_back(testing::constrain(SelectKind::ids, {1}, std::nullopt, -0.02, 0.0));
  scene::Load load;
  load.select.kind = SelectKind::ids;
  load.select.ids = {1};
  load.fx = h;
  s.loads.push_back(load);
  s.path.step = 1;
  s.path.max_iterations = 100;  // one increment: the contact closes and loads in it
  return s;
}

// At lambda = 1 (y = 0.98 + 1e-9): the stick balance's x for a push h, and the push at which the
// sticking force reaches mu f_n (Coulomb's static threshold, with the bond's pull and the tilt of the
// line of centres).
struct Block {
  const assembly::Model& m;
  double y = 1.000000001 - 0.02, k = 10, kt = 10, mu = 0.5;
  double fn(double x) const { return k * (1 - std::hypot(x, y) - 1e-12); }
  double bond(double x) const {  // the pair law's force on grain 1 along x
    std::vector<double> u(9, 0.0);
    u[3] = x, u[4] = y - 1.000000001;
    energies::Vec6 g;
    energies::evaluate(m.geometry[0], m.constants[0], assembly::pair_state(m, 0, u), &g, nullptr);
    return -g[0];
  }
  double stuck_x(double h) const {
    double lo = -0.1, hi = 0.1;
    const auto g = [&](double x) {
      const double L = std::hypot(x, y);
      return h + bond(x) + fn(x) * x / L - y * kt * std::atan(x / y);
    };
    for (int it = 0; it < 200; ++it) (g(0.5 * (lo + hi)) > 0 ? lo : hi) = 0.5 * (lo + hi);
    return 0.5 * (lo + hi);
  }
  double threshold() const {  // kt L atan(x / y) = mu f_n, by fixed point on x; then h from the balance
    double x = 0;
    for (int it = 0; it < 200; ++it) x = y * std::tan(mu * fn(x) / (kt * std::hypot(x, y)));
    const double L = std::hypot(x, y);
    return (mu * fn(x) * y - fn(x) * x) / L - bond(x);
  }
};

}  // namespace

TEST_CASE("AGrainOnAClampedGrainSticksBelowCoulombsStaticThresholdAndSlipsAboveIt") {
  const testing::TempDir probe;
  const auto m0 = assembly::build_model(block(probe, 0.0));
  REQUIRE(m0.pairs.size() == 1);  // 1-2 only
  const Block b{m0};
  const double h_star = b.threshold();
  INFO("threshold " << h_star);
  REQUIRE(h_star > 0.09);
  REQUIRE(h_star < 0.12);  // mu f_n = 0.1, plus the bond's pull, less the tilt
  {
    const testing::TempDir dir;
    auto sc = block(dir, 0.995 * h_star);
    const auto m = assembly::build_model(sc);
    const auto t = one_increment(m, sc);
    const auto& s = t.steps.back();
    const double x = b.stuck_x(0.995 * h_star);
    CHECK(s.u[3] == Approx(x).margin(1e-10));
    REQUIRE(s.friction->contacts.size() == 1);
    const auto& c = s.friction->contacts[0];
    CHECK_FALSE(c.slipping);
    CHECK(std::abs(c.ft) < b.mu * b.fn(x));
    CHECK(std::abs(c.ft) > 0.99 * b.mu * b.fn(x));  // close to the bound
  }
  {
    const testing::TempDir dir;
    auto sc = block(dir, 1.005 * h_star);
    const auto m = assembly::build_model(sc);
    const auto t = testing::trace_all(m, sc.path);
    INFO(t.summary.message);
    const auto& s = t.steps.back();
    REQUIRE(s.friction->contacts.size() == 1);
    // Past the threshold it slips, until the bond's pull and the bound mu f_n balance the push.
    REQUIRE(t.summary.ok());
    CHECK(s.friction->contacts[0].slipping);
    const double h = 1.005 * h_star;
    double lo = 0, hi = 0.1;
    const auto g = [&](double x) { return h + b.bond(x) + b.fn(x) * (x - b.mu * b.y) / std::hypot(x, b.y); };
    for (int it = 0; it < 200; ++it) (g(0.5 * (lo + hi)) > 0 ? lo : hi) = 0.5 * (lo + hi);
    CHECK(s.u[3] == Approx(0.5 * (lo + hi)).margin(1e-10));
    CHECK(s.u[3] > b.stuck_x(0.995 * h_star));
  }
}

TEST_CASE("TheFrictionalResidualsJacobianIsKffPlusTheCouplingsAgainstFiniteDifferences") {
  // Grain 1 free (x, y, turn) between clamped grain 0 below, in contact, and clamped grain 2 bonded
  // beside it; the increment starts from a state of the 0-1 contact with force f0 where the centre
  // difference and turns were others. Sticking (f0 small) and slipping (f0 past the bound), either
  // sign: the Jacobian of the residual along random directions, by central differences, is K_ff v
  // plus the rank-one couplings (GMRES's operator, linear.cpp).
  const testing::TempDir dir;
  auto sc = three_grains(dir, 1, 0.5);
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {0}, 0.05, -0.03, 0.02));  // prescribed motion into the contact
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {2}, 0.1, 0.0, 0.0));
  const auto m = assembly::build_model(sc);
  REQUIRE(m.free() == 3);
  std::vector<double> u(9, 0.0);
  u[3] = 0.013, u[4] = -0.021, u[5] = 0.004;  // overlap about 0.02: f_n about 0.2, bound 0.1
  for (const double f0 : {0.03, -0.05, 0.3, -0.3}) {
    INFO("f0 " << f0);
    assembly::FrictionState start;
    start.contacts.push_back({0, 1, f0, 0.0125, 0.9795, 0.0, 0.0038, false});
    start.u = u;
    assembly::Assembler as(m);
    as.set_friction(&start);
    assembly::Evaluation ev;
    as.evaluate(u, 0, true, ev);
    {  // dr/dlambda: the residual's change as the prescribed motion moves, by central differences
      const double h = 1e-7;
      std::vector<double> up = u, um = u;
      assembly::apply_prescribed(m, h, up);
      assembly::apply_prescribed(m, -h, um);
      assembly::Evaluation ep, em;
      as.evaluate(up, h, false, ep);
      as.evaluate(um, -h, false, em);
      REQUIRE(ep.slipping == ev.slipping);
      REQUIRE(em.slipping == ev.slipping);
      for (int f = 0; f < 3; ++f)
        CHECK(ev.dr_dlambda[f] == Approx((ep.residual[f] - em.residual[f]) / (2 * h)).epsilon(1e-6).margin(1e-9));
    }
    REQUIRE(ev.contacts == 1);
    CHECK(ev.slipping == (std::abs(f0) > 0.2 ? 1 : 0));
    // Copies: the evaluations at u +- h v below replace the assembler's couplings (and would shift
    // those of the next direction by h).
    const linalg::SymmetricMatrix K = as.matrix();
    const auto couplings = as.couplings();
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> uni(-1, 1);
    for (int trial = 0; trial < 5; ++trial) {
      std::vector<double> v(3);
      for (double& c : v) c = uni(rng);
      std::vector<double> Jv(3, 0.0);
      for (int c = 0; c < K.n; ++c)
        for (int e = K.colptr[c]; e < K.colptr[c + 1]; ++e) {
          const int r = K.rowind[e];
          Jv[r] += K.values[e] * v[c];
          if (r != c) Jv[c] += K.values[e] * v[r];
        }
      for (const auto& cp : couplings) {
        double w = 0;
        for (int b = 0; b < 4; ++b)
          if (cp.cols[b] >= 0) w += cp.v[b] * v[cp.cols[b]];
        for (int a = 0; a < 6; ++a)
          if (cp.rows[a] >= 0) Jv[cp.rows[a]] += cp.u[a] * w;
      }
      const double h = 1e-7;
      std::vector<double> up = u, um = u;
      for (int f = 0; f < 3; ++f) up[m.free_dofs[f]] += h * v[f], um[m.free_dofs[f]] -= h * v[f];
      assembly::Evaluation ep, em;
      as.evaluate(up, 0, false, ep);
      as.evaluate(um, 0, false, em);
      REQUIRE(ep.slipping == ev.slipping);
      REQUIRE(em.slipping == ev.slipping);
      double err = 0, size = 0;
      for (int f = 0; f < 3; ++f) {
        const double fd = (ep.residual[f] - em.residual[f]) / (2 * h);
        err = std::max(err, std::abs(fd - Jv[f]));
        size = std::max(size, std::abs(fd));
      }
      CHECK(err <= 1e-7 * size);  // the differences' round-off: about eps |r| / h = 1e-8 of the size
    }
  }
}

TEST_CASE("ARigidMotionOfTwoGrainsInContactSlipsNotAtAllAndKeepsItsTangentialForce") {
  // energies::friction's slip is objective: the pair turned by phi about any point, each grain turned
  // by phi too, leaves the trial force f0 as it was (below the bound: it sticks with it).
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> uni(-1, 1);
  for (int trial = 0; trial < 50; ++trial) {
    const double ri = 0.5 + 0.2 * uni(rng), rj = 0.5 + 0.2 * uni(rng), angle = 3 * uni(rng), phi = 2 * uni(rng);
    const double L = 0.98 * (ri + rj), dx0 = L * std::cos(angle), dy0 = L * std::sin(angle);
    const double dx = std::cos(phi) * dx0 - std::sin(phi) * dy0, dy = std::sin(phi) * dx0 + std::cos(phi) * dy0;
    const double f0 = 0.05 * uni(rng);
    const auto f = energies::friction(ri, rj, 10, 0.1, dx, dy, dx0, dy0, phi, phi, f0);
    CHECK_FALSE(f.slipping);
    CHECK(f.ft == Approx(f0).margin(1e-14));
    CHECK(f.work == 0.0);
    // Turning one grain against the other slips: by its lever arm times the turn.
    const auto g = energies::friction(ri, rj, 10, 1e9, dx, dy, dx0, dy0, phi, phi + 1e-3, f0);
    CHECK(g.ft == Approx(f0 + 10 * 1e-3 * (L - 0.5 * (ri - rj + L))).epsilon(1e-9));
  }
}

TEST_CASE("AContactThatStartsItsIncrementAtTheBoundSlipsOnOrHoldsWithTheSameForce") {
  // An increment that starts at Coulomb's bound and has not moved: the same force either way; slipping
  // (no tangential stiffness) by default, its spring where the descent marks it holding; once it
  // moves on in the slip's direction it slips whatever the mark, and back it sticks.
  const double ri = 0.5, rj = 0.6, kt = 2, bound = 0.3, dx = 1.05, dy = 0.1;
  for (const double f0 : {bound, -bound}) {
    const auto slips = energies::friction(ri, rj, kt, bound, dx, dy, dx, dy, 0, 0, f0);
    const auto holds = energies::friction(ri, rj, kt, bound, dx, dy, dx, dy, 0, 0, f0, true);
    CHECK(slips.ft == f0);
    CHECK(holds.ft == f0);
    CHECK(slips.slipping);
    CHECK_FALSE(holds.slipping);
    CHECK(slips.stiffness == 0.0);
    CHECK(holds.stiffness == kt);
    CHECK(slips.work == 0.0);
    CHECK(holds.work == 0.0);
    // Turning grain i by dth slips j past i by -rho_i dth: the trial moves by kt rho_i dth.
    const double rho_i = 0.5 * (ri - rj + std::hypot(dx, dy)), turn = 1e-3 * (f0 > 0 ? 1 : -1);
    const auto on = energies::friction(ri, rj, kt, bound, dx, dy, dx, dy, turn, 0, f0, true);
    CHECK(on.slipping);
    CHECK(on.ft == f0);
    CHECK(on.work == Approx(bound * rho_i * 1e-3).epsilon(1e-12));
    const auto back = energies::friction(ri, rj, kt, bound, dx, dy, dx, dy, -turn, 0, f0, true);
    CHECK_FALSE(back.slipping);
    CHECK(back.ft == Approx(f0 - kt * rho_i * turn).epsilon(1e-12));
  }
}

namespace {

// A block of three bonded grains (3, 4, 5) on a clamped row of three (0, 1, 2), each block grain on its
// own, pressed down by its prescribed y (turns held), pushed along x by a load h each, and held along
// x by a bond of grain 5 to clamped grain 6 beside it (a loaded piece must be held by its constraints).
scene::Scene block_on_row(const testing::TempDir& dir, double h) {
  scene::Scene s = testing::lattice(1, 1);
  s.grains.lattice = scene::Lattice::file;
  s.grains.file = dir.write("row.csv", "x,y,radius\n0,0,0.5\n1,0,0.5\n2,0,0.5\n0,1.000000001,0.5\n1,1.000000001,0.5\n"
                                       "2,1.000000001,0.5\n3,1.000000001,0.5\n");
  s.grains.contact_tolerance = 0;
  s.interactions = {20.0, 0.1, 0.5, {}};  // stiff bonds: the load's first predictor stays near the contacts
  s.contact.stiffness = 10;
  s.contact.friction = 0.5;
  s.constraints.push_back(testing::constrain(SelectKind::ids, {0, 1, 2, 6}, 0.0, 0.0, 0.0));
  s.constraints.push_back(testing::constrain(SelectKind::ids, {3, 4, 5}, std::nullopt, -0.02, 0.0));
  scene::Load load;
  load.select.kind = SelectKind::ids;
  load.select.ids = {3, 4, 5};
  load.fx = h;
  s.loads.push_back(load);
  s.path.method = continuation::Method::newton;
  s.path.step = 1;
  s.path.tolerance = 1e-12;
  s.path.max_iterations = 100;  // one increment
  return s;
}

// The block at lambda = 1 in one increment from lambda = 0, solved here: the x of grains 3, 4, 5 where
// the load, the bonds (the pair law) and each grain's contact with the grain below (normal law, and
// f_t = k_t L atan(x / y) while within mu f_n, else mu f_n: the increment's slip from the reference)
// balance. Newton with a difference Jacobian on the three unknowns; `ratio` gets the largest
// |f_t| / (mu f_n) of the sticking law (above 1: some contact slips).
struct RowBlock {
  const assembly::Model& m;
  double y = 1.000000001 - 0.02, k = 10, kt = 10, mu = 0.5;
  std::array<double, 3> forces(const std::array<double, 3>& x, double h, double* ratio) const {
    std::vector<double> u(21, 0.0);
    for (int g = 3; g < 6; ++g) u[3 * g] = x[g - 3], u[3 * g + 1] = y - 1.000000001;
    std::array<double, 3> r{h, h, h};
    for (std::size_t p = 0; p < m.pairs.size(); ++p) {
      energies::Vec6 g;
      energies::evaluate(m.geometry[p], m.constants[p], assembly::pair_state(m, p, u), &g, nullptr);
      for (const auto& [grain, at] : {std::pair{m.pairs[p].i, 0}, std::pair{m.pairs[p].j, 3}})
        if (grain >= 3 && grain <= 5) r[grain - 3] -= g[at];
    }
    if (ratio) *ratio = 0;
    for (int c = 0; c < 3; ++c) {
      const double L = std::hypot(x[c], y), fn = k * (1 - L - 1e-12);
      double ft = kt * L * std::atan(x[c] / y);
      if (ratio) *ratio = std::max(*ratio, std::abs(ft) / (mu * fn));
      if (std::abs(ft) >= mu * fn) ft = std::copysign(mu * fn, ft);
      r[c] += fn * x[c] / L - ft * y / L;
    }
    return r;
  }
  std::array<double, 3> solve(double h, double* ratio = nullptr) const {
    std::array<double, 3> x{0, 0, 0};
    for (int it = 0; it < 100; ++it) {
      const auto r = forces(x, h, nullptr);
      double J[3][4];
      for (int c = 0; c < 3; ++c) {
        auto xp = x, xm = x;
        xp[c] += 1e-7, xm[c] -= 1e-7;
        const auto rp = forces(xp, h, nullptr), rm = forces(xm, h, nullptr);
        for (int q = 0; q < 3; ++q) J[q][c] = (rp[q] - rm[q]) / 2e-7;
      }
      for (int q = 0; q < 3; ++q) J[q][3] = -r[q];
      for (int c = 0; c < 3; ++c)  // Gauss-Jordan, no pivoting needed (diagonally dominant)
        for (int q = 0; q < 3; ++q)
          if (q != c) {
            const double l = J[q][c] / J[c][c];
            for (int e = c; e < 4; ++e) J[q][e] -= l * J[c][e];
          }
      for (int c = 0; c < 3; ++c) x[c] += J[c][3] / J[c][c];
    }
    forces(x, h, ratio);
    return x;
  }
  double threshold() const {  // the load at which the first contact's sticking force reaches mu f_n
    double lo = 0, hi = 0.5;
    for (int it = 0; it < 60; ++it) {
      double ratio = 0;
      solve(0.5 * (lo + hi), &ratio);
      (ratio < 1 ? lo : hi) = 0.5 * (lo + hi);
    }
    return 0.5 * (lo + hi);
  }
};

}  // namespace

TEST_CASE("ABlockOnAClampedRowSticksBelowItsStaticThresholdAndSlipsAboveIt") {
  const testing::TempDir probe;
  const auto m0 = assembly::build_model(block_on_row(probe, 0.0));
  REQUIRE(m0.pairs.size() == 5);  // 0-1, 1-2 below; 3-4, 4-5, 5-6 above: none across
  const RowBlock b{m0};
  const double h_star = b.threshold();
  INFO("threshold " << h_star);
  REQUIRE(h_star > 0.09);  // mu f_n = 0.1 a grain, plus the anchor's share, less the tilt
  for (const double factor : {0.995, 1.005}) {
    INFO("load " << factor << " of the threshold");
    const testing::TempDir dir;
    auto sc = block_on_row(dir, factor * h_star);
    const auto m = assembly::build_model(sc);
    const auto t = one_increment(m, sc);
    const auto& s = t.steps.back();
    const auto x = b.solve(factor * h_star);
    for (int g = 3; g < 6; ++g) CHECK(s.u[3 * g] == Approx(x[g - 3]).margin(1e-10));
    REQUIRE(s.friction->contacts.size() == 3);
    int slipping = 0;
    for (const auto& c : s.friction->contacts) slipping += c.slipping;
    if (factor < 1) CHECK(slipping == 0);
    else CHECK(slipping >= 1);
  }
}

// The equilibrium path against solutions derived by hand, and every step against the model.
#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <optional>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.energies;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.continuation;
import lagrain.testing;

using namespace lagrain;
using testing::trace_all;
using testing::Traced;
using scene::SelectKind;

using testing::stretch_block;

namespace {

// A straight chain along x, grain 0 clamped, the last grain turned by `turn` (free to move).
scene::Scene bent_chain(int n, double turn) {
  auto sc = testing::lattice(n, 1);
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {0}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {n - 1}, std::nullopt, std::nullopt, turn));
  sc.contact.enabled = false;  // the closed ring puts the last grain onto the first: the pair law alone
  return sc;
}

// Negative eigenvalues of K_ff by a dense eigen-solve, independent of the LDL^T.
int dense_inertia(const assembly::Model& m, const std::vector<double>& u, double lambda) {
  assembly::Assembler as(m);
  assembly::Evaluation ev;
  as.evaluate(u, lambda, true, ev);
  const auto eig = linalg::dense_eigenvalues(as.matrix());
  return static_cast<int>(std::count_if(eig.begin(), eig.end(), [](double e) { return e < 0; }));
}

}  // namespace

TEST_CASE("UniformStretchOfASquareBlockIsExact") {
  const int nx = 6, ny = 4;
  const double delta = 0.3, a = 1.0;
  const auto sc = stretch_block(nx, ny, delta);
  const auto m = assembly::build_model(sc);
  for (auto method : {scene::Method::riks, scene::Method::newton}) {
    scene::PathOptions o;
    o.method = method;
    o.step = 0.1;
    const auto t = trace_all(m, o);
    REQUIRE(t.summary.ok());
    REQUIRE(t.steps.back().lambda == 1.0);  // lands exactly on lambda_end
    for (const auto& s : t.steps) {
      // Each of the ny (nx-1) horizontal pairs stretches by delta lambda / (nx-1); nothing else strains.
      const double dl = delta * s.lambda / (nx - 1);
      const double energy = ny * (nx - 1) * 0.5 * a * dl * dl;
      const double reaction = ny * a * delta * delta * s.lambda / (nx - 1);  // = dE/dlambda
      REQUIRE(s.energy() == Approx(energy).epsilon(1e-10).margin(1e-300));
      REQUIRE(s.bend == Approx(0).margin(1e-20));
      REQUIRE(s.slide == Approx(0).margin(1e-20));
      REQUIRE(s.reaction == Approx(reaction).epsilon(1e-10).margin(1e-300));
      REQUIRE(s.negative_eigenvalues == 0);
      REQUIRE(s.residual <= o.tolerance);
    }
  }
}

TEST_CASE("PureBendingClosesAClampedChainIntoARing") {
  // An end rotation of 2 pi bends every one of the n-1 pairs by theta = 2 pi lambda/(n-1) with no
  // stretch or slide: each pair has beta_i = -theta/2, beta_j = theta/2, so the centres sit on a
  // polygon of side 2 r cos(theta/2), which closes at lambda = 1. Energy b (2 pi lambda)^2 / (2 (n-1)).
  const int n = 13;
  const double b = 0.1, r = 0.5;
  const auto sc = bent_chain(n, 2 * M_PI);
  const auto m = assembly::build_model(sc);
  scene::PathOptions o;
  o.step = 0.1;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  for (const auto& s : t.steps) {
    const double theta = 2 * M_PI * s.lambda / (n - 1);
    REQUIRE(s.energy() == Approx(0.5 * b * theta * theta * (n - 1)).epsilon(1e-9).margin(1e-300));
    REQUIRE(s.stretch < 1e-18 + 1e-9 * s.energy());
    REQUIRE(s.slide < 1e-18 + 1e-9 * s.energy());
    REQUIRE(s.reaction == Approx(b * theta * 2 * M_PI).epsilon(1e-9).margin(1e-300));  // moment times ubar
    for (int k = 0; k < n; ++k) REQUIRE(s.u[3 * k + 2] == Approx(theta * k).margin(1e-9));
    for (int k = 0; k + 1 < n; ++k) {
      const double dx = (2 * r * (k + 1) + s.u[3 * (k + 1)]) - (2 * r * k + s.u[3 * k]);
      const double dy = s.u[3 * (k + 1) + 1] - s.u[3 * k + 1];
      REQUIRE(std::hypot(dx, dy) == Approx(2 * r * std::cos(theta / 2)).epsilon(1e-9));
    }
  }
  const auto& last = t.steps.back();
  REQUIRE(t.steps.size() >= 8);  // a path, not one jump
  REQUIRE(last.lambda == 1.0);
  // The ring closes: the last centre comes back onto the first.
  const double xl = 2 * r * (n - 1) + last.u[3 * (n - 1)], yl = last.u[3 * (n - 1) + 1];
  REQUIRE(std::hypot(xl, yl) < 1e-8);
  REQUIRE(last.u[3 * (n - 1) + 2] == Approx(2 * M_PI));
}

TEST_CASE("NewtonConvergesQuadraticallyNearASolution") {
  // Start near the exact ring solution at lambda = 0.6 and watch the residual of plain Newton steps.
  const int n = 9;
  const double r = 0.5, lambda = 0.6;
  const auto sc = bent_chain(n, 2 * M_PI);
  const auto m = assembly::build_model(sc);
  const double theta = 2 * M_PI * lambda / (n - 1);
  std::vector<double> u(m.dofs());
  double x = 0, y = 0;  // polygon vertices: side 2 r cos(theta/2), pair direction (k + 1/2) theta
  for (int k = 0; k < n; ++k) {
    u[3 * k] = x - 2 * r * k + 0.02 * std::sin(3.0 * k);  // plus a perturbation
    u[3 * k + 1] = y + 0.02 * std::cos(2.0 * k);
    u[3 * k + 2] = theta * k + 0.02 * std::sin(1.0 * k);
    x += 2 * r * std::cos(theta / 2) * std::cos((k + 0.5) * theta);
    y += 2 * r * std::cos(theta / 2) * std::sin((k + 0.5) * theta);
  }
  assembly::Assembler as(m);
  linalg::SparseSolver solver;
  assembly::Evaluation ev;
  std::vector<double> rhs, du, res;
  for (int it = 0; it < 8; ++it) {
    assembly::apply_prescribed(m, lambda, u);
    as.evaluate(u, lambda, true, ev);
    res.push_back(ev.residual_norm);
    if (ev.residual_norm < 1e-14) break;
    solver.factorize(as.matrix());
    rhs.resize(ev.residual.size());
    for (std::size_t f = 0; f < rhs.size(); ++f) rhs[f] = -ev.residual[f];
    solver.solve(rhs, du);
    for (int f = 0; f < m.free(); ++f) u[m.free_dofs[f]] += du[f];
  }
  INFO("residuals: " << res[0] << " " << res[1] << " " << res[2] << " " << res[3]);
  REQUIRE(res.size() >= 4);
  // Quadratic: r_{k+1} <= C r_k^2 with one C for the whole sequence, until round-off.
  double C = 0;
  for (std::size_t k = 1; k < res.size(); ++k)
    if (res[k] > 1e-13) C = std::max(C, res[k] / (res[k - 1] * res[k - 1]));
  REQUIRE(C < 50);
  for (std::size_t k = 1; k < res.size(); ++k)
    if (res[k - 1] < 1e-3 && res[k] > 1e-13) REQUIRE(res[k] < 1e-2 * res[k - 1]);  // superlinear
  REQUIRE(res.back() < 1e-13);
}

TEST_CASE("EveryStepOfAShearIsAnEquilibriumWithTheTrueInertia") {
  auto sc = testing::lattice(5, 4, scene::Lattice::hexagonal);
  sc.constraints.push_back(testing::constrain(SelectKind::bottom, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(SelectKind::top, {}, 1.5, -0.2, 0.0));
  sc.interactions.scatter = {true, true, true, 0.3, 11};
  const auto m = assembly::build_model(sc);
  scene::PathOptions o;
  o.step = 0.1;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  REQUIRE(t.steps.size() > 5);
  double previous_energy = 0, previous_reaction = 0, previous_lambda = 0;
  for (const auto& s : t.steps) {
    const auto c = testing::check_state(m, s.u, s.lambda);
    REQUIRE(c.relative_residual <= o.tolerance);
    REQUIRE(s.energy() == Approx(c.energy).epsilon(1e-10).margin(1e-300));
    REQUIRE(s.stretch == Approx(c.stretch).epsilon(1e-10).margin(1e-300));
    REQUIRE(s.bend == Approx(c.bend).epsilon(1e-10).margin(1e-300));
    REQUIRE(s.slide == Approx(c.slide).epsilon(1e-10).margin(1e-300));
    REQUIRE(s.reaction == Approx(c.reaction).epsilon(1e-10).margin(1e-300));
    REQUIRE(s.negative_eigenvalues == dense_inertia(m, s.u, s.lambda));
    // Under displacement control dE/dlambda = R: the trapezoid rule brackets the energy increment.
    if (s.step > 0) {
      const double dE = s.energy() - previous_energy;
      const double trapezoid = 0.5 * (s.reaction + previous_reaction) * (s.lambda - previous_lambda);
      REQUIRE(dE == Approx(trapezoid).epsilon(0.05));
    }
    previous_energy = s.energy();
    previous_reaction = s.reaction;
    previous_lambda = s.lambda;
  }
}

TEST_CASE("LoadControlAndRiksAgreeOnAMonotonicPath") {
  auto sc = testing::shear_block(4, 3, 0.8);
  const auto m = assembly::build_model(sc);
  scene::PathOptions riks, newton;
  newton.method = scene::Method::newton;
  newton.step = 0.125;
  const auto a = trace_all(m, riks), b = trace_all(m, newton);
  REQUIRE(a.summary.ok());
  REQUIRE(b.summary.ok());
  REQUIRE(b.steps.size() == 9);
  // Same final equilibrium (unique on this stable path) from both methods.
  REQUIRE(a.steps.back().reaction == Approx(b.steps.back().reaction).epsilon(1e-9));
  REQUIRE(a.steps.back().energy() == Approx(b.steps.back().energy()).epsilon(1e-9));
}

TEST_CASE("AMembraneFarFromTheOriginStillConvergesToTheTolerance") {
  // Centre differences formed as (G_j - G_i) + (u_j - u_i) keep the residual's round-off at the
  // pairs' own scale: formed from absolute centres, a 100 x 100 membrane stalled near 1e-12
  // absolute (2e-9 relative) and never took its first step.
  auto sc = testing::shear_block(100, 100, 10.0);
  const auto m = assembly::build_model(sc);
  scene::PathOptions o;
  o.step = 0.01;
  o.lambda_end = 0.02;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.ok());
  REQUIRE(t.summary.cutbacks == 0);
  for (const auto& s : t.steps) REQUIRE(testing::check_state(m, s.u, s.lambda).relative_residual <= o.tolerance);
}

// The Riks landing (issue 12): a last step whose predictor passes lambda_end first tries Newton at
// lambda_end itself. Just past the arch's first fold (lambda_c = 0.0323129) there is no
// equilibrium at lambda_end = 0.0324 near the primary branch: those tries fail to converge, and the
// steps go by Riks, round the fold and the snap, to lambda_end on the far branch. A landing that
// took a jump there (or gave up the step) would miss both folds.
TEST_CASE("ALandingWithNoEquilibriumNearTheFoldGoesRoundItByRiks") {
  auto sc = scene::load_scene(std::string(LAGRAIN_SOURCE_DIR) + "/gallery/arch-snap.toml");
  sc.path.lambda_end = 0.0324;
  const auto m = assembly::build_model(sc);
  const auto t = testing::trace_all(m, sc.path);
  INFO(t.summary.full());
  REQUIRE(t.summary.termination == continuation::Termination::reached_end);
  REQUIRE(t.steps.back().lambda == 0.0324);
  std::vector<double> folds;
  for (const auto& c : t.summary.critical)
    if (c.type == continuation::Event::limit) folds.push_back(c.lambda);
  REQUIRE(folds.size() == 2);
  // Where the gallery's path to lambda_end = 0.3 locates them.
  CHECK(std::abs(folds[0] - 0.03231288668882952) <= 1e-9);
  CHECK(std::abs(folds[1] - 0.017146403800664126) <= 1e-9);
  // On the far (snapped, stable) branch: deflected past the second fold's 1.472.
  CHECK(t.steps.back().load_displacement > 1.5);
  CHECK(t.steps.back().negative_eigenvalues == 0);
  CHECK(t.summary.cutbacks == 0);
}

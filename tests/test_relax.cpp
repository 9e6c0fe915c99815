// Dynamic relaxation (method = "relax", FIRE at fixed lambda) against exact solutions and against Riks.
#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <optional>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.continuation;
import lagrain.testing;

using namespace lagrain;
using scene::SelectKind;
using testing::trace_all;

namespace {

scene::PathOptions relax_options(double tolerance, double step = 0.25) {
  scene::PathOptions o;
  o.method = scene::Method::relax;
  o.relax_tolerance = tolerance;
  o.step = step;
  return o;
}

// A square membrane, bottom row clamped, top row moved sideways by `shift` without turning.
assembly::Model shear(int nx, int ny, double shift) {
  auto sc = testing::shear_block(nx, ny, shift);
  return assembly::build_model(sc);
}

// Largest difference of the free unknowns (rotations times the mean radius) relative to the largest
// displacement of the reference state.
double state_error(const assembly::Model& m, const std::vector<double>& u, const std::vector<double>& ref) {
  double diff = 0, size = 0;
  for (int f = 0; f < m.free(); ++f) {
    const int d = m.free_dofs[f];
    const double w = d % 3 == 2 ? m.length_scale : 1.0;
    diff = std::max(diff, w * std::abs(u[d] - ref[d]));
    size = std::max(size, w * std::abs(ref[d]));
  }
  return diff / size;
}

}  // namespace

TEST_CASE("RelaxReachesTheExactUniformStretchToItsTolerance") {
  const int nx = 6, ny = 4;
  const double delta = 0.3, a = 1.0;
  const auto m = assembly::build_model(testing::stretch_block(nx, ny, delta));
  for (double tolerance : {1e-4, 1e-8}) {
    INFO("relax_tolerance " << tolerance);
    const auto o = relax_options(tolerance, 0.1);
    const auto t = trace_all(m, o);
    REQUIRE(t.summary.ok());
    REQUIRE(t.summary.method == "relax");
    REQUIRE(t.steps.size() == 11);
    REQUIRE(t.steps.back().lambda == 1.0);  // lands exactly on lambda_end
    for (const auto& s : t.steps) {
      INFO("step " << s.step << " lambda " << s.lambda);
      REQUIRE(s.lambda == Approx(0.1 * s.step).epsilon(1e-15));  // k * step, no drift
      const double dl = delta * s.lambda / (nx - 1);
      const double energy = ny * (nx - 1) * 0.5 * a * dl * dl;
      const double reaction = ny * a * delta * delta * s.lambda / (nx - 1);
      REQUIRE(s.residual <= tolerance);
      REQUIRE(testing::check_state(m, s.u, s.lambda).relative_residual <= tolerance);
      // A residual r relative to the reactions moves the reaction by about r of itself and the
      // energy by about r^2 of itself (the energy is stationary at the solution).
      REQUIRE(s.reaction == Approx(reaction).epsilon(10 * tolerance).margin(1e-300));
      REQUIRE(s.energy() == Approx(energy).epsilon(10 * tolerance).margin(1e-300));
      REQUIRE(s.negative_eigenvalues == 0);
      // FIRE iterations at this lambda: none at the unloaded reference, at least one after each
      // lambda step (which leaves a residual above the tolerance: the history's first entry).
      REQUIRE(s.history.back() == Approx(s.residual).margin(1e-300));
      if (s.step == 0) {
        REQUIRE(s.history.size() == 1);
        REQUIRE(s.iterations == 0);
      } else {
        REQUIRE(s.history.size() == 2);
        REQUIRE(s.history.front() > tolerance);
        REQUIRE(s.iterations >= 1);
      }
      REQUIRE(s.iterations <= o.relax_max_iterations);
    }
    int iterations = 0;
    for (const auto& s : t.steps) iterations += s.iterations;
    REQUIRE(iterations == t.summary.iterations);  // the summary counts the same iterations
  }
}

TEST_CASE("RelaxAgreesWithRiksOnAShearedMembraneAsItsToleranceShrinks") {
  const auto m = shear(8, 5, 1.6);
  // Riks landing exactly on each lambda that relax visits.
  std::vector<continuation::Step> riks;
  for (double lambda : {0.5, 1.0}) {
    scene::PathOptions o;
    o.tolerance = 1e-12;
    o.step = 0.1;
    o.lambda_end = lambda;
    const auto t = trace_all(m, o);
    REQUIRE(t.summary.ok());
    REQUIRE(t.steps.back().lambda == lambda);
    riks.push_back(t.steps.back());
  }
  std::vector<double> worst;
  for (double tolerance : {1e-5, 1e-8}) {
    INFO("relax_tolerance " << tolerance);
    const auto t = trace_all(m, relax_options(tolerance));
    REQUIRE(t.summary.ok());
    double state = 0, reaction = 0;
    for (const auto& r : riks) {
      const auto s = std::find_if(t.steps.begin(), t.steps.end(), [&](const auto& s) { return s.lambda == r.lambda; });
      REQUIRE(s != t.steps.end());
      REQUIRE(s->residual <= tolerance);
      state = std::max(state, state_error(m, s->u, r.u));
      reaction = std::max(reaction, std::abs(s->reaction - r.reaction) / std::abs(r.reaction));
    }
    INFO("state error " << state << ", reaction error " << reaction);
    // The error of the state is the residual over the softest stiffness: bounded by a fixed
    // multiple of the tolerance, the same multiple at both tolerances.
    CHECK(state <= 10 * tolerance);
    CHECK(reaction <= 10 * tolerance);
    worst.push_back(std::max(state, reaction));
  }
  REQUIRE(worst[1] < 1e-2 * worst[0]);  // a thousand times smaller tolerance, a hundred times smaller error
}

TEST_CASE("RelaxReportsTheTrueInertiaOfTheStatesItFinds") {
  // A column pushed past its buckling load: FIRE stays on the straight path (no sideways force
  // there, by symmetry), which becomes unstable; the count must say so.
  auto sc = testing::lattice(1, 6);
  sc.interactions = {10.0, 1.0, 10.0, {}};
  sc.constraints.push_back(testing::constrain(SelectKind::bottom, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(SelectKind::top, {}, std::nullopt, -0.3, std::nullopt));
  const auto m = assembly::build_model(sc);
  const auto t = trace_all(m, relax_options(1e-8, 0.1));
  REQUIRE(t.summary.ok());
  int unstable = 0;
  for (const auto& s : t.steps) {
    INFO("step " << s.step << " lambda " << s.lambda);
    assembly::Assembler as(m);
    assembly::Evaluation ev;
    auto u = s.u;
    as.evaluate(u, s.lambda, true, ev);
    const auto eig = linalg::dense_eigenvalues(as.matrix());
    REQUIRE(s.negative_eigenvalues == std::count_if(eig.begin(), eig.end(), [](double e) { return e < 0; }));
    unstable += s.negative_eigenvalues > 0;
  }
  REQUIRE(unstable > 0);  // the check above was not only of stable states
}

TEST_CASE("RelaxStopsCleanlyAtItsIterationCap") {
  const auto m = shear(8, 5, 1.6);
  auto o = relax_options(1e-10);
  o.relax_max_iterations = 20;
  const auto t = trace_all(m, o);
  REQUIRE(t.summary.termination == continuation::Termination::no_convergence);
  REQUIRE_THAT(t.summary.message, Catch::Contains("relax_max_iterations = 20"));
  REQUIRE(t.summary.message.find('\n') == std::string::npos);  // one line
  REQUIRE(t.steps.size() == 1);  // the reference state only: no unconverged state is handed on
  REQUIRE(t.summary.steps == 0);
  REQUIRE(t.summary.iterations == 20);
}

// The predictor's bordered tangent against finite differences of the traced path itself: at a
// fold (K_ff singular there: dlambda/ds = 0) and along the flat buckled branch of an Euler column
// (dlambda/ds ~ 0 with K_ff nearly singular all along it), where K t = -dr/dlambda is of no use.
#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <optional>
#include <vector>
import lagrain.scene;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.continuation;
import lagrain.testing;

using namespace lagrain;

namespace {

// Largest difference between the tangent of step k and the second-order finite difference of the
// path (free unknowns and lambda) over steps k-1, k, k+1 in arc length, relative to the tangent's
// largest component.
double tangent_error(const assembly::Model& m, const std::vector<continuation::Step>& s, std::size_t k) {
  const double h1 = s[k].arc_length - s[k - 1].arc_length, h2 = s[k + 1].arc_length - s[k].arc_length;
  const double a = -h2 / (h1 * (h1 + h2)), b = (h2 - h1) / (h1 * h2), c = h1 / (h2 * (h1 + h2));
  const auto fd = [&](double fm, double f0, double fp) { return a * fm + b * f0 + c * fp; };
  double big = std::abs(s[k].dlambda_ds), worst = std::abs(s[k].dlambda_ds - fd(s[k - 1].lambda, s[k].lambda, s[k + 1].lambda));
  for (int f = 0; f < m.free(); ++f) {
    const int d = m.free_dofs[f];
    big = std::max(big, std::abs(s[k].tangent[f]));
    worst = std::max(worst, std::abs(s[k].tangent[f] - fd(s[k - 1].u[d], s[k].u[d], s[k + 1].u[d])));
  }
  return worst / big;
}

double smallest_to_largest_eigenvalue(const assembly::Model& m, const continuation::Step& s) {
  assembly::Assembler as(m);
  assembly::Evaluation ev;
  as.evaluate(s.u, s.lambda, true, ev);
  auto eig = linalg::dense_eigenvalues(as.matrix());
  double small = INFINITY, large = 0;
  for (double e : eig) small = std::min(small, std::abs(e)), large = std::max(large, std::abs(e));
  return small / large;
}

}  // namespace

TEST_CASE("TheTangentAtAFoldIsTheDerivativeOfThePath") {
  auto sc = testing::arch(21, 0.5 / std::sin(0.025));
  scene::Load load;
  load.select.kind = scene::SelectKind::ids;
  load.select.ids = {10};
  load.fy = -1.0;
  sc.loads.push_back(load);
  const auto m = assembly::build_model(sc);
  scene::PathOptions o;
  o.step = 0.002;
  o.max_step = 1;
  o.lambda_end = 0.3;
  o.max_steps = 130;  // past the first fold (at about arc length 0.2)
  const auto t = testing::trace_all(m, o);
  std::size_t k = 0;
  for (std::size_t j = 1; j + 1 < t.steps.size(); ++j)
    if (t.steps[j].event == continuation::Event::limit) k = j;
  REQUIRE(k > 0);
  const double singular = smallest_to_largest_eigenvalue(m, t.steps[k]);
  const double error = tangent_error(m, t.steps, k);
  INFO("fold at lambda " << t.steps[k].lambda << ": |mu|min/|mu|max = " << singular << ", dlambda/ds = "
                         << t.steps[k].dlambda_ds << ", tangent against finite differences " << error);
  REQUIRE(singular < 1e-7);                         // K_ff singular to the location's precision
  REQUIRE(std::abs(t.steps[k].dlambda_ds) < 1e-5);  // and the path turns there
  REQUIRE(error < 1e-3);
  for (std::size_t j = 1; j + 1 < t.steps.size(); ++j) {  // and everywhere else on the way
    INFO("step " << j);
    REQUIRE(tangent_error(m, t.steps, j) < 1e-3);
  }
}

TEST_CASE("TheTangentOnTheFlatBuckledBranchIsTheDerivativeOfThePath") {
  auto sc = testing::lattice(1, 21);
  sc.interactions.a = 1e5;
  sc.interactions.b = 1.0;
  sc.interactions.c = 1e5;
  sc.constraints.push_back(testing::constrain(scene::SelectKind::bottom, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(scene::SelectKind::top, {}, std::nullopt, -6.0, std::nullopt));
  const auto m = assembly::build_model(sc);
  scene::PathOptions o;
  o.step = 0.002;
  o.max_step = 1;
  o.lambda_end = 0.2;
  o.max_steps = 60;
  const auto t = testing::trace_all(m, o);
  std::size_t b = 0;
  for (std::size_t j = 0; j < t.steps.size(); ++j)
    if (t.steps[j].event == continuation::Event::bifurcation) b = j;
  REQUIRE(b > 0);
  REQUIRE(b + 12 < t.steps.size());
  for (std::size_t k = b + 2; k < b + 12; ++k) {
    const double error = tangent_error(m, t.steps, k);
    const double sway = std::abs(t.steps[k].u[3 * 20]);
    INFO("step " << k << " lambda " << t.steps[k].lambda << " sway " << sway << " dlambda/ds " << t.steps[k].dlambda_ds
                 << " |mu|min/|mu|max " << smallest_to_largest_eigenvalue(m, t.steps[k]) << " error " << error);
    REQUIRE(sway > 1e-3);                               // on the buckled branch
    REQUIRE(std::abs(t.steps[k].dlambda_ds) < 0.05);    // which is flat: lambda barely moves along it
    REQUIRE(error < 1e-3);
  }
}

// Zero modes of contact-held grains (README, "Zero modes"): grains that no bond or contact holds are
// pinned, released when a contact holds them, and every state is an exact equilibrium of what holds
// them — against solutions written here (a one- or two-dimensional minimisation of the contact law)
// and a dense inertia of K_ff without the pinned components.
#include <catch2/catch.hpp>
#include <algorithm>
#include <array>
#include <cmath>
#include <optional>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.geometry;
import lagrain.energies;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.continuation;
import lagrain.testing;

using namespace lagrain;
using scene::SelectKind;

namespace {

scene::Scene packing(const testing::TempDir& dir, const std::string& rows) {
  scene::Scene s = testing::lattice(1, 1);
  s.grains.lattice = scene::Lattice::file;
  s.grains.file = dir.write("packing.csv", "x,y,radius\n" + rows);
  s.interactions = {1.0, 0.1, 0.5, {}};
  return s;
}

// The pinned components of a step as (grain, component) and their causes.
bool pins(const continuation::Step& s, int grain, int component) {
  return std::find(s.pinned.begin(), s.pinned.end(), 3 * grain + component) != s.pinned.end();
}

// The energy of grain `g` at centre (x, y) against fixed discs, by the contact law itself, with its
// gradient: what a lone grain held by contacts minimises.
struct Disc {
  double x, y, r;
};
double cage_energy(const std::vector<Disc>& fixed, double r, double x, double y, double k, double* gx, double* gy) {
  double e = 0;
  if (gx) *gx = 0, *gy = 0;
  for (const Disc& d : fixed) {
    energies::Vec4 g;
    e += energies::contact(d.r, r, k, x - d.x, y - d.y, &g, nullptr).energy;
    if (gx) *gx += g[2], *gy += g[3];
  }
  return e;
}

// The path of `sc` in steps of `step` at most, to a tight tolerance; it must reach lambda_end.
testing::Traced traced(const assembly::Model& m, scene::Scene& sc, double step) {
  sc.path.step = step;
  sc.path.max_step = 1;
  sc.path.tolerance = 1e-11;
  auto t = testing::trace_all(m, sc.path);
  INFO(t.summary.message);
  REQUIRE(t.summary.ok());
  return t;
}

// Dense inertia of K_ff at a state, without its pinned components (which the path reports as held).
int dense_inertia(const assembly::Model& m, const continuation::Step& s) {
  assembly::Assembler as(m);
  assembly::Evaluation ev;
  as.evaluate(s.u, s.lambda, true, ev);
  const auto& K = as.matrix();
  std::vector<int> keep;
  for (int f = 0; f < K.n; ++f)
    if (!std::binary_search(as.pinned().begin(), as.pinned().end(), f)) keep.push_back(f);
  if (keep.empty()) return 0;
  std::vector<int> at(K.n, -1);
  for (std::size_t k = 0; k < keep.size(); ++k) at[keep[k]] = static_cast<int>(k);
  std::vector<std::vector<double>> dense(keep.size(), std::vector<double>(keep.size(), 0.0));
  for (int c = 0; c < K.n; ++c)
    for (int e = K.colptr[c]; e < K.colptr[c + 1]; ++e)
      if (at[c] >= 0 && at[K.rowind[e]] >= 0) dense[at[K.rowind[e]]][at[c]] = dense[at[c]][at[K.rowind[e]]] = K.values[e];
  linalg::SymmetricMatrix D;
  D.n = static_cast<int>(keep.size());
  D.colptr.push_back(0);
  for (int c = 0; c < D.n; ++c) {
    for (int r = 0; r <= c; ++r) D.rowind.push_back(r), D.values.push_back(dense[r][c]);
    D.colptr.push_back(static_cast<int>(D.rowind.size()));
  }
  const auto eig = linalg::dense_eigenvalues(D);
  return static_cast<int>(std::count_if(eig.begin(), eig.end(), [&](double v) { return v < -1e-12 * std::abs(eig.back()); }));
}

}  // namespace

TEST_CASE("AGrainWithoutBondsPushedOntoTwoFixedGrainsSitsWhereTheContactLawBalancesAndNeverTurns") {
  // Grain 2 (radius 0.5) is pushed down (its y prescribed) between two fixed grains of radii 0.5 and
  // 0.4; its x and rotation are free. It touches grain 0 first, rolls off it, then sits between both.
  const testing::TempDir dir;
  auto sc = packing(dir, "-0.55,0,0.5\n0.5,0,0.4\n0,1.2,0.5\n");
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {0, 1}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {2}, std::nullopt, -1.0, std::nullopt));
  sc.path.lambda_end = 0.5;
  const auto m = assembly::build_model(sc);
  const auto t = traced(m, sc, 0.02);
  const std::vector<Disc> fixed = {{-0.55, 0, 0.5}, {0.5, 0, 0.4}};
  int apart = 0, rolling = 0, seated = 0;
  bool met = false;  // it has touched a grain: from then on it is where the contacts left it
  for (const auto& s : t.steps) {
    INFO("step " << s.step << " lambda " << s.lambda);
    const double x = s.u[6], y = 1.2 + s.u[7];
    CHECK(s.u[8] == 0.0);  // the rotation never moves: nothing turns a grain without bonds
    CHECK(pins(s, 2, 2));
    CHECK(testing::check_state(m, s.u, s.lambda).relative_residual <= 1e-10);
    const double dA = std::hypot(x + 0.55, y), dB = std::hypot(x - 0.5, y);
    met |= s.contacts > 0 || x != 0.0;  // only a contact moves it in x
    if (!met) {  // touching nothing yet: its x is pinned
      ++apart;
      CHECK(pins(s, 2, 0));
      CHECK(dA > 1);
    } else if (dB > 0.9 * (1 + 1e-9)) {  // on grain 0 alone: it rolled off until the push vanished
      ++rolling;
      // Off grain 0 by no more than round-off: the push vanished (Newton may leave it a gap, where any x
      // is an equilibrium: then its x is pinned, as nothing holds it).
      CHECK(dA >= 1 - 1e-9);
      CHECK(pins(s, 2, 0) == (s.contacts == 0));
    } else if (dA < 1 - 1e-6 && dB < 0.9 - 1e-6) {  // between both: the law's own balance in x
      ++seated;
      CHECK_FALSE(pins(s, 2, 0));
      double gx = 0, gy = 0;
      cage_energy(fixed, 0.5, x, y, 1.0, &gx, &gy);
      CHECK(std::abs(gx) <= 1e-10);
      // The balance found independently: bisection on dE/dx between the two centres.
      double lo = -0.2, hi = 0.5;
      for (int it = 0; it < 200; ++it) {
        const double mid = 0.5 * (lo + hi);
        double g = 0, h = 0;
        cage_energy(fixed, 0.5, mid, y, 1.0, &g, &h);
        (g < 0 ? lo : hi) = mid;
      }
      CHECK(x == Approx(0.5 * (lo + hi)).margin(1e-9));
    }
    CHECK(s.negative_eigenvalues == dense_inertia(m, s));
  }
  CHECK(apart >= 3);
  CHECK(seated >= 3);
}

TEST_CASE("ARattlerInACageIsPinnedUntilTheCageClosesThenSitsInExactEquilibrium") {
  // Three grains of radii 0.5, 0.45, 0.55 around a free rattler (radius 0.5), moving in towards it;
  // the rattler has no bond: pinned (x, y, rotation) until contacts hold it, then the minimum of the
  // contact energy among the three, found here by Newton in two dimensions.
  const testing::TempDir dir;
  const double c = 1.6, radii[3] = {0.5, 0.45, 0.55}, angle[3] = {90, 210, 330};
  std::string rows = "0.05,-0.02,0.5\n";
  for (int k = 0; k < 3; ++k) {
    const double a = angle[k] * std::acos(-1.0) / 180;
    rows += std::to_string(c * std::cos(a)) + "," + std::to_string(c * std::sin(a)) + "," + std::to_string(radii[k]) + "\n";
  }
  auto sc = packing(dir, rows);
  const auto grains = geometry::build_grains(sc.grains);
  for (int k = 0; k < 3; ++k) {
    const double a = angle[k] * std::acos(-1.0) / 180;
    sc.constraints.push_back(testing::constrain(SelectKind::ids, {k + 1}, -0.7 * std::cos(a), -0.7 * std::sin(a), 0.0));
  }
  const auto m = assembly::build_model(sc);
  const auto t = traced(m, sc, 0.05);
  int pinned = 0, held = 0;
  bool met = false;
  for (const auto& s : t.steps) {
    INFO("step " << s.step << " lambda " << s.lambda);
    std::vector<Disc> now;
    for (int k = 1; k <= 3; ++k) now.push_back({grains[k].x + s.u[3 * k], grains[k].y + s.u[3 * k + 1], grains[k].radius});
    const double x = grains[0].x + s.u[0], y = grains[0].y + s.u[1];
    CHECK(s.u[2] == 0.0);
    CHECK(testing::check_state(m, s.u, s.lambda).relative_residual <= 1e-10);
    int touching = 0;
    for (const Disc& d : now) touching += std::hypot(x - d.x, y - d.y) < d.r + 0.5 - 1e-6;
    met |= s.contacts > 0 || s.u[0] != 0.0 || s.u[1] != 0.0;  // only a contact moves it
    if (!met) {
      ++pinned;
      CHECK(pins(s, 0, 0));
      CHECK(pins(s, 0, 1));
      CHECK(touching == 0);
    }
    if (touching == 3) {
      ++held;
      CHECK_FALSE(pins(s, 0, 0));
      CHECK_FALSE(pins(s, 0, 1));
      // The contact law's own balance on the rattler, and a minimum (its 2 x 2 Hessian, by differences).
      double gx = 0, gy = 0, ax = 0, ay = 0, bx = 0, by = 0;
      const double h = 1e-6;
      cage_energy(now, 0.5, x, y, 1.0, &gx, &gy);
      cage_energy(now, 0.5, x + h, y, 1.0, &ax, &ay);
      cage_energy(now, 0.5, x, y + h, 1.0, &bx, &by);
      CHECK(std::hypot(gx, gy) <= 1e-10);
      const double hxx = (ax - gx) / h, hxy = (bx - gx) / h, hyy = (by - gy) / h;
      CHECK(hxx > 0);
      CHECK(hxx * hyy - hxy * hxy > 0);
    }
    CHECK(s.negative_eigenvalues == dense_inertia(m, s));
  }
  CHECK(pinned >= 3);
  CHECK(held >= 3);
}

TEST_CASE("AChainWhoseMiddleGrainLosesBothBondsIsHeldByContactAloneAsTheSeriesLawSays") {
  // Five grains in a row, grain 0 clamped, grain 4 pushed by -0.2 along the row; the two bonds of the
  // middle grain fail in compression at dl = -0.01. Before: four bonds of stiffness a = 1 in series;
  // after: two bonds and two contacts of stiffness k = 2 in series, all carrying one force
  // N = shortening / (2 / a + 2 / k), the middle grain held by contact alone, its y and rotation pinned.
  auto sc = testing::lattice(5, 1);
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {0}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {4}, -0.2, 0.0, 0.0));
  sc.failure.stretch = 1.0;  // replaced per pair below
  sc.failure.both_signs = true;
  sc.contact.stiffness = 2.0;
  auto m = assembly::build_model(sc);
  for (std::size_t p = 0; p < m.pairs.size(); ++p) {
    const bool middle = m.pairs[p].i == 2 || m.pairs[p].j == 2;
    m.limits[p].stretch = middle ? 0.01 : INFINITY;
  }
  const auto t = traced(m, sc, 0.02);
  REQUIRE(t.summary.broken.size() == 2);
  int after = 0;
  std::vector<char> active(m.pairs.size(), 1);
  for (const auto& s : t.steps) {
    INFO("step " << s.step << " lambda " << s.lambda);
    for (int p : s.broken) active[p] = 0;
    CHECK(testing::check_state(m, s.u, s.lambda, active).relative_residual <= 1e-10);
    const double shortening = 0.2 * s.lambda;
    if (active[1]) {  // four bonds in series, the middle grain's bonds still there
      CHECK(s.u[6] == Approx(-shortening / 2).margin(1e-12));
      continue;
    }
    ++after;
    // Bond 0-1 shortens by N / a, the contacts by N / k each, bond 3-4 by N / a.
    const double N = shortening / 3;
    CHECK(s.u[3] == Approx(-N).margin(1e-10));
    CHECK(s.u[6] == Approx(-1.5 * N).margin(1e-10));
    CHECK(s.u[9] == Approx(-2 * N).margin(1e-10));
    CHECK(pins(s, 2, 1));
    CHECK(pins(s, 2, 2));
    CHECK_FALSE(pins(s, 2, 0));
    CHECK(s.contacts == 2);
    CHECK(s.negative_eigenvalues == dense_inertia(m, s));
  }
  CHECK(after >= 5);
}

TEST_CASE("ARowOfLooseGrainsPushedByOneMovesAheadOfItTouchingAtZeroForce") {
  // Grain 0 (prescribed) moves 1 along a row of four loose grains 0.105 apart (all radius 0.5, no
  // bonds). Grain k is reached when lambda = 0.105 k and from then on touches the one behind it at zero
  // force, nothing resisting: x_k = lambda + k. The contact of a zero-force rest sits at the law's
  // threshold to Newton's tolerance, on either side of it: holding from a gap of contact_hold on, it
  // neither flickers nor pins and releases the grain at every iteration (docs/model.md, "Zero modes").
  const testing::TempDir dir;
  auto sc = packing(dir, "0,0,0.5\n1.105,0,0.5\n2.21,0,0.5\n3.315,0,0.5\n4.42,0,0.5\n");
  sc.constraints.push_back(testing::constrain(SelectKind::ids, {0}, 1.0, 0.0, 0.0));
  for (const auto method : {scene::Method::riks, scene::Method::newton}) {
    INFO("method " << (method == scene::Method::riks ? "riks" : "newton"));
    sc.path.method = method;
    const auto m = assembly::build_model(sc);
    REQUIRE(m.pairs.empty());
    const auto t = traced(m, sc, 0.02);
    int iterations = 0, reached = 0;
    for (const auto& s : t.steps) {
      INFO("step " << s.step << " lambda " << s.lambda);
      iterations += s.iterations;
      CHECK(testing::check_state(m, s.u, s.lambda).relative_residual <= 1e-10);
      for (int k = 1; k <= 4; ++k) {
        CHECK(s.u[3 * k + 1] == 0.0);  // nothing moves it across the row, or turns it
        CHECK(s.u[3 * k + 2] == 0.0);
        CHECK(pins(s, k, 1));
        CHECK(pins(s, k, 2));
        if (s.lambda < 0.105 * k - 1e-9) {  // not reached: where it was, pinned
          CHECK(s.u[3 * k] == 0.0);
          CHECK(pins(s, k, 0));
        } else {  // touching the grain behind at zero force: held along the row, not pinned
          CHECK(std::abs(1.105 * k + s.u[3 * k] - (s.lambda + k)) <= 1e-8);
          CHECK_FALSE(pins(s, k, 0));
          reached += k == 4;
        }
      }
      CHECK(s.negative_eigenvalues == dense_inertia(m, s));
    }
    CHECK(reached >= 10);
    // Each step a Newton solve or two of a linear problem, not a corrector cycling through contact sets.
    CHECK(iterations <= 4 * static_cast<int>(t.steps.size()));
  }
}

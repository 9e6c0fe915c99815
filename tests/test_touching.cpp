// What an active contact is: an overlap beyond contact_round_off (r_i + r_j). Grains that touch
// exactly (gaps closed by prescribed motions, as clamped rows whose bonds broke) overlap by round-off
// of either sign; they carry no energy, no force, no stiffness and are not counted — consistently in
// the law, K_ff and `contacts` (and the law, acting on the overlap beyond round-off, stays continuous).
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <utility>
#include <vector>
import lagrain.energies;
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.testing;

using namespace lagrain;

namespace {

using Dense = std::map<std::pair<int, int>, double>;

// K_ff as (row, column) -> value over its upper triangle, explicit zeros left out.
Dense dense(const assembly::Model& m, const std::vector<double>& u, double lambda) {
  assembly::Assembler as(m);
  assembly::Evaluation ev;
  as.evaluate(u, lambda, true, ev);
  const auto& K = as.matrix();
  Dense out;
  for (int c = 0; c < K.n; ++c)
    for (int p = K.colptr[c]; p < K.colptr[c + 1]; ++p)
      if (K.values[p] != 0) out[{K.rowind[p], c}] = K.values[p];
  return out;
}

// The overlap the program forms, (r_i + r_j) - |(G_j - G_i) + (u_j - u_i)|, of two grains on a row.
double overlap_along_x(double xi, double xj, double ui, double uj) { return 1.0 - std::abs((xj - xi) + (uj - ui)); }

}  // namespace

TEST_CASE("AnOverlapWithinRoundOffOfTouchingIsNoContact") {
  const double ri = 0.4, rj = 0.6, k = 3.0, sum = ri + rj;
  for (const double delta : {0.0, 1e-16, 0.9 * energies::contact_round_off * sum, -1e-16}) {
    energies::Vec4 g;
    energies::Mat4 H;
    const auto e = energies::contact(ri, rj, k, sum - delta, 0.0, &g, &H);
    INFO("overlap " << delta);
    CHECK_FALSE(e.active());
    CHECK(e.energy == 0);
    for (double v : g) CHECK(v == 0);
    for (double v : H) CHECK(v == 0);
  }
  // Beyond it the law acts on the overlap beyond round-off: continuous where contact begins.
  for (const double delta : {1.5 * energies::contact_round_off * sum, 1e-3}) {
    energies::Vec4 g;
    const auto e = energies::contact(ri, rj, k, sum - delta, 0.0, &g, nullptr);
    const double beyond = e.overlap - energies::contact_round_off * sum;
    CHECK(e.active());
    CHECK(e.energy == Approx(0.5 * k * beyond * beyond).epsilon(1e-9));
    CHECK(g[2] == Approx(-k * beyond).epsilon(1e-9));  // pushes j away along +x
  }
}

TEST_CASE("GrainsClosedOntoExactTouchingCarryNoContact") {
  // Gates on a row: A (clamped) below C (free, bonded to A); B (unbonded, prescribed) starts `gap`
  // to the right of C and moves by -gap, so that at lambda = 1 it touches C exactly. The gates' x are
  // chosen so that the program's centre difference leaves a positive round-off overlap at lambda = 1
  // (the old `overlap > 0` counted those, and gave C the stiffness k n n^T).
  std::vector<double> xs, gaps;
  int exact = 0;
  for (int g = 0; g < 4; ++g)  // the first (gap, x) of each gate that leaves a positive round-off overlap
    for (int k = 0, found = 0; k < 200 && !found; ++k)
      for (int t = 0; t < 200 && !found; ++t) {
        const double gap = 0.1 + 0.0037 * k, x = 8.0 * g + 0.01 * t;
        if ((found = overlap_along_x(x, x + 1.0 + gap, 0.0, -gap) > 0)) xs.push_back(x), gaps.push_back(gap);
      }
  REQUIRE(xs.size() == 4);
  std::string packing = "x,y,radius\n", toml = "[grains]\nlattice = \"file\"\nfile = \"packing.csv\"\n";
  char row[512];
  for (std::size_t g = 0; g < xs.size(); ++g) {
    const double xb = xs[g] + 1.0 + gaps[g], ub = -gaps[g];
    std::snprintf(row, sizeof row, "%.17g,0,0.5\n%.17g,1,0.5\n%.17g,1,0.5\n", xs[g], xs[g], xb);
    packing += row;
    std::snprintf(row, sizeof row,
                  "[[constraint]]\nselect = \"ids\"\nids = [%zu]\nux = 0.0\nuy = 0.0\nrotation = 0.0\n"
                  "[[constraint]]\nselect = \"ids\"\nids = [%zu]\nux = %.17g\nuy = 0.0\nrotation = 0.0\n",
                  3 * g, 3 * g + 2, ub);
    toml += row;
  }
  testing::TempDir dir;
  dir.write("packing.csv", packing);
  const auto sc = scene::parse_scene(toml + "[path]\nstep = 0.1\nmax_step = 1\ntolerance = 1e-12\n", dir.path / "scene.toml");
  const auto m = assembly::build_model(sc);
  REQUIRE(m.pairs.size() == xs.size());  // A-C of each gate, nothing else
  for (const auto method : {scene::Method::riks, scene::Method::newton}) {
    scene::PathOptions o = sc.path;
    o.method = method;
    const auto t = testing::trace_all(m, o);
    INFO("method " << (method == scene::Method::riks ? "riks" : "newton"));
    INFO(t.summary.full());
    REQUIRE(t.summary.ok());
    const auto& last = t.steps.back();
    REQUIRE(last.lambda == 1.0);
    for (std::size_t g = 0; g < xs.size(); ++g) {  // C moved by round-off at most, B touches it
      const int c = static_cast<int>(3 * g + 1), b = c + 1;
      REQUIRE(std::abs(last.u[3 * c]) <= 1e-14);
      REQUIRE(std::abs(last.u[3 * c + 1]) <= 1e-14);
      const double overlap = overlap_along_x(m.grains[c].x, m.grains[b].x, last.u[3 * c], last.u[3 * b]);
      REQUIRE(std::abs(overlap) <= 1e-14);
      exact += overlap > 0;  // what `overlap > 0` counted
    }
    for (const auto& s : t.steps) {
      INFO("step " << s.step << " lambda " << s.lambda);
      REQUIRE(s.contacts == 0);
      REQUIRE(s.contact == 0);
      REQUIRE(s.negative_eigenvalues == 0);
      REQUIRE(testing::check_state(m, s.u, s.lambda).contacts == 0);
    }
    REQUIRE(assembly::active_contacts(m, last.u).empty());
    // K_ff with contact is K_ff without it, entry for entry: the touching pairs add no stiffness.
    assembly::Model off = m;
    off.contact = false;
    REQUIRE(dense(m, last.u, 1.0) == dense(off, last.u, 1.0));
  }
  REQUIRE(exact >= 2);  // the round-off of touching was exercised
}

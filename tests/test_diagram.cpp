// `lagrain diagram` on a perfect Euler column: the trivial path and both buckled halves, which
// must come out as mirror images; every written state of every branch an equilibrium whose
// inertia a dense eigen-solve confirms.
#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.output;
import lagrain.app;
import lagrain.testing;

using namespace lagrain;
namespace fs = std::filesystem;

namespace {

constexpr const char* kColumn = R"(title = "column"
[grains]
lattice = "square"
nx = 1
ny = 21
[interactions]
a = 1e5
b = 1.0
c = 1e5
[[constraint]]
select = "bottom"
ux = 0.0
uy = 0.0
rotation = 0.0
[[constraint]]
select = "top"
uy = -6.0
[path]
lambda_end = 0.2
step = 0.01
[render]
frames = false
)";

std::vector<std::vector<std::string>> rows(const fs::path& csv) {
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);
  std::vector<std::vector<std::string>> out;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::stringstream s(line);
    for (std::string c; std::getline(s, c, ',');) cells.push_back(c);
    out.push_back(cells);
  }
  return out;
}

struct Written {
  double lambda;
  int negative;
  output::State state;
};

std::vector<Written> branch(const fs::path& dir) {
  std::vector<Written> out;
  for (const auto& r : rows(dir / "path.csv"))
    out.push_back({std::stod(r[1]), std::stoi(r[9]), output::read_state(dir / "states" / (output::step_name(std::stoi(r[0])) + ".csv"))});
  return out;
}

// Every written state of every branch: an equilibrium, with the inertia it was written with (a
// dense eigen-solve; eigenvalues within round-off of zero may count either way).
void require_true_states(const assembly::Model& m, const fs::path& out, const std::vector<std::vector<std::string>>& table) {
  for (const auto& r : table)
    for (const auto& w : branch(out / r[8])) {
      std::vector<double> u(m.dofs());
      for (std::size_t g = 0; g < m.grains.size(); ++g)
        u[3 * g] = w.state.x[g] - m.grains[g].x, u[3 * g + 1] = w.state.y[g] - m.grains[g].y, u[3 * g + 2] = w.state.rotation[g];
      INFO("branch " << r[0] << " lambda " << w.lambda);
      REQUIRE(testing::check_state(m, u, w.lambda).relative_residual <= 1e-9);  // 17 digits read back
      assembly::Assembler as(m);
      assembly::Evaluation ev;
      as.evaluate(u, w.lambda, true, ev);
      const auto eig = linalg::dense_eigenvalues(as.matrix());
      const double zero = 1e-12 * std::max(std::abs(eig.front()), std::abs(eig.back()));
      REQUIRE(w.negative >= std::count_if(eig.begin(), eig.end(), [&](double e) { return e < -zero; }));
      REQUIRE(w.negative <= std::count_if(eig.begin(), eig.end(), [&](double e) { return e < zero; }));
    }
}

// The largest departure of branch b's states from the mirror images (about x = 0) of branch a's,
// step by step; their lambdas must agree.
double mirror_departure(const std::vector<Written>& a, const std::vector<Written>& b, bool reversed_ids) {
  REQUIRE(a.size() == b.size());
  double worst = 0;
  for (std::size_t k = 0; k < a.size(); ++k) {
    REQUIRE(std::abs(a[k].lambda - b[k].lambda) <= 1e-6 * std::max(a[k].lambda, 1e-12));
    REQUIRE(a[k].negative == b[k].negative);
    const std::size_t n = a[k].state.x.size();
    for (std::size_t g = 0; g < n; ++g) {
      const std::size_t h = reversed_ids ? n - 1 - g : g;
      worst = std::max({worst, std::abs(a[k].state.x[g] + b[k].state.x[h]), std::abs(a[k].state.y[g] - b[k].state.y[h]),
                        std::abs(a[k].state.rotation[g] + b[k].state.rotation[h])});
    }
  }
  return worst;
}

}  // namespace

TEST_CASE("TheEulerColumnsDiagramHasBothBuckledHalvesAsMirrorImages") {
  testing::TempDir dir;
  const auto scene = dir.write("column.toml", kColumn);
  const auto out = dir.path / "diagram";
  REQUIRE(app::diagram(scene.string(), out.string(), {.frames = false, .max_branches = 3, .quiet = true}) == 0);
  REQUIRE(fs::exists(out / "diagram.png"));
  const auto table = rows(out / "diagram.csv");
  REQUIRE(table.size() == 3);
  REQUIRE(table[0][1] == "-1");  // the primary
  REQUIRE(table[1][1] == "0");
  REQUIRE(table[2][1] == "0");
  REQUIRE(table[1][4] == "1");
  REQUIRE(table[2][4] == "-1");
  for (const auto& r : table) REQUIRE(r[7] == "reached lambda_end");

  const auto m = assembly::build_model(scene::load_scene(scene));
  const auto plus = branch(out / table[1][8]), minus = branch(out / table[2][8]);
  REQUIRE(plus.size() == minus.size());
  const std::size_t top = m.grains.size() - 1;
  REQUIRE(std::abs(plus.back().state.x[top]) > 1.0);  // buckled
  const double worst = mirror_departure(plus, minus, false);
  INFO("largest departure from the mirror image " << worst << ", final sway " << plus.back().state.x[top]);
  REQUIRE(worst <= 1e-6 * std::abs(plus.back().state.x[top]));

  require_true_states(m, out, table);
}

TEST_CASE("TheDeepArchsDiagramHasBothAsymmetricHalvesRejoiningItsSymmetricPath") {
  testing::TempDir dir;
  const fs::path scene = fs::path(LAGRAIN_SOURCE_DIR) / "gallery" / "arch-deep.toml";
  const auto out = dir.path / "diagram";
  REQUIRE(app::diagram(scene.string(), out.string(), {.frames = false, .quiet = true}) == 0);
  const auto table = rows(out / "diagram.csv");
  REQUIRE(table.size() == 3);
  REQUIRE(table[0][7] == "reached lambda_end");
  for (int b : {1, 2}) {
    REQUIRE(table[b][1] == "0");
    REQUIRE(table[b][7].starts_with("rejoined branch 0"));  // at the symmetric path's second bifurcation
    // The branch's own summary says the same, not "stopped".
    const std::string summary = testing::read(out / table[b][8] / "summary.txt");
    INFO(summary);
    REQUIRE(summary.find("\nTermination: rejoined — " + table[b][7]) != std::string::npos);
  }
  const auto m = assembly::build_model(scene::load_scene(scene));
  const auto plus = branch(out / table[1][8]), minus = branch(out / table[2][8]);
  const double worst = mirror_departure(plus, minus, true);  // grain k mirrors grain 20 - k
  INFO("largest departure from the mirror image " << worst);
  REQUIRE(worst <= 1e-6);
  double asymmetric = 0;
  for (const auto& w : plus)
    for (std::size_t g = 0; g < w.state.y.size(); ++g)
      asymmetric = std::max(asymmetric, std::abs(w.state.y[g] - w.state.y[w.state.y.size() - 1 - g]));
  REQUIRE(asymmetric > 0.1);  // the halves are not the symmetric path
  require_true_states(m, out, table);
}

TEST_CASE("DiagramRefusesBadInputWithExitStatus2AndWritesNothing") {
  testing::TempDir dir;
  const auto scene = dir.write("column.toml", kColumn);
  const auto out = dir.path / "never";
  REQUIRE(app::diagram(scene.string(), out.string(), {.frames = false, .max_branches = 0, .quiet = true}) == 2);
  REQUIRE(app::diagram((dir.path / "missing.toml").string(), out.string(), {.quiet = true}) == 2);
  std::string newton = kColumn;
  newton.replace(newton.find("[path]\n"), 7, "[path]\nmethod = \"newton\"\n");
  const auto load_control = dir.write("newton.toml", newton);
  REQUIRE(app::diagram(load_control.string(), out.string(), {.quiet = true}) == 2);
  REQUIRE(!fs::exists(out));
}

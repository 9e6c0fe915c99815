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
  double worst = 0;
  for (std::size_t k = 0; k < plus.size(); ++k) {
    REQUIRE(std::abs(plus[k].lambda - minus[k].lambda) <= 1e-6 * std::max(plus[k].lambda, 1e-12));
    REQUIRE(plus[k].negative == minus[k].negative);
    for (std::size_t g = 0; g < m.grains.size(); ++g) {
      worst = std::max({worst, std::abs(plus[k].state.x[g] + minus[k].state.x[g]),
                        std::abs(plus[k].state.y[g] - minus[k].state.y[g]),
                        std::abs(plus[k].state.rotation[g] + minus[k].state.rotation[g])});
    }
  }
  INFO("largest departure from the mirror image " << worst << ", final sway " << plus.back().state.x[top]);
  REQUIRE(worst <= 1e-6 * std::abs(plus.back().state.x[top]));

  // Every written state of every branch: an equilibrium, with the inertia it was written with.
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

// `lagrain diagram` on a perfect Euler column: the trivial path and both buckled halves, which
// must come out as mirror images; every written state of every branch an equilibrium whose
// inertia a dense eigen-solve confirms; points.csv's amplitude that tells the branches apart, and
// the chart drawn with it.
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
import lagrain.render;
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

// points.csv's amplitude per branch; its rows are those of the branches' path.csv, in order.
std::vector<std::vector<double>> amplitudes(const fs::path& out, const std::vector<std::vector<std::string>>& table) {
  std::ifstream in(out / "points.csv");
  std::string header;
  std::getline(in, header);
  REQUIRE(header == "branch,step,lambda,load_displacement,amplitude,negative_eigenvalues");
  std::vector<std::vector<double>> a(table.size());
  const auto points = rows(out / "points.csv");
  std::size_t at = 0;
  for (std::size_t b = 0; b < table.size(); ++b)
    for (const auto& r : rows(out / table[b][8] / "path.csv")) {
      REQUIRE(at < points.size());
      const auto& p = points[at++];
      REQUIRE(p.size() == 6);
      REQUIRE((p[0] == table[b][0] && p[1] == r[0] && p[2] == r[1] && p[5] == r[9]));  // branch, step, lambda, inertia
      a[b].push_back(std::stod(p[4]));
    }
  REQUIRE(at == points.size());
  return a;
}

// The amplitude tells the branches apart: 0 on the symmetric primary (to 1e-6 of its largest
// value), of opposite signs on the two halves (the "+1" half positive) wherever it is not 0.
void require_amplitudes_separate(const std::vector<std::vector<double>>& a) {
  double largest = 0, primary = 0;
  for (const auto& branch : a)
    for (double v : branch) largest = std::max(largest, std::abs(v));
  for (double v : a[0]) primary = std::max(primary, std::abs(v));
  INFO("largest |amplitude| " << largest << ", on the primary " << primary);
  REQUIRE(largest > 0);
  REQUIRE(primary <= 1e-6 * largest);
  REQUIRE(a[1].size() == a[2].size());
  int apart = 0;
  for (std::size_t k = 0; k < a[1].size(); ++k) {
    INFO("step " << k << ": " << a[1][k] << " and " << a[2][k]);
    if (std::max(std::abs(a[1][k]), std::abs(a[2][k])) <= 1e-6 * largest) continue;  // the branch point
    REQUIRE(a[1][k] > 0);
    REQUIRE(a[2][k] < 0);
    ++apart;
  }
  REQUIRE(apart >= static_cast<int>(a[1].size()) - 2);  // all but where they leave and rejoin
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
  require_amplitudes_separate(amplitudes(out, table));

  require_true_states(m, out, table);
}

TEST_CASE("TheDeepArchsDiagramHasBothAsymmetricHalvesRejoiningItsSymmetricPath") {
  testing::TempDir dir;
  const fs::path scene = fs::path(LAGRAIN_SOURCE_DIR) / "gallery" / "arch-deep.toml";
  const auto out = dir.path / "diagram";
  render::Figure figure;
  REQUIRE(app::diagram(scene.string(), out.string(), {.frames = false, .quiet = true, .figure = &figure}) == 0);
  const auto table = rows(out / "diagram.csv");
  REQUIRE(table.size() == 3);
  REQUIRE(table[0][7] == "reached lambda_end");
  require_amplitudes_separate(amplitudes(out, table));

  // The chart: lambda against the amplitude, every branch in the legend with where it starts and
  // how it ends, the legend over no data and every text inside; beside it lambda against f.u.
  REQUIRE(figure.panels.size() == 2);
  REQUIRE(figure.panels[0].xlabel.starts_with("amplitude"));
  REQUIRE(figure.panels[1].xlabel == "load displacement f.u");
  const auto layout = render::figure_layout(figure, 1280, 720);
  for (std::size_t k = 0; k < 2; ++k) {
    INFO("panel " << k);
    CHECK(testing::text_fault(layout.charts[k]) == "");
    if (!layout.charts[k].legend.empty()) CHECK(testing::legend_fault(figure.panels[k], layout.charts[k]) == "");
  }
  REQUIRE(!layout.charts[0].legend.empty());
  std::vector<std::string> legend;
  for (const auto& t : layout.charts[0].texts)
    if (t.role == render::TextRole::legend) legend.push_back(t.text);
  for (const auto& r : table) {  // its start and its end as diagram.csv has them
    const std::string start = r[1] == "-1" ? "primary" : (r[4] == "1" ? "+" : "-") + std::string(" from ") + r[1] + " at step " + r[2];
    const std::string end = r[7] == "reached lambda_end" ? r[7] : "rejoined 0 at step " + r[7].substr(r[7].rfind(' ') + 1);
    INFO("branch " << r[0] << ": " << start << ", " << end);
    REQUIRE(r[7].starts_with(r[1] == "-1" ? "reached" : "rejoined branch 0 at its step "));
    CHECK(std::find(legend.begin(), legend.end(), r[0] + ": " + start + ", " + end) != legend.end());
  }
  // The two halves visibly apart: their drawn points (their series' runs, stable or unstable)
  // lie at least a tenth of the plot's width from each other somewhere.
  auto drawn = [&](int b) {
    std::vector<render::Point> p;
    for (int part : {2 * b, 2 * b + 1})
      for (const auto& run : layout.charts[0].runs[part]) p.insert(p.end(), run.begin(), run.end());
    return p;
  };
  const auto one = drawn(1), two = drawn(2);
  double widest = 0;
  for (std::size_t k = 0; k < std::min(one.size(), two.size()); ++k) widest = std::max(widest, std::abs(one[k][0] - two[k][0]));
  CHECK(widest > 0.1 * (layout.charts[0].plot.x1 - layout.charts[0].plot.x0));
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
  for (const char* measure : {"pressure", "grain:21:x", "grain:0:z", "grain:-1:y", "grain:1x:y", "grain::x", "grain:0:x:y"})
    REQUIRE(app::diagram(scene.string(), out.string(), {.quiet = true, .measure = measure}) == 2);
  REQUIRE(!fs::exists(out));
}

TEST_CASE("DiagramWithAGrainsMeasurePlotsItAndAddsItsColumnToPoints") {
  testing::TempDir dir;
  std::string short_column = kColumn;
  short_column.replace(short_column.find("lambda_end = 0.2"), 16, "lambda_end = 0.05");
  const auto scene = dir.write("column.toml", short_column);
  const auto out = dir.path / "diagram";
  render::Figure figure;
  REQUIRE(app::diagram(scene.string(), out.string(), {.frames = false, .max_branches = 3, .quiet = true,
                                                     .measure = "grain:20:x", .figure = &figure}) == 0);
  const auto points = rows(out / "points.csv");
  REQUIRE(testing::read(out / "points.csv").starts_with("branch,step,lambda,load_displacement,amplitude,negative_eigenvalues,grain:20:x\n"));
  const auto table = rows(out / "diagram.csv");
  std::size_t at = 0;
  for (const auto& r : table)
    for (const auto& w : branch(out / r[8])) {  // the top grain's sideways displacement, as its state has it
      REQUIRE(points[at].size() == 7);
      REQUIRE(std::abs(std::stod(points[at++][6]) - w.state.x[20]) <= 1e-12);
    }
  REQUIRE(figure.panels[0].xlabel == "grain 20: displacement x");
  REQUIRE(figure.panels.size() == 2);  // prescribed motion: the reaction against lambda beside it
}

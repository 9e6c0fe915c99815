// `lagrain fit`: the exact sensitivities dR/dp against central finite differences of whole runs,
// the constants a, b, c of a heterogeneous membrane recovered from a curve the program made itself
// (to 1e-6 relative from a = b = c = 1), and with 1% noise within the reported standard errors.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.app;
import lagrain.testing;

using namespace lagrain;
namespace fs = std::filesystem;

namespace {

// A heterogeneous membrane (every constant scattered by up to 50%), its top row sheared, lifted and
// turned (3 rad) far enough that a, b and c each shape the curve: under shear alone b carries so
// little of the reaction that 1% noise leaves it undetermined (standard error 25 times b).
const std::string membrane = R"(title = "fit membrane"
[grains]
nx = 10
ny = 5
[interactions]
a = A_
b = B_
c = C_
[interactions.scatter]
fields = ["a", "b", "c"]
amplitude = 0.5
seed = 5
[[constraint]]
select = "bottom"
ux = 0.0
uy = 0.0
rotation = 0.0
[[constraint]]
select = "top"
ux = 3.0
uy = 1.0
rotation = 3.0
[path]
METHOD_
lambda_end = 1.0
step = 0.05
max_step = 1
[render]
frames = false
)";

std::string scene_text(double a, double b, double c, const std::string& method = "") {
  std::string s = membrane;
  const auto put = [&](const std::string& key, const std::string& v) { s.replace(s.find(key), key.size(), v); };
  put("A_", std::to_string(a)), put("B_", std::to_string(b)), put("C_", std::to_string(c)), put("METHOD_", method);
  return s;
}

std::vector<std::vector<std::string>> read_csv(const fs::path& file) {
  std::ifstream in(file);
  std::vector<std::vector<std::string>> rows;
  for (std::string line; std::getline(in, line);) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) cells.push_back(c);
    rows.push_back(cells);
  }
  return rows;
}

// Fitted value and standard error of each parameter, as fit.txt states them.
std::vector<std::array<double, 2>> fitted(const fs::path& dir, const std::vector<std::string>& params) {
  std::ifstream in(dir / "fit.txt");
  std::vector<std::array<double, 2>> out(params.size(), {NAN, NAN});
  for (std::string line; std::getline(in, line);) {
    std::stringstream ss(line);
    std::string name;
    double start = 0, value = 0, se = 0;
    if (ss >> name >> start >> value >> se)
      for (std::size_t j = 0; j < params.size(); ++j)
        if (name == params[j]) out[j] = {value, se};
  }
  return out;
}

}  // namespace

TEST_CASE("Fit: dR/dp equals central finite differences of whole runs", "[fit]") {
  // p: a, b, c and the scatter amplitude (each pair's constant is p_f (1 + amplitude x_f)).
  // Load control: every run steps through the same lambdas whatever the constants, so whole runs
  // at p +- h compare step by step.
  testing::TempDir dir;
  const auto file = dir.write("m.toml", scene_text(1.3, 0.07, 0.45, "method = \"newton\"\nmax_steps = 100"));
  const auto sc = scene::load_scene(file);
  const std::vector<std::string> params{"a", "b", "c", "amplitude"};
  const std::vector<double> p{1.3, 0.07, 0.45, 0.5};
  const auto base = testing::trace_all(assembly::build_model(sc), sc.path);
  REQUIRE(base.summary.ok());
  std::vector<double> lambdas;
  for (const auto& s : base.steps) lambdas.push_back(s.lambda);
  REQUIRE(lambdas.size() == 21);
  const auto curve = app::model_curve(sc, params, p, lambdas);
  REQUIRE(curve.ok);
  double rmax = 0;
  for (std::size_t i = 0; i < lambdas.size(); ++i) {
    rmax = std::max(rmax, std::abs(base.steps[i].reaction));
    CHECK(std::abs(curve.reaction[i] - base.steps[i].reaction) <= 1e-9 * std::abs(base.steps[i].reaction) + 1e-12);
  }
  for (std::size_t j = 0; j < params.size(); ++j) {
    const double h = 1e-5 * p[j];
    auto plus = p, minus = p;
    plus[j] += h, minus[j] -= h;
    const auto sp = app::with_constants(sc, params, plus), sm = app::with_constants(sc, params, minus);
    const auto rp = testing::trace_all(assembly::build_model(sp), sp.path);
    const auto rm = testing::trace_all(assembly::build_model(sm), sm.path);
    REQUIRE(rp.steps.size() == lambdas.size());
    REQUIRE(rm.steps.size() == lambdas.size());
    double worst = 0, scale = 0;
    for (std::size_t i = 0; i < lambdas.size(); ++i) {
      REQUIRE(rp.steps[i].lambda == lambdas[i]);
      REQUIRE(rm.steps[i].lambda == lambdas[i]);
      const double fd = (rp.steps[i].reaction - rm.steps[i].reaction) / (2 * h);
      worst = std::max(worst, std::abs(fd - curve.jacobian[i][j]));
      scale = std::max(scale, std::abs(curve.jacobian[i][j]));
    }
    INFO("parameter " << params[j] << ": max |dR/dp - FD| = " << worst << ", max |dR/dp| = " << scale);
    CHECK(scale > 1e-3 * rmax / p[j]);  // every constant shapes the curve
    CHECK(worst <= 1e-6 * scale);
  }
}

TEST_CASE("Fit: a, b, c of a heterogeneous membrane recovered from the program's own curve", "[fit]") {
  testing::TempDir dir;
  const double truth[] = {1.3, 0.07, 0.45};
  const auto made = dir.write("truth.toml", scene_text(truth[0], truth[1], truth[2]));
  REQUIRE(app::run(made.string(), (dir.path / "truth").string(), {.frames = false, .quiet = true}) == 0);
  const auto start = dir.write("start.toml", scene_text(1, 1, 1));
  const std::vector<std::string> params{"a", "b", "c"};

  SECTION("exact curve: recovered to 1e-6 relative") {
    const int status = app::fit({.scene_file = start.string(), .target_file = (dir.path / "truth" / "path.csv").string(),
                                 .out_dir = (dir.path / "fit").string(), .quiet = true});
    REQUIRE(status == 0);
    const auto rows = read_csv(dir.path / "fit" / "fit.csv");
    REQUIRE(rows.front() == std::vector<std::string>{"iteration", "a", "b", "c", "cost"});
    REQUIRE(rows.size() >= 3);
    REQUIRE(std::stod(rows[1][1]) == 1.0);  // the first row is the start
    for (int j = 0; j < 3; ++j) {
      INFO(params[j] << " fitted " << rows.back()[j + 1]);
      CHECK(std::abs(std::stod(rows.back()[j + 1]) - truth[j]) <= 1e-6 * truth[j]);
    }
    CHECK(fs::file_size(dir.path / "fit" / "fit.png") > 1000);
  }

  SECTION("1% noise: recovered within the reported standard errors") {
    // Six noise realisations: the standard errors must describe the scatter of the estimates,
    // about two thirds within one of them and none beyond three.
    const auto path = read_csv(dir.path / "truth" / "path.csv");
    double rmax = 0;
    for (std::size_t i = 1; i < path.size(); ++i) rmax = std::max(rmax, std::abs(std::stod(path[i][6])));
    std::mt19937_64 rng(2026);
    std::normal_distribution<double> noise(0.0, 0.01 * rmax);
    int within = 0, count = 0;
    for (int realisation = 0; realisation < 6; ++realisation) {
      std::string csv = "lambda,reaction\n";
      for (std::size_t i = 2; i < path.size(); ++i)  // from step 1 on: lambda = 0 carries no information
        csv += path[i][1] + "," + std::to_string(std::stod(path[i][6]) + noise(rng)) + "\n";
      const auto target = dir.write("noisy.csv", csv);
      const auto out = dir.path / ("noisy-" + std::to_string(realisation));
      REQUIRE(app::fit({.scene_file = start.string(), .target_file = target.string(), .out_dir = out.string(),
                        .quiet = true}) == 0);
      const auto values = fitted(out, params);
      for (int j = 0; j < 3; ++j) {
        const double z = (values[j][0] - truth[j]) / values[j][1];
        INFO("realisation " << realisation << ": " << params[j] << " fitted " << values[j][0] << " +- " << values[j][1]
                            << " (truth " << truth[j] << ", " << z << " standard errors off)");
        CHECK(values[j][1] > 0);
        CHECK(values[j][1] < 0.2 * truth[j]);  // the curve identifies it
        CHECK(std::abs(z) <= 3);
        within += std::abs(z) <= 1, ++count;
      }
    }
    INFO(within << " of " << count << " estimates within one standard error");
    CHECK(within >= count / 2);
  }
}

TEST_CASE("Fit: bad input is one line and exit 2", "[fit]") {
  testing::TempDir dir;
  const auto scene = dir.write("s.toml", scene_text(1, 1, 1));
  const auto good = dir.write("t.csv", "lambda,reaction\n0.5,1\n1,2\n0.7,1.5\n");
  const auto bad = dir.write("bad.csv", "lambda,reaction\n0.5,1\n1,x\n");
  const auto out = (dir.path / "out").string();
  CHECK(app::fit({.scene_file = scene.string(), .target_file = bad.string(), .out_dir = out, .quiet = true}) == 2);
  CHECK(app::fit({.scene_file = scene.string(), .target_file = (dir.path / "none.csv").string(), .out_dir = out,
                  .quiet = true}) == 2);
  CHECK(app::fit({.scene_file = scene.string(), .target_file = good.string(), .params = {"a", "d"}, .out_dir = out,
                  .quiet = true}) == 2);
  CHECK(app::fit({.scene_file = scene.string(), .target_file = good.string(), .params = {"a", "a"}, .out_dir = out,
                  .quiet = true}) == 2);
  CHECK_FALSE(fs::exists(out));
}

// A run folder read back as a user's script would: the model from model/*.csv, every state from
// states/, each re-evaluated from the pair law alone (no assembler, no solver) against path.csv.
#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>
import lagrain.energies;
import lagrain.linalg;
import lagrain.app;
import lagrain.io;
import lagrain.testing;

namespace fs = std::filesystem;
using namespace lagrain;

namespace {

using Table = std::vector<std::map<std::string, std::string>>;

// Rows by column name, through the one CSV reader (which checks every row's cell count).
Table read_csv(const fs::path& file) {
  const io::Csv csv = io::read_csv(file);
  Table t;
  for (const auto& cells : csv.rows) {
    std::map<std::string, std::string> row;
    for (std::size_t c = 0; c < cells.size(); ++c) row[csv.header[c]] = cells[c];
    t.push_back(std::move(row));
  }
  return t;
}

double num(const std::map<std::string, std::string>& row, const std::string& key) {
  const std::string& s = row.at(key);
  const double v = std::stod(s);
  char again[64];
  std::snprintf(again, sizeof again, "%.17g", v);
  REQUIRE(s == again);  // written with 17 significant digits
  return v;
}

fs::path write_scene(const std::string& name, const std::string& text) {
  const fs::path dir = testing::scratch("run-folder");
  fs::create_directories(dir);
  const fs::path file = dir / (name + ".toml");
  std::ofstream(file) << text;
  return file;
}

}  // namespace

TEST_CASE("RunFolderStatesAreEquilibriaOfTheModelItDescribes") {
  const auto scene = write_scene("run-folder", R"(
[grains]
lattice = "hexagonal"
nx = 6
ny = 5
[interactions]
a = 2.0
b = 0.05
c = 0.7
[interactions.scatter]
fields = ["a", "b", "c"]
amplitude = 0.4
seed = 3
)" + lagrain::testing::clamped_bottom + R"([[constraint]]
select = "top"
ux = 2.0
uy = -0.5
[[load]]
select = "ids"
ids = [14]
fx = 0.3
moment = 0.1
[path]
step = 0.1
tolerance = 1e-11
[render]
frames = false
)");
  const fs::path out = scene.parent_path() / "run-folder-out";
  fs::remove_all(out);
  REQUIRE(app::run(scene.string(), out.string(), {.frames = false}) == 0);

  // 1. The model, as written.
  const auto grains = read_csv(out / "model" / "grains.csv");
  const auto pairs = read_csv(out / "model" / "pairs.csv");
  const auto constraints = read_csv(out / "model" / "constraints.csv");
  const auto loads = read_csv(out / "model" / "loads.csv");
  const int n = static_cast<int>(grains.size());
  REQUIRE(n == 30);
  std::vector<double> X(n), Y(n), R(n);
  for (int k = 0; k < n; ++k) {
    REQUIRE(std::stoi(grains[k].at("grain")) == k);
    X[k] = num(grains[k], "x");
    Y[k] = num(grains[k], "y");
    R[k] = num(grains[k], "radius");
  }
  const auto index = [](const std::string& c) { return c == "x" ? 0 : c == "y" ? 1 : 2; };
  std::vector<int> prescribed(3 * n, 0);
  std::vector<double> ubar(3 * n, 0.0), load(3 * n, 0.0);
  for (const auto& c : constraints) {
    const int d = 3 * std::stoi(c.at("grain")) + index(c.at("component"));
    prescribed[d] = 1;
    ubar[d] = num(c, "value");
  }
  for (const auto& l : loads) load[3 * std::stoi(l.at("grain")) + index(l.at("component"))] += num(l, "value");
  REQUIRE(loads.size() == 2);
  double rsum = 0, kmax = 0;
  for (double r : R) rsum += r;
  const double rmean = rsum / n;
  for (const auto& p : pairs)
    kmax = std::max({kmax, num(p, "a"), num(p, "c"), num(p, "b") / (rmean * rmean)});
  const int free_components = 3 * n - static_cast<int>(constraints.size());
  const double tiny = 1e-3 * kmax * rmean * std::sqrt(free_components);  // README, "Convergence"

  // 2. Every state against its path.csv row.
  const auto path = read_csv(out / "path.csv");
  REQUIRE(path.size() > 5);
  REQUIRE(num(path.back(), "lambda") == 1.0);
  for (const auto& row : path) {
    const int step = std::stoi(row.at("step"));
    const double lambda = num(row, "lambda");
    char name[32];
    std::snprintf(name, sizeof name, "step-%05d.csv", step);
    const auto state = read_csv(out / "states" / name);
    REQUIRE(static_cast<int>(state.size()) == n);
    std::vector<double> x(n), y(n), a(n);
    for (int k = 0; k < n; ++k) {
      x[k] = num(state[k], "x");
      y[k] = num(state[k], "y");
      a[k] = num(state[k], "rotation");
    }
    // Prescribed components are exactly lambda * ubar.
    for (int d = 0; d < 3 * n; ++d)
      if (prescribed[d]) {
        const double u = d % 3 == 0 ? x[d / 3] - X[d / 3] : d % 3 == 1 ? y[d / 3] - Y[d / 3] : a[d / 3];
        REQUIRE(u == Approx(lambda * ubar[d]).margin(1e-14));
      }
    // Forces, energies and the free-free Hessian from the pair law, pair by pair.
    std::vector<double> force(3 * n, 0.0);
    std::vector<std::vector<double>> K(3 * n, std::vector<double>(3 * n, 0.0));
    double es = 0, eb = 0, eg = 0;
    for (const auto& p : pairs) {
      const int i = std::stoi(p.at("i")), j = std::stoi(p.at("j"));
      const double d0 = std::hypot(X[j] - X[i], Y[j] - Y[i]);
      const energies::PairGeometry g{R[i], R[j], (X[j] - X[i]) / d0, (Y[j] - Y[i]) / d0, d0 - R[i] - R[j]};
      const energies::PairConstants kc{num(p, "a"), num(p, "b"), num(p, "c")};
      energies::Vec6 gr;
      energies::Mat6 H;
      const auto e = energies::evaluate(g, kc, {x[j] - x[i], y[j] - y[i], a[i], a[j]}, &gr, &H);
      es += e.stretch;
      eb += e.bend;
      eg += e.slide;
      const int dof[6] = {3 * i, 3 * i + 1, 3 * i + 2, 3 * j, 3 * j + 1, 3 * j + 2};
      for (int r = 0; r < 6; ++r) {
        force[dof[r]] += gr[r];
        for (int c = 0; c < 6; ++c) K[dof[r]][dof[c]] += H[r * 6 + c];
      }
    }
    double rr = 0, ss = 0, ff = 0, reaction = 0;
    for (int d = 0; d < 3 * n; ++d) {
      if (prescribed[d]) {
        ss += force[d] * force[d];
        reaction += force[d] * ubar[d];
      } else {
        const double r = force[d] - lambda * load[d];
        rr += r * r;
        ff += load[d] * load[d];
      }
    }
    const double ref = std::max({std::sqrt(ss), std::abs(lambda) * std::sqrt(ff), tiny});
    INFO("step " << step);
    REQUIRE(std::sqrt(rr) <= 1e-11 * ref);
    // Both sides are round-off below ~1e-13: compare them at that resolution.
    REQUIRE(num(row, "residual") == Approx(std::sqrt(rr) / ref).epsilon(1e-3).margin(1e-13));
    REQUIRE(num(row, "stretch") == Approx(es).epsilon(1e-10).margin(1e-300));
    REQUIRE(num(row, "bend") == Approx(eb).epsilon(1e-10).margin(1e-300));
    REQUIRE(num(row, "slide") == Approx(eg).epsilon(1e-10).margin(1e-300));
    REQUIRE(num(row, "energy") == Approx(es + eb + eg).epsilon(1e-10).margin(1e-300));
    REQUIRE(num(row, "reaction") == Approx(reaction).epsilon(1e-10).margin(1e-300));
    // Inertia of K_ff by a dense eigen-solve.
    linalg::SymmetricMatrix Kff;
    std::vector<int> free;
    for (int d = 0; d < 3 * n; ++d)
      if (!prescribed[d]) free.push_back(d);
    Kff.n = static_cast<int>(free.size());
    Kff.colptr.push_back(0);
    for (int c = 0; c < Kff.n; ++c) {
      for (int r = 0; r <= c; ++r) {
        Kff.rowind.push_back(r);
        Kff.values.push_back(K[free[r]][free[c]]);
      }
      Kff.colptr.push_back(static_cast<int>(Kff.rowind.size()));
    }
    const auto eig = linalg::dense_eigenvalues(Kff);
    const int negative = static_cast<int>(std::count_if(eig.begin(), eig.end(), [](double e) { return e < 0; }));
    REQUIRE(std::stoi(row.at("negative_eigenvalues")) == negative);
  }
  REQUIRE(fs::exists(out / "summary.txt"));
  REQUIRE(fs::exists(out / "scene.toml"));
  for (const auto& e : fs::recursive_directory_iterator(out)) REQUIRE(e.path().extension() != ".tmp");
}

// A run folder read back as a user's script would: the model from model/*.csv, every state from
// states/, each re-evaluated from the pair law alone (no assembler, no solver) against path.csv.
#include <catch2/catch.hpp>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <numeric>
#include <set>
#include <sstream>
#include <string>
#include <vector>
import lagrain.energies;
import lagrain.linalg;
import lagrain.app;
import lagrain.io;
import lagrain.output;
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
  const double v = std::strtod(s.c_str(), nullptr);  // stod throws on subnormals, which a state may hold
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

// Re-reads the run folder `out` and re-evaluates every state from the pair law and the contact law
// alone: pairs not yet failed (model/broken.csv) plus every two grains no such pair joins that overlap
// (all pairs of grains tried, not the program's cell grid), with contact stiffness k. Checks
// equilibrium, energies, reaction, the contact columns, that no such two grains come closer than
// 0.8 (r_i + r_j), and the inertia by a dense eigen-solve at every `inertia_every`-th state and the last.
// With `unpinned` (no failure), also the residual column and a tolerance of 1e-11.
// With friction (mu > 0, k_t its tangential stiffness): each written force's normal part is the law's,
// its tangential part within Coulomb's bound (some at it, some below), the path's contact
// energy holds the tangential springs' too, `dissipated` never falls; the dense inertia is not checked
// (K_ff's friction terms are the increment's, which the folder does not hold).
void recheck(const fs::path& out, double k, int inertia_every, bool unpinned = false, double mu = 0, double kt = 0) {
  int at_bound = 0, frictional = 0;
  double dissipated = 0;
  // 1. The model, as written.
  const auto grains = read_csv(out / "model" / "grains.csv");
  const auto pairs = read_csv(out / "model" / "pairs.csv");
  const auto constraints = read_csv(out / "model" / "constraints.csv");
  const auto loads = read_csv(out / "model" / "loads.csv");
  const auto broken = read_csv(out / "model" / "broken.csv");
  const int n = static_cast<int>(grains.size());
  std::vector<double> X(n), Y(n), R(n);
  for (int g = 0; g < n; ++g) {
    REQUIRE(std::stoi(grains[g].at("grain")) == g);
    X[g] = num(grains[g], "x");
    Y[g] = num(grains[g], "y");
    R[g] = num(grains[g], "radius");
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
  std::vector<int> gone(pairs.size(), INT32_MAX);  // the first step without each pair
  for (const auto& b : broken) gone[std::stoi(b.at("pair"))] = std::stoi(b.at("step"));
  double rsum = 0, kmax = 0;
  for (double r : R) rsum += r;
  const double rmean = rsum / n;
  for (const auto& p : pairs)
    kmax = std::max({kmax, num(p, "a"), num(p, "c"), num(p, "b") / (rmean * rmean)});
  const int free_components = 3 * n - static_cast<int>(constraints.size());
  const double tiny = 1e-3 * kmax * rmean * std::sqrt(free_components);  // docs/model.md, "Convergence"

  // 2. Every state against its path.csv row.
  const auto path = read_csv(out / "path.csv");
  REQUIRE(path.size() > 5);
  for (std::size_t row_index = 0; row_index < path.size(); ++row_index) {
    const auto& row = path[row_index];
    const int step = std::stoi(row.at("step"));
    const double lambda = num(row, "lambda");
    char name[32];
    std::snprintf(name, sizeof name, "step-%05d.csv", step);
    const auto state = read_csv(out / "states" / name);
    REQUIRE(static_cast<int>(state.size()) == n);
    std::vector<double> x(n), y(n), a(n);
    for (int g = 0; g < n; ++g) {
      x[g] = num(state[g], "x");
      y[g] = num(state[g], "y");
      a[g] = num(state[g], "rotation");
    }
    // Prescribed components are exactly lambda * ubar (pinned ones are not in constraints.csv).
    for (int d = 0; d < 3 * n; ++d)
      if (prescribed[d]) {
        const double u = d % 3 == 0 ? x[d / 3] - X[d / 3] : d % 3 == 1 ? y[d / 3] - Y[d / 3] : a[d / 3];
        REQUIRE(u == Approx(lambda * ubar[d]).margin(1e-14));
      }
    // Forces, energies and the free-free Hessian from the pair law, pair by pair, then contacts.
    std::vector<double> force(3 * n, 0.0);
    // The dense Hessian only where the inertia is checked (10^4 unknowns: 0.8 GB a state).
    const bool inertia = mu == 0 && (row_index % inertia_every == 0 || row_index + 1 == path.size());
    if (mu > 0) {
      REQUIRE(num(row, "dissipated") >= dissipated);
      dissipated = num(row, "dissipated");
    }
    std::vector<std::vector<double>> K(inertia ? 3 * n : 0, std::vector<double>(inertia ? 3 * n : 0, 0.0));
    std::vector<std::vector<char>> joined(n, std::vector<char>(n, 0));
    double es = 0, eb = 0, eg = 0, ec = 0;
    int contacts = 0, grazing = 0;  // grazing: overlaps within the states' round-off of the threshold
    for (std::size_t q = 0; q < pairs.size(); ++q) {
      if (gone[q] <= step) continue;
      const auto& p = pairs[q];
      const int i = std::stoi(p.at("i")), j = std::stoi(p.at("j"));
      joined[i][j] = 1;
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
        for (int c = 0; c < 6 && inertia; ++c) K[dof[r]][dof[c]] += H[r * 6 + c];
      }
    }
    // Pieces of the pairs not yet failed; a loose one has no prescribed component (these scenes clamp whole
    // grains): its contacts hold from a gap of energies::contact_hold on, with stiffness k n n^T and no force.
    std::vector<int> piece(n);
    std::iota(piece.begin(), piece.end(), 0);
    const auto root = [&](int g) { while (piece[g] != g) g = piece[g] = piece[piece[g]]; return g; };
    for (std::size_t q = 0; q < pairs.size(); ++q)
      if (gone[q] > step) piece[root(std::stoi(pairs[q].at("i")))] = root(std::stoi(pairs[q].at("j")));
    std::vector<char> held_piece(n, 0);
    for (int d = 0; d < 3 * n; ++d)
      if (prescribed[d]) held_piece[root(d / 3)] = 1;
    std::vector<double> written = force;  // the pair forces plus the contact forces of contacts-NNNNN.csv
    std::map<std::pair<int, int>, std::array<double, 2>> found;  // (i, j) -> the contact's gradient on g_j
    double closest = INFINITY;
    for (int i = 0; i < n; ++i)
      for (int j = i + 1; j < n; ++j) {
        if (joined[i][j]) continue;
        closest = std::min(closest, std::hypot(x[j] - x[i], y[j] - y[i]) / (R[i] + R[j]));
        energies::Vec4 gr;
        energies::Mat4 H;
        const auto e = energies::contact(R[i], R[j], k, x[j] - x[i], y[j] - y[i], &gr, &H);
        grazing += std::abs(e.overlap - energies::contact_round_off * (R[i] + R[j])) <= 1e-13 * (R[i] + R[j]);
        if (!e.active()) {
          if (inertia && e.holding && !(held_piece[root(i)] && held_piece[root(j)])) {
            const double L = std::hypot(x[j] - x[i], y[j] - y[i]);
            const double nv[4] = {-(x[j] - x[i]) / L, -(y[j] - y[i]) / L, (x[j] - x[i]) / L, (y[j] - y[i]) / L};
            const int dof[4] = {3 * i, 3 * i + 1, 3 * j, 3 * j + 1};
            for (int r = 0; r < 4; ++r)
              for (int c = 0; c < 4; ++c) K[dof[r]][dof[c]] += k * nv[r] * nv[c];
          }
          continue;
        }
        ++contacts;
        ec += e.energy;
        found[{i, j}] = {gr[2], gr[3]};  // minus the force i exerts on j
        const int dof[4] = {3 * i, 3 * i + 1, 3 * j, 3 * j + 1};
        for (int r = 0; r < 4; ++r) {
          force[dof[r]] += gr[r];
          for (int c = 0; c < 4 && inertia; ++c) K[dof[r]][dof[c]] += H[r * 4 + c];
        }
      }
    // states/contacts-NNNNN.csv: the same contacts; each force k (overlap - round-off) along the line
    // of centres from i to j, at a point on it inside the overlap; the state an equilibrium of the
    // pair forces plus these forces and their moments about the centres.
    std::snprintf(name, sizeof name, "contacts-%05d.csv", step);
    const auto written_contacts = read_csv(out / "states" / name);
    REQUIRE(std::abs(static_cast<int>(written_contacts.size()) - contacts) <= grazing);
    for (const auto& c : written_contacts) {
      const int i = std::stoi(c.at("i")), j = std::stoi(c.at("j"));
      REQUIRE(i < j);
      REQUIRE_FALSE(joined[i][j]);
      const double px = num(c, "x"), py = num(c, "y"), fx = num(c, "fx"), fy = num(c, "fy");
      const double dx = x[j] - x[i], dy = y[j] - y[i], d = std::hypot(dx, dy);
      const double along = ((px - x[i]) * dx + (py - y[i]) * dy) / d, across = ((px - x[i]) * dy - (py - y[i]) * dx) / d;
      REQUIRE(std::abs(across) <= 1e-12 * (R[i] + R[j]));
      REQUIRE(along >= d - R[j] - 1e-12 * (R[i] + R[j]));  // inside the overlap: past j's surface,
      REQUIRE(along <= R[i] + 1e-12 * (R[i] + R[j]));      // short of i's
      if (const auto it = found.find({i, j}); it != found.end() && mu > 0) {
        const double fn = std::hypot(it->second[0], it->second[1]), ft = (fy * dx - fx * dy) / d;
        REQUIRE(std::abs((fx * dx + fy * dy) / d - fn) <= 1e-8 * fn + 1e-13 * k * (R[i] + R[j]));
        REQUIRE(std::abs(ft) <= mu * fn * (1 + 1e-6) + 1e-13 * k * (R[i] + R[j]));
        at_bound += std::abs(ft) >= mu * fn * (1 - 1e-9), ++frictional;
        ec += 0.5 * ft * ft / kt;
      } else if (it != found.end()) {
        const double size = std::hypot(it->second[0], it->second[1]);
        REQUIRE(std::hypot(fx + it->second[0], fy + it->second[1]) <= 1e-8 * size + 1e-13 * k * (R[i] + R[j]));
      } else {
        REQUIRE(grazing > 0);  // one the check counts just below round-off of touching
      }
      // The force on j is (fx, fy) at (px, py): minus that in the gradient, and its moment about j.
      written[3 * j] -= fx, written[3 * j + 1] -= fy, written[3 * i] += fx, written[3 * i + 1] += fy;
      written[3 * j + 2] -= (px - x[j]) * fy - (py - y[j]) * fx;
      written[3 * i + 2] += (px - x[i]) * fy - (py - y[i]) * fx;
    }
    // Once a band cuts a membrane through, its pieces move rigidly: energies of ~1e-28 are the
    // round-off of the written positions, for which 17 digits are no more than that.
    const double energy_floor = unpinned ? 1e-300 : 1e-20;
    double rr = 0, ss = 0, ff = 0, reaction = 0;
    for (int d = 0; d < 3 * n; ++d) {
      if (prescribed[d]) {  // with friction, the reactions of the written (frictional) forces
        const double sd = mu > 0 ? written[d] : force[d];
        ss += sd * sd;
        reaction += sd * ubar[d];
      } else {
        const double r = force[d] - lambda * load[d];
        rr += r * r;
        ff += load[d] * load[d];
      }
    }
    const double ref = std::max({std::sqrt(ss), std::abs(lambda) * std::sqrt(ff), tiny});
    INFO("step " << step);
    // Components pinned after failures hold free rigid modes of pieces: they carry no force at an
    // equilibrium, so the residual over the scene's own free components is an equilibrium's too.
    int worst = 0;  // the free component farthest from equilibrium, for the message
    for (int d = 0; d < 3 * n; ++d)
      if (!prescribed[d] && std::abs(force[d] - lambda * load[d]) > std::abs(force[worst] - lambda * load[worst])) worst = d;
    INFO("largest residual: grain " << worst / 3 << " component " << worst % 3 << ": " << force[worst] - lambda * load[worst]);
    if (mu == 0) REQUIRE(std::sqrt(rr) <= (unpinned ? 1e-11 : 1e-9) * ref);
    double rw = 0;
    for (int d = 0; d < 3 * n; ++d)
      if (!prescribed[d]) rw += (written[d] - lambda * load[d]) * (written[d] - lambda * load[d]);
    REQUIRE(std::sqrt(rw) <= (unpinned ? 1e-11 : 1e-9) * ref);
    // Both sides are round-off below ~1e-13: compare them at that resolution.
    if (unpinned && mu == 0) REQUIRE(num(row, "residual") == Approx(std::sqrt(rr) / ref).epsilon(1e-3).margin(1e-13));
    REQUIRE(closest >= 0.8);
    // The program forms centre differences from the reference ones (less round-off): only contacts
    // at the threshold of round-off itself may count differently (none do, as a rule).
    REQUIRE(std::abs(std::stoi(row.at("contacts")) - contacts) <= grazing);
    REQUIRE(num(row, "contact") == Approx(ec).epsilon(1e-8).margin(1e-20));
    REQUIRE(num(row, "stretch") == Approx(es).epsilon(1e-10).margin(energy_floor));
    REQUIRE(num(row, "bend") == Approx(eb).epsilon(1e-10).margin(energy_floor));
    REQUIRE(num(row, "slide") == Approx(eg).epsilon(1e-10).margin(energy_floor));
    REQUIRE(num(row, "energy") == Approx(es + eb + eg + ec).epsilon(1e-10).margin(energy_floor));
    REQUIRE(num(row, "reaction") == Approx(reaction).epsilon(1e-9).margin((unpinned ? 1e-12 : 1e-9) * ref));
    if (!inertia) continue;
    // Inertia of K_ff by a dense eigen-solve, over the components free in the scene and not pinned as
    // zero modes in this state (states/pinned-NNNNN.csv; the residual above covers them too).
    std::vector<char> pinned(3 * n, 0);
    char pins[32];
    std::snprintf(pins, sizeof pins, "pinned-%05d.csv", step);
    if (fs::exists(out / "states" / pins))
      for (const auto& p : read_csv(out / "states" / pins)) pinned[3 * std::stoi(p.at("grain")) + index(p.at("component"))] = 1;
    std::vector<int> free;
    for (int d = 0; d < 3 * n; ++d)
      if (!prescribed[d] && !pinned[d]) free.push_back(d);
    linalg::SymmetricMatrix Kff;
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
    // Eigenvalues within round-off of zero (a mode a contact holds to 1e-9 of its stiffness) count either way.
    const double zero = 1e-12 * std::max(std::abs(eig.front()), std::abs(eig.back()));
    const int below = static_cast<int>(std::count_if(eig.begin(), eig.end(), [&](double e) { return e < -zero; }));
    const int upto = static_cast<int>(std::count_if(eig.begin(), eig.end(), [&](double e) { return e < zero; }));
    INFO("smallest eigenvalues " << eig[0] << ", " << eig[1] << "; largest " << eig.back());
    REQUIRE(std::stoi(row.at("negative_eigenvalues")) >= below);
    REQUIRE(std::stoi(row.at("negative_eigenvalues")) <= upto);
  }
  if (mu > 0) {
    REQUIRE(at_bound > 0);
    REQUIRE(at_bound < frictional);
  }
  REQUIRE(fs::exists(out / "summary.txt"));
  REQUIRE(fs::exists(out / "scene.toml"));
  for (const auto& e : fs::recursive_directory_iterator(out)) REQUIRE(e.path().extension() != ".tmp");
}

// The books on the smooth stretches, of 10 or more steps without failures and without steps reached by
// descent or a snap (descents.csv: the prescribed grains move at once, the rest follows by a damped
// descent whose losses no reaction accounts for): the work of the prescribed motion (the reaction's
// trapezoid over lambda) is the stored energy's change plus the dissipated work's, to 1%.
// Returns how many stretches were checked.
int balanced_stretches(const fs::path& out) {
  const auto path = read_csv(out / "path.csv");
  std::set<int> failing;  // the steps that end a stretch
  for (const auto& b : read_csv(out / "model" / "broken.csv")) failing.insert(std::stoi(b.at("step")));
  for (const auto& d : read_csv(out / "descents.csv")) failing.insert(std::stoi(d.at("step")));
  int stretches = 0;
  for (std::size_t r = 1, from = 0; r < path.size(); ++r) {
    const bool cut = failing.count(std::stoi(path[r].at("step"))) > 0 || r + 1 == path.size();
    if (!cut) continue;
    const std::size_t to = failing.count(std::stoi(path[r].at("step"))) ? r - 1 : r;
    if (to >= from + 10) {
      double work = 0;
      for (std::size_t q = from + 1; q <= to; ++q)
        work += 0.5 * (num(path[q], "reaction") + num(path[q - 1], "reaction")) * (num(path[q], "lambda") - num(path[q - 1], "lambda"));
      const double books = num(path[to], "energy") - num(path[from], "energy") + num(path[to], "dissipated") -
                           num(path[from], "dissipated");
      INFO("steps " << from << " to " << to);
      CHECK(books == Approx(work).epsilon(0.01));
      ++stretches;
    }
    from = r;
  }
  return stretches;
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
  REQUIRE(read_csv(out / "model" / "loads.csv").size() == 2);
  REQUIRE(num(read_csv(out / "path.csv").back(), "lambda") == 1.0);
  recheck(out, 2.0, 1, true);  // contact stiffness: [interactions] a
}

TEST_CASE("AShearedHexagonalMembraneWithFailureStaysAnEquilibriumOfIntactPairsAndContacts") {
  const auto scene = write_scene("hex-failure", R"(
[grains]
lattice = "hexagonal"
nx = 12
ny = 8
[interactions.scatter]
fields = ["a", "b", "c"]
amplitude = 0.5
seed = 5
[failure]
slide = 0.04
stretch = 0.05
[failure.scatter]
fields = ["slide", "stretch"]
amplitude = 0.5
seed = 7
[[constraint]]
select = "bottom"
ux = 0.0
uy = 0.0
rotation = 0.0
[[constraint]]
select = "top"
ux = 3.0
uy = 0.0
rotation = 0.0
[path]
step = 0.01
max_step = 2
max_steps = 3000
)");
  const fs::path out = scene.parent_path() / "hex-failure-out";
  fs::remove_all(out);
  REQUIRE(app::run(scene.string(), out.string(), {.frames = false}) == 0);
  const auto path = read_csv(out / "path.csv");
  REQUIRE(num(path.back(), "lambda") == 1.0);
  REQUIRE(read_csv(out / "model" / "broken.csv").size() >= 20);
  int touching = 0;
  for (const auto& row : path) touching = std::max(touching, std::stoi(row.at("contacts")));
  REQUIRE(touching >= 3);  // the band is a contact network, not a gap
  recheck(out, 1.0, 1);
}

TEST_CASE("AJammedHexagonalBandSnapsToEquilibriaOfIntactPairsAndContacts") {
  // The band's grains jam (overlaps up to 0.18 (r_i + r_j)) and the pieces snap past a fold of a
  // failure's ramp (descent to the next stable state).
  const auto scene = write_scene("hex-jam", testing::jammed_band);
  const fs::path out = scene.parent_path() / "hex-jam-out";
  fs::remove_all(out);
  REQUIRE(app::run(scene.string(), out.string(), {.frames = false, .quiet = true}) == 0);
  REQUIRE(num(read_csv(out / "path.csv").back(), "lambda") == 1.0);
  recheck(out, 1.0, 25);  // 792 free unknowns: the dense inertia at every 25th state and the last
}

TEST_CASE("AFrictionalJammedBandStaysAnEquilibriumOfIntactPairsAndItsWrittenCoulombForces") {
  // The jammed band with friction = 0.5: every state an equilibrium of the intact pairs plus the forces
  // and moments of contacts-NNNNN.csv, each within Coulomb's bound and some at it; a larger residual
  // reaction than without friction.
  const auto scene = write_scene("hex-jam-mu", testing::jammed_band + "[contact]\nfriction = 0.5\n");
  const auto plain = write_scene("hex-jam-mu0", testing::jammed_band);
  const fs::path out = scene.parent_path() / "hex-jam-mu-out", out0 = scene.parent_path() / "hex-jam-mu0-out";
  fs::remove_all(out), fs::remove_all(out0);
  REQUIRE(app::run(scene.string(), out.string(), {.frames = false, .quiet = true}) == 0);
  REQUIRE(app::run(plain.string(), out0.string(), {.frames = false, .quiet = true}) == 0);
  const auto path = read_csv(out / "path.csv"), path0 = read_csv(out0 / "path.csv");
  REQUIRE(num(path.back(), "lambda") == 1.0);
  CHECK(num(path.back(), "reaction") > 2 * num(path0.back(), "reaction"));
  CHECK(num(path.back(), "dissipated") > 0);
  CHECK(num(path0.back(), "dissipated") == 0);
  CHECK(balanced_stretches(out) >= 2);
  recheck(out, 1.0, 1, false, 0.5, 1.0);
}

TEST_CASE("TheGalleryShearBandStaysAnEquilibriumOfIntactPairsAndContacts") {
  const fs::path out = testing::scratch("run-folder") / "shear-band-out";
  fs::remove_all(out);
  REQUIRE(app::run(LAGRAIN_SOURCE_DIR "/gallery/shear-band.toml", out.string(), {.frames = false, .quiet = true}) == 0);
  REQUIRE(num(read_csv(out / "path.csv").back(), "lambda") == 1.0);
  recheck(out, 1.0, 20);  // 1 350 free unknowns: the dense inertia at every 20th state and the last
}


TEST_CASE("TheGalleryFrictionalJammedPackingReachesTheEndAsAnEquilibriumOfItsCoulombForces") {
  // gallery/shear-jammed-friction.toml: a generated jammed packing sheared through failure with
  // friction = 0.5. Past failures' folds and kinks of stick and slip the damped descent finds each
  // state (each of its steps an increment of the law); every state an equilibrium of the intact pairs
  // plus the written Coulomb forces and their moments, within the bound and some at it; a residual
  // reaction above the same packing's without friction. Not its energy books: on 7 of its 23
  // stretches between failures and descents they miss by 1.5-13% (docs/model.md, Friction, "What
  // holds"); the frictional band above checks them.
  const std::string text = testing::read(LAGRAIN_SOURCE_DIR "/gallery/shear-jammed-friction.toml");
  const std::size_t at = text.find("\n[contact]\nfriction = 0.5\n");
  REQUIRE(at != std::string::npos);
  const auto plain = write_scene("jammed-mu0", text.substr(0, at + 1));
  const fs::path out = testing::scratch("run-folder") / "jammed-mu-out", out0 = plain.parent_path() / "jammed-mu0-out";
  fs::remove_all(out), fs::remove_all(out0);
  REQUIRE(app::run(LAGRAIN_SOURCE_DIR "/gallery/shear-jammed-friction.toml", out.string(), {.frames = false, .quiet = true}) == 0);
  REQUIRE(app::run(plain.string(), out0.string(), {.frames = false, .quiet = true}) == 0);
  const auto path = read_csv(out / "path.csv"), path0 = read_csv(out0 / "path.csv");
  REQUIRE(num(path.back(), "lambda") == 1.0);
  REQUIRE(num(path0.back(), "dissipated") == 0);
  REQUIRE(read_csv(out / "model" / "broken.csv").size() >= 40);
  REQUIRE(read_csv(out / "descents.csv").size() >= 1);  // the descent is what this checks
  CHECK(num(path.back(), "reaction") > 2 * num(path0.back(), "reaction"));
  recheck(out, 1.0, 1, false, 0.5, 1.0);
}

TEST_CASE("TheGalleryJammedPackingShearedThroughFailureStaysAnEquilibriumOfIntactPairsAndContacts") {
  // A generated jammed packing with its rattlers kept (pinned until contacts hold them) and grains
  // debonded by failure: every state an equilibrium of all its free components, pinned ones included,
  // and its inertia that of K_ff without the state's pins (states/pinned-NNNNN.csv).
  const fs::path out = testing::scratch("run-folder") / "shear-jammed-out";
  fs::remove_all(out);
  REQUIRE(app::run(LAGRAIN_SOURCE_DIR "/gallery/shear-jammed.toml", out.string(), {.frames = false, .quiet = true}) == 0);
  REQUIRE(num(read_csv(out / "path.csv").back(), "lambda") == 1.0);
  REQUIRE(read_csv(out / "model" / "broken.csv").size() >= 50);
  int pinned_states = 0;
  for (const auto& e : fs::directory_iterator(out / "states")) pinned_states += e.path().filename().string().rfind("pinned-", 0) == 0;
  REQUIRE(pinned_states == static_cast<int>(read_csv(out / "path.csv").size()));  // rattlers: every state pins some
  recheck(out, 1.0, 40);  // 900 unknowns: the dense inertia at every 40th state and the last
}

TEST_CASE("EveryNumberIsWrittenIn17SignificantDigitsAndReadsBackToTheSameDouble") {
  // output::number against printf's %.17g (the contract's form) and strtod: random bit patterns
  // (every exponent, subnormals), values of a path's size, and the special ones.
  std::vector<double> values = {0.0, -0.0, 1.0, 0.1, -2.5e-7, 5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
                                1e16, 1e17, 123456789012345678.0, 1e-5, 1e-4, HUGE_VAL, -HUGE_VAL};
  std::uint64_t state = 0x9e3779b97f4a7c15ull;
  for (int i = 0; i < 200000; ++i) {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    double v = 0;
    std::memcpy(&v, &state, sizeof v);
    values.push_back(i % 2 ? v : std::ldexp(static_cast<double>(state >> 11), -50) - 4096.0);
  }
  int mismatches = 0, inexact = 0;
  for (const double v : values) {
    if (std::isnan(v)) continue;
    char expected[64];
    std::snprintf(expected, sizeof expected, "%.17g", v);
    const std::string written = output::number(v);
    mismatches += written != expected;
    const double back = std::strtod(written.c_str(), nullptr);
    inexact += std::memcmp(&back, &v, sizeof v) != 0;
  }
  CHECK(mismatches == 0);
  CHECK(inexact == 0);
  CHECK(output::number(std::nan("")) == "nan");
}

namespace {

// The gallery's jammed band with other keys in [grains] (count, seeds) and its failure keys.
std::string jammed_scene(int count, int seed) {
  std::ifstream in(LAGRAIN_SOURCE_DIR "/gallery/shear-jammed.toml");
  std::stringstream all;
  all << in.rdbuf();
  std::string s = all.str();
  const auto replace = [&](const std::string& from, const std::string& to) {
    for (std::size_t at = s.find(from); at != std::string::npos; at = s.find(from, at + to.size())) s.replace(at, from.size(), to);
  };
  replace("count = 300", "count = " + std::to_string(count));
  replace("seed = 3", "seed = " + std::to_string(seed));
  return s;
}

// Ballistic deposition (Vold's loose packings): discs of radii uniform in [0.35, 0.65] dropped one by
// one at a random x over a floor of width w, falling straight down until they touch the floor or a
// disc already there (no rolling), cut at 3/4 of the 90th percentile height; `rattle` of them are
// shrunk by 10% (loose: no bond). A fixed LCG: the same file on any machine.
std::string deposition(int dropped, double w, double rattle, std::uint64_t seed, double& height) {
  const auto uniform = [&](double lo, double hi) {
    seed = seed * 6364136223846793005ull + 1442695040888963407ull;
    return lo + (hi - lo) * static_cast<double>(seed >> 11) * 0x1.0p-53;
  };
  std::vector<std::array<double, 3>> discs;
  for (int k = 0; k < dropped; ++k) {
    const double r = uniform(0.35, 0.65), x = uniform(r, w - r);
    double y = r;
    for (const auto& d : discs)
      if (std::abs(x - d[0]) < r + d[2]) y = std::max(y, d[1] + std::sqrt((r + d[2]) * (r + d[2]) - (x - d[0]) * (x - d[0])));
    discs.push_back({x, y, r});
  }
  std::vector<double> ys;
  for (const auto& d : discs) ys.push_back(d[1]);
  std::sort(ys.begin(), ys.end());
  const double cut = 0.75 * ys[static_cast<std::size_t>(0.9 * ys.size())];
  std::ostringstream csv;
  csv << "x,y,radius\n";
  csv.precision(17);
  height = 0;
  for (const auto& d : discs) {
    if (d[1] > cut) continue;
    height = std::max(height, d[1]);
    csv << d[0] << ',' << d[1] << ',' << (uniform(0, 1) < rattle ? 0.9 : 1.0) * d[2] << '\n';
  }
  return csv.str();
}

}  // namespace

TEST_CASE("AJammedPackingOfAnotherSeedSnapsThroughFailureToTheEndAndStaysAnEquilibrium") {
  // 200 grains, seed 2: a state that loses stability as its bonds fail snaps (unstable = "snap", the
  // default with [failure]) instead of unloading along the unstable branch (issue 28).
  const auto scene = write_scene("jammed-200-2", jammed_scene(200, 2));
  const fs::path out = scene.parent_path() / "jammed-200-2-out";
  fs::remove_all(out);
  REQUIRE(app::run(scene.string(), out.string(), {.frames = false, .quiet = true}) == 0);
  const auto path = read_csv(out / "path.csv");
  REQUIRE(num(path.back(), "lambda") == 1.0);
  // Unstable states are left at once: each is followed by its snap at the same lambda, stable.
  for (std::size_t k = 0; k + 1 < path.size(); ++k)
    if (std::stoi(path[k].at("negative_eigenvalues")) > 0) {
      REQUIRE(num(path[k + 1], "lambda") == num(path[k], "lambda"));
      REQUIRE(std::stoi(path[k + 1].at("negative_eigenvalues")) == 0);
    }
  REQUIRE(read_csv(out / "model" / "broken.csv").size() >= 30);
  recheck(out, 1.0, 40);
}

TEST_CASE("ABallisticDepositionWithRattlersShearedThroughFailureReachesTheEndAndStaysAnEquilibrium") {
  // A loose packing (about two contacts per grain), bonded where touching, some grains shrunk loose,
  // bottom row clamped and top row moved 3 diameters: every state an equilibrium of intact pairs and
  // contacts with its inertia, no two unbonded grains closer than 0.8 (r_i + r_j) (issue 28).
  double height = 0;
  const fs::path dir = testing::scratch("run-folder");
  fs::create_directories(dir);
  std::ofstream(dir / "deposit.csv") << deposition(200, 30.0, 0.03, 7, height);
  std::string text = jammed_scene(300, 3);
  text = text.substr(text.find("[interactions]"));
  const auto put = [&](const std::string& from, const std::string& to) { text.replace(text.find(from), from.size(), to); };
  put("select = \"bottom\"", "select = \"box\"\nbox = [-1.0, -1.0, 31.0, 0.7]");
  char top[96];
  std::snprintf(top, sizeof top, "select = \"box\"\nbox = [-1.0, %.17g, 31.0, %.17g]", height - 1.2, height + 1.0);
  put("select = \"top\"", top);
  const auto scene = write_scene("deposit", "[grains]\nlattice = \"file\"\nfile = \"deposit.csv\"\n\n" + text);
  const fs::path out = scene.parent_path() / "deposit-out";
  fs::remove_all(out);
  REQUIRE(app::run(scene.string(), out.string(), {.frames = false, .quiet = true}) == 0);
  const auto path = read_csv(out / "path.csv");
  REQUIRE(num(path.back(), "lambda") == 1.0);
  REQUIRE(read_csv(out / "model" / "broken.csv").size() >= 3);  // trees of bonds rooted on the floor: few cross-links to fail
  recheck(out, 1.0, 20);
}

TEST_CASE("RunFoldersNamedInLAGRAIN_RECHECKAreEquilibriaOfTheModelTheyDescribe", "[.recheck]") {
  // Not part of the suite: `LAGRAIN_RECHECK=DIR1:DIR2 build/lagrain_tests "[.recheck]"` applies the
  // re-check above (contact stiffness 1, dense inertia at every 25th state and the last) to run folders
  // of one's own, such as those `tools/survey-packings` writes (docs/model.md, Snaps).
  // LAGRAIN_RECHECK_FRICTION=mu re-checks them as frictional runs (tangential stiffness 1, the
  // default's), with their energy books on stretches without failures.
  const char* dirs = std::getenv("LAGRAIN_RECHECK");
  REQUIRE(dirs != nullptr);
  const char* friction = std::getenv("LAGRAIN_RECHECK_FRICTION");
  const double mu = friction ? std::stod(friction) : 0.0;
  std::stringstream list(dirs);
  for (std::string d; std::getline(list, d, ':');) {
    INFO("run folder " << d);
    recheck(d, 1.0, 25, false, mu, mu > 0 ? 1.0 : 0.0);
    if (mu > 0) CHECK(balanced_stretches(d) >= 1);
  }
}

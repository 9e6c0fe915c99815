// lagrain.testing — scenes built in code and an equilibrium check that does not use the solver.
module;
#include <algorithm>
#include <unistd.h>
#include <sys/wait.h>
#include <cstdlib>
#include <map>
#include <sstream>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <functional>
#include <optional>
#include <string>
#include <vector>
export module lagrain.testing;
import lagrain.scene;
import lagrain.energies;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.continuation;
import lagrain.render;

export namespace lagrain::testing {

// x = A^-1 b by Gaussian elimination with partial pivoting.
inline std::vector<double> dense_solve(std::vector<std::vector<double>> A, std::vector<double> b) {
  const std::size_t n = b.size();
  for (std::size_t k = 0; k < n; ++k) {
    std::size_t p = k;
    for (std::size_t i = k + 1; i < n; ++i)
      if (std::abs(A[i][k]) > std::abs(A[p][k])) p = i;
    std::swap(A[k], A[p]), std::swap(b[k], b[p]);
    for (std::size_t i = k + 1; i < n; ++i) {
      const double f = A[i][k] / A[k][k];
      for (std::size_t j = k; j < n; ++j) A[i][j] -= f * A[k][j];
      b[i] -= f * b[k];
    }
  }
  std::vector<double> x(n);
  for (std::size_t k = n; k-- > 0;) {
    double s = b[k];
    for (std::size_t j = k + 1; j < n; ++j) s -= A[k][j] * x[j];
    x[k] = s / A[k][k];
  }
  return x;
}

// A scene with a rectangular lattice and no constraints yet.
inline scene::Scene lattice(int nx, int ny, scene::Lattice kind = scene::Lattice::square, double radius = 0.5) {
  scene::Scene s;
  s.file = "in-code.toml";
  s.grains.lattice = kind;
  s.grains.nx = nx;
  s.grains.ny = ny;
  s.grains.radius = radius;
  s.render.frames = false;
  return s;
}

inline scene::Constraint constrain(scene::SelectKind kind, std::vector<long> ids, std::optional<double> ux,
                                   std::optional<double> uy, std::optional<double> rotation) {
  scene::Constraint c;
  c.select.kind = kind;
  c.select.ids = std::move(ids);
  c.ux = ux;
  c.uy = uy;
  c.rotation = rotation;
  return c;
}

// The scenes' most common constraint, as TOML: the bottom row clamped (a fixture shared, not retyped).
inline const std::string clamped_bottom = "[[constraint]]\nselect = \"bottom\"\nux = 0.0\nuy = 0.0\nrotation = 0.0\n";

// A 24 x 12 hexagonal membrane, heterogeneous, sheared under a prescribed top height with small even
// steps: slide failures form a band whose grains jam into contacts, and near lambda = 0.72 a failure's
// stiffness ramp meets a fold (descent). Long enough to be caught mid-path (test_resume) and a
// re-check of contact and failure together (test_run_folder).
inline const std::string jammed_band = R"(
[grains]
lattice = "hexagonal"
nx = 24
ny = 12
[interactions.scatter]
fields = ["a", "b", "c"]
amplitude = 0.5
seed = 3
[failure]
slide = 0.06
[failure.scatter]
fields = ["slide"]
amplitude = 0.4
seed = 5
)" + clamped_bottom + R"([[constraint]]
select = "top"
ux = 2.0
uy = 0.0
rotation = 0.0
[path]
step = 0.004
max_step = 1
max_steps = 2000
[render]
frames = false
)";

// What is wrong with a chart's legend, "" if nothing: a plotted point inside the legend box, or a
// segment of a line series through it (sampled every half pixel along the segment: an independent
// check of the layout's own clipping), or a legend entry outside the box.
inline std::string legend_fault(const render::Chart& chart, const render::ChartLayout& l) {
  if (l.legend.empty()) return "no legend";
  auto in_legend = [&](render::Point p) {
    return p[0] >= l.legend.x0 && p[0] <= l.legend.x1 && p[1] >= l.legend.y0 && p[1] <= l.legend.y1;
  };
  for (std::size_t s = 0; s < l.runs.size(); ++s)
    for (const render::Polyline& run : l.runs[s])
      for (std::size_t i = 0; i < run.size(); ++i) {
        const std::string where = "series " + std::to_string(s) + " point " + std::to_string(i);
        if (in_legend(run[i])) return where + " is inside the legend";
        if (!chart.series[s].lines || i == 0) continue;
        const double length = std::hypot(run[i][0] - run[i - 1][0], run[i][1] - run[i - 1][1]);
        for (double t = 0; t <= 1; t += 0.5 / std::max(1.0, length))
          if (in_legend({run[i - 1][0] + t * (run[i][0] - run[i - 1][0]), run[i - 1][1] + t * (run[i][1] - run[i - 1][1])}))
            return "the segment to " + where + " crosses the legend";
      }
  for (const render::TextBox& t : l.texts)
    if (t.role == render::TextRole::legend && !(t.box.x0 >= l.legend.x0 && t.box.x1 <= l.legend.x1))
      return "legend entry '" + t.text + "' sticks out of the legend";
  return "";
}

// What is wrong with a chart's texts, "" if nothing: one outside the image (or the plot or the
// legend outside it), or two that are not legend entries overlapping.
inline std::string text_fault(const render::ChartLayout& l) {
  auto inside = [&](const render::Rect& r) { return r.x0 >= 0 && r.y0 >= 0 && r.x1 <= l.width && r.y1 <= l.height; };
  auto overlap = [](const render::Rect& a, const render::Rect& b) { return a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1; };
  if (!inside(l.plot)) return "the plot is not inside the image";
  if (!l.legend.empty() && !inside(l.legend)) return "the legend is not inside the image";
  for (std::size_t i = 0; i < l.texts.size(); ++i) {
    if (!inside(l.texts[i].box)) return "'" + l.texts[i].text + "' is not inside the image";
    if (l.texts[i].role == render::TextRole::legend) continue;
    for (std::size_t j = i + 1; j < l.texts.size(); ++j)
      if (l.texts[j].role != render::TextRole::legend && overlap(l.texts[i].box, l.texts[j].box))
        return "'" + l.texts[i].text + "' overlaps '" + l.texts[j].text + "'";
  }
  return "";
}

// A scratch folder of this test process: concurrent test processes (ctest -j, two checkouts on one
// machine) never share one.
inline std::filesystem::path scratch(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() / ("lagrain-tests-" + std::to_string(getpid())) / name;
  std::filesystem::create_directories(dir);
  return dir;
}

// A fresh folder of its own (process id and a random number), removed with its content at scope
// exit; io/ inside takes the binary's stdout and stderr (run_binary).
struct TempDir {
  std::filesystem::path path = scratch("tmp") / std::to_string(std::random_device{}());
  TempDir() { std::filesystem::create_directories(path / "io"); }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  // Writes a file (creating its folder) and returns its path.
  std::filesystem::path write(const std::string& name, const std::string& text) const {
    std::filesystem::create_directories((path / name).parent_path());
    std::ofstream(path / name, std::ios::binary) << text;
    return path / name;
  }
};

// The whole file, or "" when it cannot be read.
inline std::string read(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

struct Run {
  int status = -1;  // exit status, or 128 + signal
  std::string out, err;
};

// Runs `lagrain ARGS` in `dir` with stdout and stderr caught in dir/io/; `env` prefixes the command.
inline Run run_binary(const TempDir& dir, const std::string& args, const std::string& env = "") {
  const std::string command = "cd '" + dir.path.string() + "' && " + env + " '" LAGRAIN_BINARY "' " + args +
                              " >io/stdout.txt 2>io/stderr.txt </dev/null";
  const int raw = std::system(command.c_str());
  Run r;
  r.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : WIFSIGNALED(raw) ? 128 + WTERMSIG(raw) : -1;
  r.out = read(dir.path / "io" / "stdout.txt");
  r.err = read(dir.path / "io" / "stderr.txt");
  return r;
}

// Everything under a folder: each entry's kind, modification time and content.
inline std::map<std::string, std::string> snapshot(const std::filesystem::path& root) {
  std::map<std::string, std::string> entries;
  for (const auto& e : std::filesystem::recursive_directory_iterator(root)) {
    const std::string name = std::filesystem::relative(e.path(), root).string();
    const auto mtime = e.last_write_time().time_since_epoch().count();
    entries[name] = e.is_directory() ? "dir " + std::to_string(mtime) : "file " + std::to_string(mtime) + " " + read(e.path());
  }
  return entries;
}

// Uniform stretch: left column held, right column pulled by delta along x.
inline scene::Scene stretch_block(int nx, int ny, double delta) {
  auto sc = lattice(nx, ny);
  sc.constraints.push_back(constrain(scene::SelectKind::left, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(constrain(scene::SelectKind::right, {}, delta, 0.0, 0.0));
  return sc;
}

// Simple shear: bottom row clamped, top row moved by shift along x (its rotation held).
inline scene::Scene shear_block(int nx, int ny, double shift) {
  auto sc = lattice(nx, ny);
  sc.constraints.push_back(constrain(scene::SelectKind::bottom, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(constrain(scene::SelectKind::top, {}, shift, 0.0, 0.0));
  return sc;
}

// A traced path with every step kept.
struct Traced {
  continuation::Summary summary;
  std::vector<continuation::Step> steps;
};

inline Traced trace_all(const assembly::Model& m, const scene::PathOptions& o) {
  Traced t;
  t.summary = continuation::trace(m, o, [&](const continuation::Step& s) {
    t.steps.push_back(s);
    return true;
  });
  return t;
}

struct Check {
  double relative_residual = 0;            // |r_f| / max(|s_p|, |lambda f|, tiny), recomputed
  double energy = 0, stretch = 0, bend = 0, slide = 0, contact = 0, reaction = 0;
  int contacts = 0;                        // active contacts (overlap beyond round-off)
  double max_force = 0;                    // largest |dE/du| over all unknowns, free or not
};

// Re-evaluates a state (all 3n unknowns) from the pair law alone: forces summed pair by pair,
// loads subtracted, the residual on free components, reactions on prescribed ones.
// Pairs with active[p] == 0 (failed) are left out; an empty mask means all. With model.contact, every
// two grains no active pair joins push apart by k (r_i + r_j - |d| - e) along d where they overlap by
// more than e = energies::contact_round_off (r_i + r_j) (all pairs of grains tried: independent of
// the assembler's cell grid).
inline Check check_state(const assembly::Model& m, const std::vector<double>& u, double lambda,
                         const std::vector<char>& active = {}) {
  std::vector<double> force(m.dofs(), 0.0);
  Check c;
  for (std::size_t p = 0; p < m.pairs.size(); ++p) {
    if (!active.empty() && !active[p]) continue;
    const auto& pr = m.pairs[p];
    const energies::PairState st = assembly::pair_state(m, p, u);
    energies::Vec6 g;
    const auto e = energies::evaluate(m.geometry[p], m.constants[p], st, &g, nullptr);
    c.stretch += e.stretch;
    c.bend += e.bend;
    c.slide += e.slide;
    for (int a = 0; a < 3; ++a) {
      force[3 * pr.i + a] += g[a];
      force[3 * pr.j + a] += g[3 + a];
    }
  }
  if (m.contact) {
    std::vector<std::vector<int>> joined(m.grains.size());
    for (std::size_t p = 0; p < m.pairs.size(); ++p)
      if (active.empty() || active[p]) joined[m.pairs[p].i].push_back(m.pairs[p].j);
    for (std::size_t i = 0; i < m.grains.size(); ++i)
      for (std::size_t j = i + 1; j < m.grains.size(); ++j) {
        if (std::find(joined[i].begin(), joined[i].end(), static_cast<int>(j)) != joined[i].end()) continue;
        const double dx = (m.grains[j].x - m.grains[i].x) + (u[3 * j] - u[3 * i]);
        const double dy = (m.grains[j].y - m.grains[i].y) + (u[3 * j + 1] - u[3 * i + 1]);
        const double sum = m.grains[i].radius + m.grains[j].radius, L = std::hypot(dx, dy);
        const double beyond = sum - L - energies::contact_round_off * sum;  // the overlap beyond round-off
        if (!(beyond > 0)) continue;
        ++c.contacts;
        c.contact += 0.5 * m.contact_stiffness * beyond * beyond;
        const double f = m.contact_stiffness * beyond / L;  // dE/du: the overlap grows as i moves along +d
        force[3 * i] += f * dx, force[3 * i + 1] += f * dy;
        force[3 * j] -= f * dx, force[3 * j + 1] -= f * dy;
      }
  }
  c.energy = c.stretch + c.bend + c.slide + c.contact;
  double rr = 0, ss = 0, ff = 0;
  for (int d = 0; d < m.dofs(); ++d) {
    c.max_force = std::max(c.max_force, std::abs(force[d]));
    if (m.free_index[d] >= 0) {
      const double r = force[d] - lambda * m.load[d];
      rr += r * r;
      ff += m.load[d] * m.load[d];
    }
  }
  for (std::size_t q = 0; q < m.prescribed_dofs.size(); ++q) {
    const double s = force[m.prescribed_dofs[q]];
    ss += s * s;
    c.reaction += s * m.ubar[q];
  }
  const double ref = std::max({std::sqrt(ss), std::abs(lambda) * std::sqrt(ff), m.force_scale});
  c.relative_residual = std::sqrt(rr) / ref;
  return c;
}

// Grains of radius 1/2 touching along a circular arc of radius rc (chord 1), clamped at both ends,
// crown grain n/2 at the top; `tee` adds a T of two cantilever chains of m grains above the crown
// (a soft spring in bending), whose tips are then the driven grains.
inline scene::Scene arch(int n, double rc, int tee = 0) {
  const double phi = 2 * std::asin(0.5 / rc), half = 0.5 * (n - 1) * phi;
  const double rise = rc * (1 - std::cos(half));
  const auto dir = testing::scratch("arch");
  const auto file = dir / ("arch-" + std::to_string(n) + "-" + std::to_string(tee) + ".csv");
  std::ofstream out(file);
  out << "x,y,radius\n";
  char row[128];
  for (int k = 0; k < n; ++k) {
    std::snprintf(row, sizeof row, "%.17g,%.17g,0.5\n", rc * std::sin(-half + k * phi), rc * std::cos(-half + k * phi) - rc * std::cos(half));
    out << row;
  }
  if (tee > 0) {
    std::snprintf(row, sizeof row, "0,%.17g,0.5\n", rise + 1);
    out << row;
    for (int side : {1, -1})
      for (int k = 1; k <= tee; ++k) {
        std::snprintf(row, sizeof row, "%d,%.17g,0.5\n", side * k, rise + 1);
        out << row;
      }
  }
  out.close();
  scene::Scene sc = testing::lattice(1, 1);
  sc.grains.lattice = scene::Lattice::file;
  sc.grains.file = file;
  sc.interactions = {100.0, 1.0, 100.0, {}};
  sc.constraints.push_back(testing::constrain(scene::SelectKind::ids, {0, n - 1}, 0.0, 0.0, 0.0));
  return sc;
}

// The first written step that is not an equilibrium under the convergence test or whose inertia
// is not the one a dense eigen-solve gives; empty if there is none. Eigenvalues within round-off
// of zero (at a located critical point) may count either way.
inline std::string first_false_step(const assembly::Model& m, const std::vector<continuation::Step>& steps,
                                    double tolerance) {
  for (const auto& s : steps) {
    const double rr = check_state(m, s.u, s.lambda).relative_residual;
    if (!(rr <= tolerance))
      return "step " + std::to_string(s.step) + ": relative residual " + std::to_string(rr);
    assembly::Assembler as(m);
    assembly::Evaluation ev;
    as.evaluate(s.u, s.lambda, true, ev);
    const auto eig = linalg::dense_eigenvalues(as.matrix());
    const double zero = 1e-12 * std::max(std::abs(eig.front()), std::abs(eig.back()));
    const long below = std::count_if(eig.begin(), eig.end(), [&](double e) { return e < -zero; });
    const long upto = std::count_if(eig.begin(), eig.end(), [&](double e) { return e < zero; });
    if (s.negative_eigenvalues < below || s.negative_eigenvalues > upto)
      return "step " + std::to_string(s.step) + ": " + std::to_string(s.negative_eigenvalues) +
             " negative eigenvalues reported, the dense eigen-solve gives " + std::to_string(below);
  }
  return "";
}

// A grain-by-grain mirror image check: how far the state of a chain laid out symmetrically about
// x = 0 (grain k mirrors grain n-1-k) is from its mirror image (largest coordinate difference).
inline double asymmetry(const assembly::Model& m, const std::vector<double>& u) {
  const std::size_t n = m.grains.size();
  double worst = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const std::size_t j = n - 1 - k;
    worst = std::max(worst, std::abs((m.grains[k].x + u[3 * k]) + (m.grains[j].x + u[3 * j])));
    worst = std::max(worst, std::abs(u[3 * k + 1] - u[3 * j + 1]));
    worst = std::max(worst, std::abs(u[3 * k + 2] + u[3 * j + 2]));
  }
  return worst;
}

}  // namespace lagrain::testing


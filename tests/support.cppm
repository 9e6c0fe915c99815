// lagrain.testing — scenes built in code and an equilibrium check that does not use the solver.
module;
#include <algorithm>
#include <unistd.h>
#include <sys/wait.h>
#include <cstdlib>
#include <map>
#include <sstream>
#include <cmath>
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
import lagrain.continuation;

export namespace lagrain::testing {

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
  int contacts = 0;                        // active contacts (overlap > 0)
  double max_force = 0;                    // largest |dE/du| over all unknowns, free or not
};

// Re-evaluates a state (all 3n unknowns) from the pair law alone: forces summed pair by pair,
// loads subtracted, the residual on free components, reactions on prescribed ones.
// Pairs with active[p] == 0 (failed) are left out; an empty mask means all. With model.contact, every
// two grains no active pair joins push apart by k (r_i + r_j - |d|) along d where they overlap
// (all pairs of grains tried: independent of the assembler's cell grid).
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
        const double L = std::hypot(dx, dy), overlap = m.grains[i].radius + m.grains[j].radius - L;
        if (!(overlap > 0)) continue;
        ++c.contacts;
        c.contact += 0.5 * m.contact_stiffness * overlap * overlap;
        const double f = m.contact_stiffness * overlap / L;  // dE/du: the overlap grows as i moves along +d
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

}  // namespace lagrain::testing

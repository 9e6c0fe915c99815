// lagrain.assembly: what makes a model unsolvable before any matrix exists — a loose grain, a
// cluster of interacting grains free to move rigidly (K_ff singular), a factor larger than memory.
module;
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.assembly;

namespace lagrain::assembly {

namespace {

constexpr std::size_t listed = 5;  // ids named in a message

// "3, 17, 20" or "3, 17, 20, 21, 40 and 12 more": the first ids of `count`.
std::string id_list(const std::vector<int>& first, std::size_t count) {
  std::string s = fmt::format("{}", fmt::join(first, ", "));
  if (count > first.size()) s += fmt::format(" and {} more", count - first.size());
  return s;
}

// Memory of one solve, in bytes, from the counts of the model. nnz(L) ~ c n_f log2 n_f for a 2D
// packing; c measured on the square shear: 3.96 at 29 400 free unknowns and 4.06 at 297 672 (METIS,
// `lagrain bench --sizes 100 316`), 4.71 at 118 800 (AMD, a run of a 200 x 200 block).
double solve_bytes(const Model& m) {
  constexpr double c = 4.7;
  const double nf = std::max(m.free(), 2);
  const double grains = static_cast<double>(m.grains.size()), pairs = static_cast<double>(m.pairs.size());
  const double factor = c * nf * std::log2(nf);
  // Supernodal LL^T values (8 B) plus, once K_ff turns indefinite, a simplicial LDL^T (value + row, 12 B).
  const double factors = 20 * factor;
  // K_ff upper triangle (value + row): at most a 3x3 block per grain and a full 3x3 per pair.
  const double stiffness = 12 * (6 * grains + 9 * pairs);
  // Per pair: geometry, constants, Hessian slots, energies, colouring and its line of pairs.csv.
  const double per_pair = 300 * pairs;
  // Per unknown: the points, step copies, forces and solver vectors of continuation (~16 doubles);
  // per grain: its state line and grains.csv line as text.
  const double per_unknown = 16 * 8 * 3 * grains + 200 * grains;
  return factors + stiffness + per_pair + per_unknown;
}

double physical_memory() {
  const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGE_SIZE);
  return pages > 0 && page > 0 ? static_cast<double>(pages) * static_cast<double>(page) : 0.0;
}

void check_memory(const Model& m, const std::filesystem::path& scene_file) {
  constexpr double share = 0.8, gib = 1024.0 * 1024.0 * 1024.0;
  const double need = solve_bytes(m), have = physical_memory();
  if (have > 0 && need > share * have)
    throw scene::SceneError(fmt::format(
        "{}: {} grains ({} free unknowns) need about {:.1f} GiB to solve, more than {} x the {:.1f} GiB of this "
        "machine: reduce grains.nx/grains.ny (or the packing file)",
        scene_file.string(), m.grains.size(), m.free(), need / gib, share, have / gib));
}

// How the prescribed components of one cluster fail to hold it, in words (whether they do is
// rigid_support's to say). A rigid motion (tx, ty, theta) moves grain k's
// x by tx - theta (Y_k - Yc), y by ty + theta (X_k - Xc), rotation by theta; the cluster is held iff
// only zero keeps every prescribed component, i.e. their rows have rank 3. Solving that system:
// tx is free iff no x is prescribed, ty iff no y is; theta is forced to 0 by a prescribed rotation,
// by prescribed x on grains of different Y, or by prescribed y on grains of different X; otherwise
// the cluster turns about (common X of the y-prescribed grains, common Y of the x-prescribed ones).
struct Hold {
  int size = 0;
  bool unheld = false;             // rigid_support pins something of it
  std::vector<int> first;          // its lowest ids, up to `listed`
  bool rotation = false;           // some rotation prescribed
  int xs = 0, ys = 0;              // grains with x, with y prescribed
  double x_ymin = INFINITY, x_ymax = -INFINITY;  // Y range of the x-prescribed grains
  double y_xmin = INFINITY, y_xmax = -INFINITY;  // X range of the y-prescribed grains
  double xmin = INFINITY, xmax = -INFINITY, ymin = INFINITY, ymax = -INFINITY;  // extent

  // The rank test's tolerance: a lever arm below 1e-9 of the cluster's size does not hold a turn.
  bool turns(double radius) const {
    const double tol = 1e-9 * (std::max(xmax - xmin, ymax - ymin) + radius);
    return !rotation && !(xs > 0 && x_ymax - x_ymin > tol) && !(ys > 0 && y_xmax - y_xmin > tol);
  }
  std::string free_modes(double radius) const {
    std::vector<std::string> modes;
    if (xs == 0) modes.push_back("translate along x");
    if (ys == 0) modes.push_back("translate along y");
    if (turns(radius))
      modes.push_back(xs > 0 && ys > 0 ? fmt::format("turn about ({}, {})", y_xmin, x_ymin) : "turn");
    if (modes.empty()) return "move rigidly";  // the two tolerances disagree at the very edge
    std::string text = modes.front();
    for (std::size_t k = 1; k < modes.size(); ++k) text += (k + 1 < modes.size() ? ", " : " and ") + modes[k];
    return text;
  }
};

// Pieces (grains joined by pairs) no component of which is prescribed, and whether a load acts on each.
struct Pieces {
  std::vector<int> of;            // per grain: its piece (the smallest id in it)
  std::vector<char> prescribed;   // per piece root: some component prescribed
  std::vector<char> loaded;       // per piece root: some load on it
};
Pieces pieces(const Model& m) {
  const int n = static_cast<int>(m.grains.size());
  Pieces p;
  p.of = rigid_support(m, std::vector<char>(m.pairs.size(), 1)).cluster;
  p.prescribed.assign(n, 0), p.loaded.assign(n, 0);
  for (int d = 0; d < m.dofs(); ++d) {
    if (m.free_index[d] < 0) p.prescribed[p.of[d / 3]] = 1;
    if (m.load[d] != 0) p.loaded[p.of[d / 3]] = 1;
  }
  return p;
}

void check_loose(const Model& m, const std::vector<int>& degree, const std::filesystem::path& scene_file) {
  std::vector<int> first;
  std::size_t count = 0;
  std::array<bool, 3> free_seen{};
  const Pieces p = m.loose == scene::Loose::refuse ? Pieces{} : pieces(m);
  for (int k = 0; k < static_cast<int>(m.grains.size()); ++k) {
    if (degree[k] > 0) continue;
    // Kept loose grains are pinned until a contact holds them (docs/model.md, Zero modes): unless a load
    // drives them, which nothing would balance.
    if (m.loose != scene::Loose::refuse && !p.loaded[k]) continue;
    bool loose = false;
    for (int d = 0; d < 3; ++d)
      if (m.free_index[3 * k + d] >= 0) loose = free_seen[d] = true;
    if (!loose) continue;
    if (first.size() < listed) first.push_back(k);
    ++count;
  }
  if (count == 0) return;
  std::vector<std::string> free;
  for (int d = 0; d < 3; ++d)
    if (free_seen[d]) free.push_back(component_name(d));
  if (m.loose != scene::Loose::refuse)
    throw scene::SceneError(fmt::format(
        "{}: {} {} {} no interaction and {} a load that nothing balances before {} touches another grain: give {} "
        "a neighbour or prescribe ux, uy and rotation",
        scene_file.string(), count == 1 ? "grain" : "grains", id_list(first, count), count == 1 ? "has" : "have",
        count == 1 ? "carries" : "carry", count == 1 ? "it" : "each", count == 1 ? "it" : "each"));
  throw scene::SceneError(fmt::format(
      "{}: {} {} {} no interaction and {} x, y, rotation are not all prescribed (free: {}): {} loose; give {} a "
      "neighbour or prescribe ux, uy and rotation",
      scene_file.string(), count == 1 ? "grain" : "grains", id_list(first, count), count == 1 ? "has" : "have",
      count == 1 ? "its" : "their", fmt::join(free, ", "), count == 1 ? "it is" : "they are",
      count == 1 ? "it" : "each"));
}

void check_clusters(const Model& m, const std::vector<int>& degree, const std::filesystem::path& scene_file) {
  const int n = static_cast<int>(m.grains.size());
  const Support support = rigid_support(m, std::vector<char>(m.pairs.size(), 1));
  std::vector<char> pinned(n, 0);
  for (int d : support.pins) pinned[support.cluster[d / 3]] = 1;
  // Kept loose pieces (nothing prescribed, no load) are pinned until contacts hold them (docs/model.md, Zero modes).
  if (m.loose != scene::Loose::refuse) {
    const Pieces p = pieces(m);
    for (int r = 0; r < n; ++r)
      if (support.cluster[r] == r && !p.prescribed[r] && !p.loaded[r]) pinned[r] = 0;
  }
  std::vector<int> size(n, 0);
  for (int k = 0; k < n; ++k) ++size[support.cluster[k]];

  // One Hold per cluster root, filled in one pass over the grains in id order.
  std::vector<int> index(n, -1);
  std::vector<Hold> holds;
  for (int k = 0; k < n; ++k) {
    if (degree[k] == 0) continue;  // a lone grain is check_loose's
    const int r = support.cluster[k];
    if (index[r] < 0) {
      index[r] = static_cast<int>(holds.size());
      holds.emplace_back().size = size[r];
      holds.back().unheld = pinned[r];
    }
    Hold& h = holds[index[r]];
    const auto& g = m.grains[k];
    if (h.first.size() < listed) h.first.push_back(k);
    h.xmin = std::min(h.xmin, g.x), h.xmax = std::max(h.xmax, g.x);
    h.ymin = std::min(h.ymin, g.y), h.ymax = std::max(h.ymax, g.y);
    if (m.free_index[3 * k + x] < 0) ++h.xs, h.x_ymin = std::min(h.x_ymin, g.y), h.x_ymax = std::max(h.x_ymax, g.y);
    if (m.free_index[3 * k + y] < 0) ++h.ys, h.y_xmin = std::min(h.y_xmin, g.x), h.y_xmax = std::max(h.y_xmax, g.x);
    if (m.free_index[3 * k + rotation] < 0) h.rotation = true;
  }

  const double radius = m.length_scale;
  const Hold* worst = nullptr;
  std::size_t unheld = 0;
  for (const Hold& h : holds)
    if (h.unheld) {
      if (!worst) worst = &h;
      ++unheld;
    }
  if (!worst) return;
  const std::string which = worst->size == n ? fmt::format("the assembly ({} grains, all interacting)", n)
                                              : fmt::format("the cluster of {} interacting grains {}", worst->size,
                                                            id_list(worst->first, worst->size));
  const std::string more = unheld > 1 ? fmt::format("; {} more of the {} clusters are not held either", unheld - 1,
                                                    holds.size())
                                      : "";
  throw scene::SceneError(fmt::format(
      "{}: {} is not held against rigid motion: it can {}{} (its constraints need x and y of some grains, "
      "and a rotation or translations of two grains that stop the turn)",
      scene_file.string(), which, worst->free_modes(radius), more));
}

}  // namespace

void check_support(const Model& model, const std::filesystem::path& scene_file) {
  check_memory(model, scene_file);
  std::vector<int> degree(model.grains.size(), 0);
  for (const auto& p : model.pairs) ++degree[p.i], ++degree[p.j];
  check_loose(model, degree, scene_file);
  check_clusters(model, degree, scene_file);
}

}  // namespace lagrain::assembly

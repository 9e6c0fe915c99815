// lagrain.assembly: the model a scene describes — grains, pairs with their scattered constants and
// thresholds, the free/prescribed split, loads — and the supports failure needs (rigid_support, freeze).
module;
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <random>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.assembly;

namespace lagrain::assembly {

namespace {

// Uniform in [0, 1) from the top 53 bits: the same numbers on every platform and library.
double unit_uniform(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

std::string where(const scene::Scene& s, int line) { return fmt::format("{}:{}", s.file.string(), line); }

// [grains] loose = "drop": the pieces (grains joined by pairs) with no prescribed component and no
// load leave the model; the rest keep their order (ids renumbered), pairs, constants, thresholds,
// prescribed components and loads.
void drop_loose(Model& m) {
  const int n = static_cast<int>(m.grains.size());
  const auto of = rigid_support(m, std::vector<char>(m.pairs.size(), 1)).cluster;
  std::vector<char> keep(n, 0);
  for (int d = 0; d < m.dofs(); ++d)
    if (m.free_index[d] < 0 || m.load[d] != 0) keep[of[d / 3]] = 1;
  std::vector<int> id(n, -1);
  std::vector<geometry::Grain> grains;
  for (int k = 0; k < n; ++k) {
    if (!keep[of[k]]) {
      m.dropped.push_back(k);
      continue;
    }
    id[k] = static_cast<int>(grains.size());
    grains.push_back(m.grains[k]);
  }
  if (m.dropped.empty()) return;
  Model d;
  for (std::size_t p = 0; p < m.pairs.size(); ++p) {
    if (id[m.pairs[p].i] < 0) continue;  // a pair joins grains of one piece: both go or both stay
    d.pairs.push_back({id[m.pairs[p].i], id[m.pairs[p].j]});
    d.geometry.push_back(m.geometry[p]);
    d.constants.push_back(m.constants[p]);
    if (!m.limits.empty()) d.limits.push_back(m.limits[p]);
  }
  std::vector<int> dofs;
  std::vector<double> ubar, u0;
  for (std::size_t q = 0; q < m.prescribed_dofs.size(); ++q) {
    const int dof = m.prescribed_dofs[q];
    dofs.push_back(3 * id[dof / 3] + dof % 3), ubar.push_back(m.ubar[q]), u0.push_back(m.u0[q]);
  }
  std::vector<double> load;
  for (int dof = 0; dof < m.dofs(); ++dof)
    if (keep[of[dof / 3]]) load.push_back(m.load[dof]);
  m.load = std::move(load);
  m.grains = std::move(grains);
  m.pairs = std::move(d.pairs), m.geometry = std::move(d.geometry), m.constants = std::move(d.constants);
  m.limits = std::move(d.limits);
  m.intact.assign(m.pairs.size(), 1);
  m.free_index.assign(3 * m.grains.size(), -1);
  set_prescribed(m, std::move(dofs), std::move(ubar), std::move(u0));
}

}  // namespace

energies::PairState pair_state(const Model& m, std::size_t p, const std::vector<double>& u) {
  const auto& pr = m.pairs[p];
  const auto& g = m.geometry[p];
  return {g.d0x + (u[3 * pr.j] - u[3 * pr.i]), g.d0y + (u[3 * pr.j + 1] - u[3 * pr.i + 1]), u[3 * pr.i + 2],
          u[3 * pr.j + 2]};
}

bool Model::loaded() const {
  return std::any_of(load.begin(), load.end(), [](double f) { return f != 0.0; });
}

void apply_prescribed(const Model& model, double lambda, std::vector<double>& u) {
  for (std::size_t p = 0; p < model.prescribed_dofs.size(); ++p)
    u[model.prescribed_dofs[p]] = model.u0[p] + lambda * model.ubar[p];
}

std::vector<int> piece_roots(const Model& m, const std::vector<char>& joined) {
  const int n = static_cast<int>(m.grains.size());
  std::vector<int> root(n);
  for (int k = 0; k < n; ++k) root[k] = k;
  const auto find = [&](int k) {
    while (root[k] != k) k = root[k] = root[root[k]];
    return k;
  };
  for (std::size_t p = 0; p < m.pairs.size(); ++p)
    if (joined[p]) {
      const int a = find(m.pairs[p].i), b = find(m.pairs[p].j);
      root[std::max(a, b)] = std::min(a, b);  // the smallest id names the piece
    }
  for (int k = 0; k < n; ++k) root[k] = find(k);
  return root;
}

Support rigid_support(const Model& m, const std::vector<char>& active, const std::vector<double>* u) {
  const int n = static_cast<int>(m.grains.size());
  Support s;
  s.cluster = piece_roots(m, active);
  std::vector<std::array<double, 3>> centre(n, {0, 0, 0});
  for (int k = 0; k < n; ++k) {
    auto& c = centre[s.cluster[k]];
    c[0] += m.grains[k].x, c[1] += m.grains[k].y, c[2] += 1;
  }
  // A prescribed component of grain k sees the rigid motion (tx, ty, theta) of its cluster through
  // one row: x -> (1, 0, -(Y - Yc)), y -> (0, 1, X - Xc), rotation -> (0, 0, r) (r: radians to length).
  const auto row = [&](int dof) {
    const int k = dof / 3, r = s.cluster[k];
    const double X = m.grains[k].x - centre[r][0] / centre[r][2], Y = m.grains[k].y - centre[r][1] / centre[r][2];
    return dof % 3 == 0 ? std::array<double, 3>{1, 0, -Y}
         : dof % 3 == 1 ? std::array<double, 3>{0, 1, X}
                        : std::array<double, 3>{0, 0, m.length_scale};
  };
  // Per cluster, an orthonormal basis of the rows seen so far (Gram-Schmidt): held at rank 3.
  std::vector<std::array<std::array<double, 3>, 3>> basis(n);
  std::vector<int> rank(n, 0);
  const auto add = [&](int r, std::array<double, 3> v) {
    if (rank[r] == 3) return false;
    const double size = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    for (int b = 0; b < rank[r]; ++b) {
      const auto& e = basis[r][b];
      const double c = v[0] * e[0] + v[1] * e[1] + v[2] * e[2];
      for (int i = 0; i < 3; ++i) v[i] -= c * e[i];
    }
    const double left = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (left <= 1e-9 * size) return false;
    for (int i = 0; i < 3; ++i) v[i] /= left;
    basis[r][rank[r]++] = v;
    return true;
  };
  std::vector<char> has_free(n, 0);
  for (int d = 0; d < m.dofs(); ++d) {
    if (m.free_index[d] >= 0) has_free[s.cluster[d / 3]] = 1;
    else add(s.cluster[d / 3], row(d));
  }
  // Contacts with held clusters hold along their normals: n_x row(x) + n_y row(y) of the grain touched.
  const auto contacts = u ? active_contacts(m, *u) : std::vector<Contact>{};
  for (bool grew = true; grew;) {
    grew = false;
    for (const auto& c : contacts) {
      const int a = s.cluster[c.i], b = s.cluster[c.j];
      if (a == b || (rank[a] == 3) == (rank[b] == 3)) continue;
      const int k = rank[a] == 3 ? c.j : c.i;  // the grain of the cluster not yet held
      const double dx = m.grains[c.j].x + (*u)[3 * c.j] - m.grains[c.i].x - (*u)[3 * c.i];
      const double dy = m.grains[c.j].y + (*u)[3 * c.j + 1] - m.grains[c.i].y - (*u)[3 * c.i + 1];
      const double L = std::hypot(dx, dy), nx = dx / L, ny = dy / L;
      const auto rx = row(3 * k), ry = row(3 * k + 1);
      grew |= add(s.cluster[k], {nx * rx[0] + ny * ry[0], nx * rx[1] + ny * ry[1], nx * rx[2] + ny * ry[2]}) &&
              rank[s.cluster[k]] == 3;
    }
  }
  // The grain nearest each centroid (lowest id on ties) takes the missing modes, in x, y, rotation order.
  std::vector<int> nearest(n, -1);
  std::vector<double> best(n, INFINITY);
  for (int k = 0; k < n; ++k) {
    const int r = s.cluster[k];
    const double dx = m.grains[k].x - centre[r][0] / centre[r][2], dy = m.grains[k].y - centre[r][1] / centre[r][2];
    if (dx * dx + dy * dy < best[r]) best[r] = dx * dx + dy * dy, nearest[r] = k;
  }
  for (int r = 0; r < n; ++r) {
    if (s.cluster[r] != r || !has_free[r] || rank[r] == 3) continue;
    for (int c = 0; c < 3 && rank[r] < 3; ++c) {
      const int d = 3 * nearest[r] + c;
      if (m.free_index[d] >= 0 && add(r, row(d))) s.pins.push_back(d);
    }
    // The nearest grain may already be prescribed in the missing directions: any free one will do.
    for (int d = 0; d < m.dofs() && rank[r] < 3; ++d)
      if (s.cluster[d / 3] == r && m.free_index[d] >= 0 && add(r, row(d))) s.pins.push_back(d);
  }
  std::sort(s.pins.begin(), s.pins.end());
  return s;
}

void freeze(Model& m, const std::vector<int>& pins, const std::vector<double>& u) {
  std::vector<char> frozen(m.dofs(), 0);
  for (int d : pins) frozen[d] = m.free_index[d] >= 0;
  std::vector<int> dofs;
  std::vector<double> ubar, u0;
  std::size_t q = 0;
  for (int d = 0; d < m.dofs(); ++d) {
    if (q < m.prescribed_dofs.size() && m.prescribed_dofs[q] == d) {
      dofs.push_back(d);
      ubar.push_back(m.ubar[q]);
      u0.push_back(m.u0[q]);
      ++q;
    } else if (frozen[d]) {
      dofs.push_back(d);
      ubar.push_back(0.0);
      u0.push_back(u[d]);
    }
  }
  set_prescribed(m, std::move(dofs), std::move(ubar), std::move(u0));
}

void set_prescribed(Model& m, std::vector<int> dofs, std::vector<double> ubar, std::vector<double> u0) {
  m.prescribed_dofs = std::move(dofs);
  m.ubar = std::move(ubar);
  m.u0 = std::move(u0);
  m.free_dofs.clear();
  std::size_t q = 0;
  for (int d = 0; d < m.dofs(); ++d) {
    const bool prescribed = q < m.prescribed_dofs.size() && m.prescribed_dofs[q] == d;
    q += prescribed;
    m.free_index[d] = prescribed ? -1 : static_cast<int>(m.free_dofs.size());
    if (!prescribed) m.free_dofs.push_back(d);
  }
}

Model build_model(const scene::Scene& scene) {
  Model m;
  m.grains = scene.grains.lattice == scene::Lattice::jammed ? packing::jammed_packing(scene.grains, &m.jammed)
                                                           : geometry::build_grains(scene.grains);
  m.pairs = geometry::find_pairs(m.grains, scene.grains.contact_tolerance, pair_threads(m.grains.size()));
  // A jammed packing's edges are its walls: the grains against them, within the bonding tolerance.
  const double wall_gap = scene.grains.lattice == scene::Lattice::jammed ? scene.grains.contact_tolerance : -1;
  const int n = static_cast<int>(m.grains.size());

  // Pair geometry and constants; the scatter draws three factors per pair whichever fields are
  // scattered, so scattering "c" gives the same c whether or not "a" is scattered too.
  const auto& in = scene.interactions;
  std::mt19937_64 rng(in.scatter.seed);
  double rsum = 0;
  for (const auto& g : m.grains) rsum += g.radius;
  m.length_scale = rsum / std::max(n, 1);
  double kmax = 0;
  for (const auto& pr : m.pairs) {
    const auto& gi = m.grains[pr.i];
    const auto& gj = m.grains[pr.j];
    const double dx = gj.x - gi.x, dy = gj.y - gi.y, d = std::hypot(dx, dy);
    m.geometry.push_back({gi.radius, gj.radius, dx / d, dy / d, d - gi.radius - gj.radius, dx, dy});
    energies::PairConstants k{in.a, in.b, in.c};
    const double amp = in.scatter.amplitude;
    const double fa = 1 + amp * (2 * unit_uniform(rng) - 1);
    const double fb = 1 + amp * (2 * unit_uniform(rng) - 1);
    const double fc = 1 + amp * (2 * unit_uniform(rng) - 1);
    if (in.scatter.a) k.a *= fa;
    if (in.scatter.b) k.b *= fb;
    if (in.scatter.c) k.c *= fc;
    m.constants.push_back(k);
    kmax = std::max({kmax, k.a, k.c, k.b / (m.length_scale * m.length_scale)});
  }
  const double pair_force = 1e-3 * (kmax > 0 ? kmax : 1.0) * m.length_scale;

  // Failure thresholds: a generator of their own, four factors per pair whatever is scattered.
  const auto& fo = scene.failure;
  if (fo.any()) {
    std::mt19937_64 frng(fo.scatter.seed);
    const double amp = fo.scatter.amplitude;
    m.stretch_both_signs = fo.both_signs;
    for (std::size_t p = 0; p < m.pairs.size(); ++p) {
      double f[4];
      for (double& v : f) v = 1 + amp * (2 * unit_uniform(frng) - 1);
      PairLimits l;
      if (fo.stretch) l.stretch = *fo.stretch * (fo.scatter.stretch ? f[0] : 1);
      if (fo.slide) l.slide = *fo.slide * (fo.scatter.slide ? f[1] : 1);
      if (fo.bend) l.bend = *fo.bend * (fo.scatter.bend ? f[2] : 1);
      if (fo.energy) l.energy = *fo.energy * (fo.scatter.energy ? f[3] : 1);
      m.limits.push_back(l);
    }
  }

  // Prescribed components: a later constraint may repeat an earlier value, not contradict it.
  const int N = 3 * n;
  std::vector<double> value(N, 0.0);
  std::vector<int> set_by(N, 0);
  for (std::size_t c = 0; c < scene.constraints.size(); ++c) {
    const auto& con = scene.constraints[c];
    const auto ids = geometry::select(m.grains, con.select, scene.file, wall_gap);
    const std::optional<double> comp[3] = {con.ux, con.uy, con.rotation};
    for (int k : ids)
      for (int d = 0; d < 3; ++d) {
        if (!comp[d]) continue;
        const int dof = 3 * k + d;
        if (set_by[dof] && value[dof] != *comp[d])
          throw scene::SceneError(fmt::format(
              "{}: constraint[{}] prescribes {} of grain {} as {}, but constraint[{}] already prescribes {}",
              where(scene, con.select.line), c + 1, component_name(d), k, *comp[d], set_by[dof], value[dof]));
        set_by[dof] = static_cast<int>(c + 1);
        value[dof] = *comp[d];
      }
  }
  std::vector<int> dofs;
  std::vector<double> ubar;
  for (int dof = 0; dof < N; ++dof)
    if (set_by[dof]) dofs.push_back(dof), ubar.push_back(value[dof]);
  m.free_index.assign(N, -1);
  const std::size_t prescribed = dofs.size();
  set_prescribed(m, std::move(dofs), std::move(ubar), std::vector<double>(prescribed, 0.0));

  // The 2-norm of a pair force of a strain of r/1000 on every free component: the residual's own
  // round-off (eps k r per pair) grows as sqrt(free) too, so the floor stays reachable at any size.
  m.force_scale = pair_force * std::sqrt(std::max<double>(m.free(), 1));

  m.intact.assign(m.pairs.size(), 1);
  m.contact = scene.contact.enabled;
  m.contact_stiffness = scene.contact.stiffness.value_or(in.a);
  m.friction = scene.contact.friction;
  m.tangential_stiffness = scene.contact.tangential_stiffness.value_or(m.contact_stiffness);

  m.load.assign(N, 0.0);
  for (std::size_t l = 0; l < scene.loads.size(); ++l) {
    const auto& ld = scene.loads[l];
    const double f[3] = {ld.fx, ld.fy, ld.moment};
    for (int k : geometry::select(m.grains, ld.select, scene.file, wall_gap))
      for (int d = 0; d < 3; ++d) {
        if (f[d] == 0.0) continue;
        if (m.free_index[3 * k + d] < 0)
          throw scene::SceneError(fmt::format(
              "{}: load[{}] acts on {} of grain {}, which a constraint prescribes: it would do no work",
              where(scene, ld.select.line), l + 1, component_name(d), k));
        m.load[3 * k + d] += f[d];
      }
  }

  m.loose = scene.grains.loose;
  if (m.loose == scene::Loose::drop) {
    drop_loose(m);
    if (m.grains.empty()) throw scene::SceneError(fmt::format("{}: every grain is loose: nothing is left", scene.file.string()));
    double rsum = 0;
    for (const auto& g : m.grains) rsum += g.radius;
    m.length_scale = rsum / static_cast<double>(m.grains.size());
    m.force_scale = pair_force * std::sqrt(std::max<double>(m.free(), 1));
  }

  const bool moves = std::any_of(m.ubar.begin(), m.ubar.end(), [](double v) { return v != 0.0; });
  if (!moves && !m.loaded())
    throw scene::SceneError(fmt::format(
        "{}: nothing drives the path: every prescribed value is zero and there is no load",
        scene.file.string()));
  if (m.free_dofs.empty())
    throw scene::SceneError(fmt::format("{}: every component of every grain is prescribed: nothing to solve",
                                        scene.file.string()));
  check_support(m, scene.file);
  return m;
}


}  // namespace lagrain::assembly

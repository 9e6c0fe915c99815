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

// Index of local entry (p, q), p <= q, of a symmetric 6x6 in the 21-entry upper list.
constexpr int upper_index(int p, int q) { return p * 6 - p * (p - 1) / 2 + (q - p); }

std::string where(const scene::Scene& s, int line) { return fmt::format("{}:{}", s.file.string(), line); }

}  // namespace

bool Model::loaded() const {
  return std::any_of(load.begin(), load.end(), [](double f) { return f != 0.0; });
}

void apply_prescribed(const Model& model, double lambda, std::vector<double>& u) {
  for (std::size_t p = 0; p < model.prescribed_dofs.size(); ++p)
    u[model.prescribed_dofs[p]] = lambda * model.ubar[p];
}

Model build_model(const scene::Scene& scene) {
  Model m;
  m.grains = geometry::build_grains(scene.grains);
  m.pairs = geometry::find_pairs(m.grains, scene.grains.contact_tolerance);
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
    m.geometry.push_back({gi.radius, gj.radius, dx / d, dy / d, d - gi.radius - gj.radius});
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
  m.force_scale = 1e-3 * (kmax > 0 ? kmax : 1.0) * m.length_scale;

  // Prescribed components: a later constraint may repeat an earlier value, not contradict it.
  const int N = 3 * n;
  std::vector<double> value(N, 0.0);
  std::vector<int> set_by(N, 0);
  for (std::size_t c = 0; c < scene.constraints.size(); ++c) {
    const auto& con = scene.constraints[c];
    const auto ids = geometry::select(m.grains, con.select, scene.file);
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
  m.free_index.assign(N, -1);
  for (int dof = 0; dof < N; ++dof) {
    if (set_by[dof]) {
      m.prescribed_dofs.push_back(dof);
      m.ubar.push_back(value[dof]);
    } else {
      m.free_index[dof] = static_cast<int>(m.free_dofs.size());
      m.free_dofs.push_back(dof);
    }
  }

  m.load.assign(N, 0.0);
  for (std::size_t l = 0; l < scene.loads.size(); ++l) {
    const auto& ld = scene.loads[l];
    const double f[3] = {ld.fx, ld.fy, ld.moment};
    for (int k : geometry::select(m.grains, ld.select, scene.file))
      for (int d = 0; d < 3; ++d) {
        if (f[d] == 0.0) continue;
        if (m.free_index[3 * k + d] < 0)
          throw scene::SceneError(fmt::format(
              "{}: load[{}] acts on {} of grain {}, which a constraint prescribes: it would do no work",
              where(scene, ld.select.line), l + 1, component_name(d), k));
        m.load[3 * k + d] += f[d];
      }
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

Assembler::Assembler(const Model& model) : model_(model) {
  const int n = static_cast<int>(model.grains.size());
  const int np = static_cast<int>(model.pairs.size());

  // Greedy colouring: pairs of one colour share no grain, so their scatter needs no atomics.
  std::vector<int> colour(np, -1);
  std::vector<std::vector<int>> used(n);  // colours already touching each grain
  int ncolours = 0;
  for (int p = 0; p < np; ++p) {
    const auto& a = used[model.pairs[p].i];
    const auto& b = used[model.pairs[p].j];
    int c = 0;
    while (std::find(a.begin(), a.end(), c) != a.end() || std::find(b.begin(), b.end(), c) != b.end()) ++c;
    colour[p] = c;
    used[model.pairs[p].i].push_back(c);
    used[model.pairs[p].j].push_back(c);
    ncolours = std::max(ncolours, c + 1);
  }
  colour_start_.assign(ncolours + 1, 0);
  for (int p = 0; p < np; ++p) ++colour_start_[colour[p] + 1];
  for (int c = 0; c < ncolours; ++c) colour_start_[c + 1] += colour_start_[c];
  order_.resize(np);
  std::vector<int> fill(colour_start_.begin(), colour_start_.end() - 1);
  for (int p = 0; p < np; ++p) order_[fill[colour[p]]++] = p;

  // Pattern of K_ff, upper triangle: column of free unknown f holds the free unknowns of its own
  // grain and of its neighbours with index <= f. Free indices follow grain order, so rows are sorted.
  std::vector<std::vector<int>> neighbours(n);
  for (int k = 0; k < n; ++k) neighbours[k].push_back(k);
  for (const auto& pr : model.pairs) {
    neighbours[pr.i].push_back(pr.j);
    neighbours[pr.j].push_back(pr.i);
  }
  const int nf = model.free();
  matrix_.n = nf;
  matrix_.colptr.assign(nf + 1, 0);
  for (int f = 0; f < nf; ++f) {
    const int dof = model.free_dofs[f];
    auto& nb = neighbours[dof / 3];
    std::sort(nb.begin(), nb.end());
    for (int h : nb)
      for (int d = 0; d < 3; ++d) {
        const int r = model.free_index[3 * h + d];
        if (r >= 0 && r <= f) matrix_.rowind.push_back(r);
      }
    matrix_.colptr[f + 1] = static_cast<int>(matrix_.rowind.size());
  }
  matrix_.values.assign(matrix_.rowind.size(), 0.0);

  slot_.resize(np);
  for (int p = 0; p < np; ++p) {
    const int dof[6] = {3 * model.pairs[p].i, 3 * model.pairs[p].i + 1, 3 * model.pairs[p].i + 2,
                        3 * model.pairs[p].j, 3 * model.pairs[p].j + 1, 3 * model.pairs[p].j + 2};
    for (int a = 0; a < 6; ++a)
      for (int b = a; b < 6; ++b) {
        const int fa = model.free_index[dof[a]], fb = model.free_index[dof[b]];
        int s = -1;
        if (fa >= 0 && fb >= 0) {
          const int row = std::min(fa, fb), col = std::max(fa, fb);
          const auto first = matrix_.rowind.begin() + matrix_.colptr[col];
          const auto last = matrix_.rowind.begin() + matrix_.colptr[col + 1];
          s = static_cast<int>(std::lower_bound(first, last, row) - matrix_.rowind.begin());
        }
        slot_[p][upper_index(a, b)] = s;
      }
  }
  pair_energy_.resize(np);
  force_.resize(3 * n);
  kfp_ubar_.resize(3 * n);
  ubar_full_.assign(3 * n, 0.0);
  for (std::size_t q = 0; q < model.prescribed_dofs.size(); ++q) ubar_full_[model.prescribed_dofs[q]] = model.ubar[q];
}

void Assembler::evaluate(const std::vector<double>& u, double lambda, bool want_matrix, Evaluation& out) {
  const Model& m = model_;
  std::fill(force_.begin(), force_.end(), 0.0);
  if (want_matrix) {
    std::fill(matrix_.values.begin(), matrix_.values.end(), 0.0);
    std::fill(kfp_ubar_.begin(), kfp_ubar_.end(), 0.0);
  }
  const bool moves = !m.prescribed_dofs.empty();
  for (int c = 0; c + 1 < static_cast<int>(colour_start_.size()); ++c) {
    const int begin = colour_start_[c], end = colour_start_[c + 1];
#pragma omp parallel for schedule(static)
    for (int t = begin; t < end; ++t) {
      const int p = order_[t];
      const auto& pr = m.pairs[p];
      const auto& gi = m.grains[pr.i];
      const auto& gj = m.grains[pr.j];
      const int di = 3 * pr.i, dj = 3 * pr.j;
      const energies::PairState st{gj.x + u[dj] - gi.x - u[di], gj.y + u[dj + 1] - gi.y - u[di + 1],
                                   u[di + 2], u[dj + 2]};
      energies::Vec6 g;
      energies::Mat6 H;
      pair_energy_[p] = energies::evaluate(m.geometry[p], m.constants[p], st, &g, want_matrix ? &H : nullptr);
      const int dof[6] = {di, di + 1, di + 2, dj, dj + 1, dj + 2};
      for (int a = 0; a < 6; ++a) force_[dof[a]] += g[a];
      if (!want_matrix) continue;
      const auto& slots = slot_[p];
      for (int a = 0; a < 6; ++a)
        for (int b = a; b < 6; ++b) {
          const int s = slots[upper_index(a, b)];
          if (s >= 0) matrix_.values[s] += H[a * 6 + b];
        }
      if (moves)  // K_fp ubar: the prescribed columns of the pair's Hessian times their ubar
        for (int a = 0; a < 6; ++a) {
          double sum = 0;
          for (int b = 0; b < 6; ++b) sum += H[a * 6 + b] * ubar_full_[dof[b]];
          kfp_ubar_[dof[a]] += sum;
        }
    }
  }

  // Sums in a fixed order: results do not depend on the number of threads.
  out.stretch = out.bend = out.slide = 0;
  for (const auto& e : pair_energy_) {
    out.stretch += e.stretch;
    out.bend += e.bend;
    out.slide += e.slide;
  }
  const int nf = m.free();
  out.residual.resize(nf);
  double rr = 0, ff = 0;
  for (int f = 0; f < nf; ++f) {
    const int dof = m.free_dofs[f];
    out.residual[f] = force_[dof] - lambda * m.load[dof];
    rr += out.residual[f] * out.residual[f];
    ff += m.load[dof] * m.load[dof];
  }
  if (want_matrix) {
    out.dr_dlambda.resize(nf);
    for (int f = 0; f < nf; ++f) out.dr_dlambda[f] = kfp_ubar_[m.free_dofs[f]] - m.load[m.free_dofs[f]];
  }
  const std::size_t npres = m.prescribed_dofs.size();
  out.reactions.resize(npres);
  out.reaction = 0;
  double ss = 0;
  for (std::size_t q = 0; q < npres; ++q) {
    out.reactions[q] = force_[m.prescribed_dofs[q]];
    out.reaction += out.reactions[q] * m.ubar[q];
    ss += out.reactions[q] * out.reactions[q];
  }
  out.residual_norm = std::sqrt(rr);
  out.reference_norm = std::max({std::sqrt(ss), std::abs(lambda) * std::sqrt(ff), m.force_scale});
}

}  // namespace lagrain::assembly

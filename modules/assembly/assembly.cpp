// lagrain.assembly: the Assembler — K_ff's pattern built once (grown for contact), residual, K_ff,
// dr/dlambda and reactions assembled in parallel over colours of pairs that share no grain.
module;
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.assembly;

namespace lagrain::assembly {

namespace {

// Index of local entry (p, q), p <= q, of a symmetric 6x6 in the 21-entry upper list.
constexpr int upper_index(int p, int q) { return p * 6 - p * (p - 1) / 2 + (q - p); }

}  // namespace

Assembler::Assembler(const Model& model, AssemblerOptions options) : model_(model), options_(options) {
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

  // Contact candidates of the reference state are in the pattern from the start.
  if (model.contact)
    for (const auto& c : contact_candidates(model, std::vector<double>(3 * n, 0.0), pattern_reach))
      held_.push_back(c);
  for (const auto& g : model.grains) skin_ = std::min(skin_, candidate_reach * g.radius);
  build_pattern();
  pair_energy_.resize(np);
  force_.resize(3 * n);
  kfp_ubar_.resize(3 * n);
  ubar_full_.assign(3 * n, 0.0);
  for (std::size_t q = 0; q < model.prescribed_dofs.size(); ++q) ubar_full_[model.prescribed_dofs[q]] = model.ubar[q];
  // A pinned row is a spring of the stiffest law's stiffness (rotations per radian: times r^2), so
  // that pinning leaves K_ff's scale, and its conditioning, as they were.
  double k = model.contact ? model.contact_stiffness : 0.0;
  const double r2 = model.length_scale * model.length_scale;
  for (const auto& c : model.constants) k = std::max({k, c.a, c.c, c.b / r2});
  if (!(k > 0)) k = 1;
  pin_stiffness_.resize(model.free());
  for (int f = 0; f < model.free(); ++f) pin_stiffness_[f] = model.free_dofs[f] % 3 == 2 ? k * r2 : k;
  is_pinned_.assign(model.free(), 0);
}

void Assembler::pin(const std::vector<double>& u, Evaluation& out, bool want_matrix) {
  const Model& m = model_;
  zero_.find(m, u, active_, {}, sticks_);
  // A pin that carries force holds no zero mode: a contact the rule found too weak to count holds it.
  // Its piece is looked at again with every row that is not round-off (pinning changes no equilibrium).
  if (pin_tolerance_ > 0 && !zero_.dofs().empty()) {
    std::vector<char> strict;
    for (int d : zero_.dofs())
      if (std::abs(out.residual[m.free_index[d]]) > pin_tolerance_ * out.reference_norm) {
        if (strict.empty()) strict.assign(m.grains.size(), 0);
        strict[zero_.piece(d / 3)] = 1;
      }
    if (!strict.empty()) zero_.find(m, u, active_, strict, sticks_);
  }
  std::vector<int> now;
  for (int d : zero_.dofs()) now.push_back(m.free_index[d]);
  if (now != pinned_) {
    for (int f : pinned_) is_pinned_[f] = 0;
    pinned_ = std::move(now);
    for (int f : pinned_) is_pinned_[f] = 1;
    ++pin_version_;
  }
  std::uint64_t h = 1469598103934665603ull;  // FNV-1a over the pairs, then the pins
  const auto mix = [&](int v) { h = (h ^ static_cast<std::uint32_t>(v)) * 1099511628211ull; };
  for (const auto& c : active_) mix(c[0]), mix(c[1]);
  mix(-1);
  if (m.friction > 0) {  // stick and slip: a kink too
    for (const auto& f : friction_now_.contacts) mix(f.slipping ? (f.ft > 0 ? 1 : 2) : 0);  // slip either way
    mix(-1);
  }
  for (int f : pinned_) mix(f);
  signature_ = h;
  if (pinned_.empty()) return;
  // The norm keeps what the pinned components carry (beyond pin_tolerance only where no row was left
  // to hold them): a state is converged only as an equilibrium of every free component.
  double rr = 0, carried = 0;
  for (int f : pinned_) {
    if (std::abs(out.residual[f]) > pin_tolerance_ * out.reference_norm) carried += out.residual[f] * out.residual[f];
    out.residual[f] = 0;
  }
  for (double r : out.residual) rr += r * r;
  out.residual_norm = std::sqrt(rr + carried);
  if (!want_matrix) return;
  for (int f : pinned_) out.dr_dlambda[f] = 0;
  for (int c = 0; c < matrix_.n; ++c) {
    const int first = matrix_.colptr[c], last = matrix_.colptr[c + 1];
    if (is_pinned_[c]) {
      for (int e = first; e < last; ++e) matrix_.values[e] = 0;
      matrix_.values[last - 1] = pin_stiffness_[c];  // the diagonal: last of its column
      continue;
    }
    for (int e = first; e < last; ++e)
      if (is_pinned_[matrix_.rowind[e]]) matrix_.values[e] = 0;
  }
}

void Assembler::build_pattern() {
  const Model& model = model_;
  const int n = static_cast<int>(model.grains.size());
  const int np = static_cast<int>(model.pairs.size());
  ++patterns_;
  // Pattern of K_ff, upper triangle: column of free unknown f holds the free unknowns of its own
  // grain and of its neighbours (by a pair or a held contact pair) with index <= f. Free indices follow
  // grain order, so rows are sorted.
  std::vector<std::vector<int>> neighbours(n);
  for (int k = 0; k < n; ++k) neighbours[k].push_back(k);
  const auto link = [&](int i, int j) {
    neighbours[i].push_back(j);
    neighbours[j].push_back(i);
  };
  for (const auto& pr : model.pairs) link(pr.i, pr.j);
  for (const auto& c : held_) link(c[0], c[1]);
  const int nf = model.free();
  matrix_.n = nf;
  matrix_.colptr.assign(nf + 1, 0);
  matrix_.rowind.clear();
  for (int f = 0; f < nf; ++f) {
    const int dof = model.free_dofs[f];
    auto& nb = neighbours[dof / 3];
    std::sort(nb.begin(), nb.end());
    nb.erase(std::unique(nb.begin(), nb.end()), nb.end());  // a failed pair may also be a held contact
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
}

void Assembler::evaluate(const std::vector<double>& u, double lambda, bool want_matrix, Evaluation& out) {
  const Model& m = model_;
  std::fill(force_.begin(), force_.end(), 0.0);
  if (want_matrix) {
    std::fill(matrix_.values.begin(), matrix_.values.end(), 0.0);
    std::fill(kfp_ubar_.begin(), kfp_ubar_.end(), 0.0);
  }
  const bool moves = !m.prescribed_dofs.empty();
  const bool finite = !m.contact || detect(u);
  // One parallel region for all colours: a barrier between two colours instead of a fork and a join
  // per colour; chunks handed out as threads come, so a descheduled thread's share is taken by
  // the others (within a colour every pair writes entries of its own: any order gives the same
  // bits). Serial below parallel_min_pairs, where the barriers cost more than they save, and on
  // as many threads as cores are free above.
  const int ncolours = colours(), chunk = std::max(options_.chunk, 1);
  const bool parallel = static_cast<int>(order_.size()) >= options_.parallel_min_pairs;
  const int team = parallel ? linalg::phase_threads() : 1;  // the cores free now (linalg::phase_threads)
#pragma omp parallel if (team > 1) num_threads(team)
  for (int c = 0; c < ncolours; ++c) {
    const int begin = colour_start_[c], end = colour_start_[c + 1];
#pragma omp for schedule(dynamic, chunk)
    for (int t = begin; t < end; ++t) {
      const int p = order_[t];
      const auto& pr = m.pairs[p];
      const int di = 3 * pr.i, dj = 3 * pr.j;
      const energies::PairState st = pair_state(m, p, u);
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

  add_contacts(u, want_matrix, out);
  if (!finite) out.contact = NAN;  // centres not finite or coincident: the step is cut back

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
  pin(u, out, want_matrix);
}

namespace {

// v on the free unknowns spread onto all (0 on the prescribed ones).
std::vector<double> on_all(const Model& m, const std::vector<double>& v) {
  std::vector<double> all(m.dofs(), 0.0);
  for (int f = 0; f < m.free(); ++f) all[m.free_dofs[f]] = v[f];
  return all;
}

// The six unknowns of pair p: (x, y, rotation) of grain i, then of grain j.
std::array<int, 6> pair_dofs(const Model& m, std::size_t p) {
  const int di = 3 * m.pairs[p].i, dj = 3 * m.pairs[p].j;
  return {di, di + 1, di + 2, dj, dj + 1, dj + 2};
}

energies::Vec6 at(const std::vector<double>& all, const std::array<int, 6>& dof) {
  return {all[dof[0]], all[dof[1]], all[dof[2]], all[dof[3]], all[dof[4]], all[dof[5]]};
}

}  // namespace

double Assembler::curvature(const std::vector<double>& u, const std::vector<double>& v) const {
  const Model& m = model_;
  std::vector<double> all = on_all(m, v);
  double sum = 0;
  for (int f : pinned_) all[m.free_dofs[f]] = 0, sum += pin_stiffness_[f] * v[f] * v[f];  // the pinned rows' springs
  for (std::size_t p = 0; p < m.pairs.size(); ++p)
    sum += energies::curvature(m.geometry[p], m.constants[p], pair_state(m, p, u), at(all, pair_dofs(m, p)));
  return sum + contact_curvature(u, all);
}

void Assembler::apply(const std::vector<double>& u, const std::vector<double>& v, std::vector<double>& out) const {
  const Model& m = model_;
  std::vector<double> all = on_all(m, v);
  for (int f : pinned_) all[m.free_dofs[f]] = 0;
  std::vector<double> sum(m.dofs(), 0.0);
  energies::Vec6 h;
  for (std::size_t p = 0; p < m.pairs.size(); ++p) {
    const auto dof = pair_dofs(m, p);
    energies::apply(m.geometry[p], m.constants[p], pair_state(m, p, u), at(all, dof), h);
    for (int a = 0; a < 6; ++a) sum[dof[a]] += h[a];
  }
  add_contact_apply(u, all, sum);
  out.resize(m.free());
  for (int f = 0; f < m.free(); ++f) out[f] = sum[m.free_dofs[f]];
  for (int f : pinned_) out[f] = pin_stiffness_[f] * v[f];
}

}  // namespace lagrain::assembly

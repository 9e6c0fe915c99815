// Contact of grains no intact pair joins: candidates from a cell grid on the current centres
// (geometry::find_pairs, O(n)) at every evaluation, the pattern of K_ff grown when a candidate falls
// outside it, and the contact law scattered into the residual, K_ff and K_fp ubar.
module;
#include <algorithm>
#include <array>
#include <cmath>
#include <vector>
module lagrain.assembly;

namespace lagrain::assembly {

// The contact search the module shares (declared in assembly.cppm).
bool near_pairs(const Model& m, const std::vector<double>& u, double grow, double reach,
                std::vector<std::array<int, 3>>& out, const std::vector<char>& intact) {
  out.clear();
  std::vector<geometry::Grain> at(m.grains.size());
  for (std::size_t k = 0; k < at.size(); ++k) {
    at[k] = {m.grains[k].x + u[3 * k], m.grains[k].y + u[3 * k + 1], m.grains[k].radius + grow};
    if (!std::isfinite(at[k].x) || !std::isfinite(at[k].y)) return false;
  }
  std::vector<geometry::Pair> found;
  try {
    found = geometry::find_pairs(at, reach, pair_threads(at.size()));
  } catch (const scene::SceneError&) {  // coincident centres
    return false;
  }
  // Both lists are sorted by (i, j): one merge finds the pairs among them.
  std::size_t p = 0;
  for (const auto& c : found) {
    while (p < m.pairs.size() && (m.pairs[p].i < c.i || (m.pairs[p].i == c.i && m.pairs[p].j < c.j))) ++p;
    const bool paired = p < m.pairs.size() && m.pairs[p].i == c.i && m.pairs[p].j == c.j;
    if (paired && (intact.empty() || intact[p])) continue;
    out.push_back({c.i, c.j, paired ? static_cast<int>(p) : -1});
  }
  return true;
}

std::array<double, 2> difference(const Model& m, int i, int j, const std::vector<double>& u) {
  return {(m.grains[j].x - m.grains[i].x) + (u[3 * j] - u[3 * i]),
          (m.grains[j].y - m.grains[i].y) + (u[3 * j + 1] - u[3 * i + 1])};
}

namespace {

// k n n^T on (x_i, y_i, x_j, y_j), n along d: the stiffness of a contact that holds without force.
void hold_stiffness(double k, const std::array<double, 2>& d, energies::Mat4& H) {
  const double L = std::hypot(d[0], d[1]), n[4] = {-d[0] / L, -d[1] / L, d[0] / L, d[1] / L};
  for (int a = 0; a < 4; ++a)
    for (int b = 0; b < 4; ++b) H[a * 4 + b] = k * n[a] * n[b];
}

// a . v on a contact's unknowns (x_i, y_i, x_j, y_j, th_i, th_j), v on all unknowns.
double tangent_dot(const std::array<double, 6>& a, int i, int j, const std::vector<double>& v) {
  return a[0] * v[3 * i] + a[1] * v[3 * i + 1] + a[2] * v[3 * j] + a[3] * v[3 * j + 1] + a[4] * v[3 * i + 2] +
         a[5] * v[3 * j + 2];
}

}  // namespace

std::vector<std::array<int, 2>> contact_candidates(const Model& m, const std::vector<double>& u, double reach) {
  std::vector<std::array<int, 3>> near;
  std::vector<std::array<int, 2>> out;
  if (near_pairs(m, u, 0, reach, near, m.intact))
    for (const auto& c : near) out.push_back({c[0], c[1]});
  return out;
}

std::vector<Contact> active_contacts(const Model& m, const std::vector<double>& u) {
  return active_contacts(m, u, m.intact);
}

std::vector<Contact> active_contacts(const Model& m, const std::vector<double>& u, const std::vector<char>& intact) {
  std::vector<Contact> out;
  std::vector<std::array<int, 3>> near;
  if (!m.contact || !near_pairs(m, u, 0, 0, near, intact)) return out;
  for (const auto& c : near) {
    const int i = c[0], j = c[1];
    const auto d = difference(m, i, j, u);
    energies::Vec4 g;
    const auto e = energies::contact(m.grains[i].radius, m.grains[j].radius, m.contact_stiffness, d[0], d[1], &g, nullptr);
    if (!e.active()) continue;
    const double L = std::hypot(d[0], d[1]), sum = m.grains[i].radius + m.grains[j].radius;
    out.push_back({i, j, e.overlap, e.energy, -g[2], -g[3], d[0] / L, d[1] / L,
                   m.contact_stiffness * (e.overlap - energies::contact_round_off * sum)});
  }
  return out;
}

std::vector<int> Assembler::pattern_contacts() const {
  std::vector<int> flat;
  for (const auto& c : held_) flat.insert(flat.end(), {c[0], c[1]});
  return flat;
}

void Assembler::hold_contacts(const std::vector<int>& flat) {
  std::vector<std::array<int, 2>> now;
  for (std::size_t k = 0; k + 1 < flat.size(); k += 2) now.push_back({flat[k], flat[k + 1]});
  std::sort(now.begin(), now.end());
  if (now == held_) return;
  held_ = std::move(now);
  build_pattern();
}

// A pair outside the candidates was more than (r_i + r_j)(1 + candidate_reach) apart at the last
// detection; after each grain moved at most candidate_reach r_min it is still more than r_i + r_j
// apart: it cannot touch, and the candidates serve as they are (the same contacts, the same bits).
bool Assembler::within_skin(const std::vector<double>& u) const {
  if (detected_at_.size() != u.size() || model_.intact != detected_intact_) return false;
  const double s2 = skin_ * skin_;
  for (std::size_t k = 0; k < model_.grains.size(); ++k) {
    const double dx = u[3 * k] - detected_at_[3 * k], dy = u[3 * k + 1] - detected_at_[3 * k + 1];
    if (!(dx * dx + dy * dy <= s2)) return false;  // also when not finite
  }
  for (const auto& c : candidates_) {  // coincident centres, as near_pairs refuses them
    const auto d = difference(model_, c[0], c[1], u);
    if (!(std::hypot(d[0], d[1]) > 1e-12 * (model_.grains[c[0]].radius + model_.grains[c[1]].radius))) return false;
  }
  return true;
}

bool Assembler::detect(const std::vector<double>& u) {
  if (within_skin(u)) return true;
  detected_at_.clear();
  if (!near_pairs(model_, u, 0, candidate_reach, candidates_, model_.intact)) {
    candidates_.clear();
    return false;
  }
  detected_at_ = u;
  detected_intact_ = model_.intact;
  const auto outside = [&](const std::array<int, 3>& c) {
    return c[2] < 0 && !std::binary_search(held_.begin(), held_.end(), std::array<int, 2>{c[0], c[1]});
  };
  if (std::none_of(candidates_.begin(), candidates_.end(), outside)) return true;
  // A candidate the pattern does not hold: the pattern becomes every pair within the wider reach now.
  // Those it held before and that have moved apart leave it: a band whose grains slide past many
  // neighbours would otherwise keep them all (a 100 x 50 band: 31 entries a column, a simplicial
  // LDL^T of 7.2 million entries taking 18 s, against about 9 and a fraction of a second).
  std::vector<std::array<int, 3>> wider;
  near_pairs(model_, u, 0, pattern_reach, wider, model_.intact);
  std::vector<int> flat;
  for (const auto& c : wider)
    if (c[2] < 0) flat.insert(flat.end(), {c[0], c[1]});
  hold_contacts(flat);
  return true;
}

void Assembler::scatter(const int* dof, int n, const double* H) {
  const Model& m = model_;
  for (int a = 0; a < n; ++a) {
    double sum = 0;
    for (int b = 0; b < n; ++b) {
      sum += H[a * n + b] * ubar_full_[dof[b]];
      const int fa = m.free_index[dof[a]], fb = m.free_index[dof[b]];
      if (b < a || fa < 0 || fb < 0) continue;
      const int row = std::min(fa, fb), col = std::max(fa, fb);
      const auto first = matrix_.rowind.begin() + matrix_.colptr[col];
      const auto last = matrix_.rowind.begin() + matrix_.colptr[col + 1];
      matrix_.values[std::lower_bound(first, last, row) - matrix_.rowind.begin()] += H[a * n + b];
    }
    kfp_ubar_[dof[a]] += sum;
  }
}

namespace {

// The friction state of contact (i, j) at an increment's start, or null.
const Friction* started(const FrictionState* start, int i, int j) {
  if (!start) return nullptr;
  const auto at = std::lower_bound(start->contacts.begin(), start->contacts.end(), std::array<int, 2>{i, j},
                                   [](const Friction& f, const std::array<int, 2>& key) {
                                     return f.i < key[0] || (f.i == key[0] && f.j < key[1]);
                                   });
  return at != start->contacts.end() && at->i == i && at->j == j ? &*at : nullptr;
}

// The friction of contact (i, j) at u from its start (energies::friction), its normal force k (overlap - e).
energies::FrictionForce friction_at(const Model& m, const Friction& f, int i, int j, const std::array<double, 2>& d,
                                    const std::vector<double>& u, double normal_force) {
  return energies::friction(m.grains[i].radius, m.grains[j].radius, m.tangential_stiffness, m.friction * normal_force,
                            d[0], d[1], f.dx, f.dy, u[3 * i + 2] - f.rot_i, u[3 * j + 2] - f.rot_j, f.ft, f.holds);
}

}  // namespace

std::vector<Contact> active_contacts(const Model& m, const std::vector<double>& u, const std::vector<char>& intact,
                                     const FrictionState* friction) {
  auto out = active_contacts(m, u, intact);
  if (!friction) return out;
  for (auto& c : out)
    if (const Friction* f = started(friction, c.i, c.j)) {
      c.ft = f->ft, c.slipping = f->slipping;
      c.fx += f->ft * -c.ny, c.fy += f->ft * c.nx;
    }
  return out;
}

void Assembler::add_contacts(const std::vector<double>& u, bool want_matrix, Evaluation& out) {
  const Model& m = model_;
  out.contact = 0;
  out.contacts = 0;
  out.friction_work = 0, out.slipping = 0;
  active_.clear();
  sticks_.clear();
  tangent_rows_.clear();
  couplings_.clear();
  const bool frictional = m.friction > 0;
  friction_now_.contacts.clear();
  holding_.clear();
  energies::Vec4 g;
  energies::Mat4 H;
  const std::vector<char>* loose = nullptr;  // found when first needed: most contacts are not in the band
  for (const auto& c : candidates_) {  // serial, in (i, j) order: few, and the sum order is fixed
    const int i = c[0], j = c[1];
    const auto d = difference(m, i, j, u);
    const auto e = energies::contact(m.grains[i].radius, m.grains[j].radius, m.contact_stiffness, d[0], d[1], &g,
                                     want_matrix ? &H : nullptr);
    const int dof[6] = {3 * i, 3 * i + 1, 3 * j, 3 * j + 1, 3 * i + 2, 3 * j + 2};
    if (!e.active()) {
      // A loose piece's contact within contact_hold of touching holds it without force (energies::contact_hold).
      if (!e.holding) continue;
      if (!loose) loose = &zero_.loose_grains(m);
      if (!((*loose)[i] || (*loose)[j])) continue;
      active_.push_back({i, j});
      sticks_.push_back(0);
      holding_.push_back({i, j});
      if (want_matrix) {
        hold_stiffness(m.contact_stiffness, d, H);
        scatter(dof, 4, H.data());
      }
      continue;
    }
    out.contact += e.energy;
    ++out.contacts;
    active_.push_back({i, j});
    for (int a = 0; a < 4; ++a) force_[dof[a]] += g[a];
    if (want_matrix) scatter(dof, 4, H.data());
    sticks_.push_back(0);
    if (!frictional) continue;
    Friction now{i, j, 0, d[0], d[1], u[3 * i + 2], u[3 * j + 2], false, false};
    const Friction* f = started(friction_start_, i, j);
    Friction closing;  // a contact that closes in this increment: from f_t = 0 where the increment began
    if (!f && friction_start_ && friction_start_->u.size() == u.size()) {
      const auto& u0 = friction_start_->u;
      const auto d0 = difference(m, i, j, u0);
      closing = {i, j, 0, d0[0], d0[1], u0[3 * i + 2], u0[3 * j + 2], false, false};
      f = &closing;
    }
    if (f) {
      const double normal = std::hypot(g[2], g[3]);  // k (overlap - e): the law's force
      const auto t = friction_at(m, *f, i, j, d, u, normal);
      now.ft = t.ft, now.slipping = t.slipping;
      out.friction_work += t.work, out.slipping += t.slipping;
      out.contact += 0.5 * t.ft * t.ft / m.tangential_stiffness;  // the spring's energy
      for (int a = 0; a < 6; ++a) force_[dof[a]] -= t.ft * t.a[a];
      if (normal > 0) {
        // r = -f_t a: d/du = -a (df_t/du)^T - f_t da/du. With n_d = (-n, n) and t_d = (-t, t) on (g_i, g_j),
        // df_t/du = -k_t (a + tilt n_d) sticking, -sign mu k n_d slipping; da/du = p t_d^T / L + q n_d^T / 2
        // with p = (n, -n, 0, 0, 0, 0), q = (0, 0, 0, 0, -1, -1). K_ff holds k_t a a^T.
        const double L = std::hypot(d[0], d[1]), nx = d[0] / L, ny = d[1] / L;
        const double along = t.slipping ? std::copysign(m.friction * m.contact_stiffness, t.ft)
                                        : m.tangential_stiffness * t.tilt;
        Coupling cn, ct;
        for (int a = 0; a < 6; ++a) cn.rows[a] = ct.rows[a] = m.free_index[dof[a]];
        cn.cols = ct.cols = {m.free_index[dof[0]], m.free_index[dof[1]], m.free_index[dof[2]], m.free_index[dof[3]]};
        for (int a = 0; a < 6; ++a) cn.u[a] = along * t.a[a] + (a >= 4 ? 0.5 * t.ft : 0.0);
        cn.v = {-nx, -ny, nx, ny};
        cn.slipping = t.slipping;
        ct.u = {-t.ft * nx / L, -t.ft * ny / L, t.ft * nx / L, t.ft * ny / L, 0, 0};
        ct.v = {-t.a[2], -t.a[3], t.a[2], t.a[3]};
        ct.slipping = t.slipping;  // a slipping force is the bound: f_t / L is not small there
        couplings_.push_back(cn);
        couplings_.push_back(ct);
        // dr/dlambda gets their prescribed columns times ubar, as K_fp ubar does K's (Riks needs it).
        if (want_matrix)
          for (const Coupling* c : {&cn, &ct}) {
            double w = 0;
            for (int b = 0; b < 4; ++b) w += c->v[b] * ubar_full_[dof[b]];
            if (w != 0)
              for (int a = 0; a < 6; ++a) kfp_ubar_[dof[a]] += c->u[a] * w;
          }
      }
      if (t.stiffness > 0) {
        sticks_.back() = 1;
        tangent_rows_.push_back({i, j, t.stiffness, t.a});
        if (want_matrix) {
          double K[36];
          for (int a = 0; a < 6; ++a)
            for (int b = 0; b < 6; ++b) K[a * 6 + b] = t.stiffness * t.a[a] * t.a[b];
          scatter(dof, 6, K);
        }
      }
    }
    friction_now_.contacts.push_back(now);
  }
  friction_now_.dissipated = (friction_start_ ? friction_start_->dissipated : 0.0) + out.friction_work;
  out.dissipated = friction_now_.dissipated;
}

double Assembler::contact_curvature(const std::vector<double>& u, const std::vector<double>& v) const {
  const Model& m = model_;
  double sum = 0;
  for (const auto& c : candidates_) {
    const int i = c[0], j = c[1];
    const auto d = difference(m, i, j, u);
    sum += energies::contact_curvature(m.grains[i].radius, m.grains[j].radius, m.contact_stiffness, d[0], d[1],
                                       {v[3 * i], v[3 * i + 1], v[3 * j], v[3 * j + 1]});
  }
  for (const auto& [i, j] : holding_) {  // holding without force: k (n . w)^2
    const auto d = difference(m, i, j, u);
    const double w = (d[0] * (v[3 * j] - v[3 * i]) + d[1] * (v[3 * j + 1] - v[3 * i + 1])) / std::hypot(d[0], d[1]);
    sum += m.contact_stiffness * w * w;
  }
  for (const auto& r : tangent_rows_) {  // sticking friction: k_t (a . v)^2, at the last evaluate
    const double w = tangent_dot(r.a, r.i, r.j, v);
    sum += r.stiffness * w * w;
  }
  return sum;
}

void Assembler::add_contact_apply(const std::vector<double>& u, const std::vector<double>& v, std::vector<double>& sum) const {
  const Model& m = model_;
  energies::Vec4 h;
  for (const auto& c : candidates_) {
    const int i = c[0], j = c[1];
    const auto d = difference(m, i, j, u);
    energies::contact_apply(m.grains[i].radius, m.grains[j].radius, m.contact_stiffness, d[0], d[1],
                            {v[3 * i], v[3 * i + 1], v[3 * j], v[3 * j + 1]}, h);
    sum[3 * i] += h[0], sum[3 * i + 1] += h[1], sum[3 * j] += h[2], sum[3 * j + 1] += h[3];
  }
  for (const auto& [i, j] : holding_) {  // holding without force: k (n . w) n
    const auto d = difference(m, i, j, u);
    const double L = std::hypot(d[0], d[1]), nx = d[0] / L, ny = d[1] / L;
    const double w = m.contact_stiffness * (nx * (v[3 * j] - v[3 * i]) + ny * (v[3 * j + 1] - v[3 * i + 1]));
    sum[3 * i] -= w * nx, sum[3 * i + 1] -= w * ny, sum[3 * j] += w * nx, sum[3 * j + 1] += w * ny;
  }
  for (const auto& r : tangent_rows_) {  // sticking friction: k_t (a . v) a, at the last evaluate
    const double w = r.stiffness * tangent_dot(r.a, r.i, r.j, v);
    const int dof[6] = {3 * r.i, 3 * r.i + 1, 3 * r.j, 3 * r.j + 1, 3 * r.i + 2, 3 * r.j + 2};
    for (int a = 0; a < 6; ++a) sum[dof[a]] += w * r.a[a];
  }
}

}  // namespace lagrain::assembly

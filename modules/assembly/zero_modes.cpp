// lagrain.assembly: the zero modes of a state (docs/model.md, "Zero modes") — what no bond, active contact or
// prescribed component holds: the rotation of a grain without bonds (frictionless contact exerts no
// torque), the rigid motions of a piece that nothing touches (a rattler), and those of a piece whose
// contacts do not fix it (one contact, or contacts on one line). Each is pinned by a component of
// its own, so K_ff without them is regular, and released as soon as something holds it again.
module;
#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <utility>
#include <vector>
module lagrain.assembly;

namespace lagrain::assembly {

namespace {

using Row = std::array<double, 3>;

// A contact row that is this close (sine of the angle) to those a piece already has holds nothing:
// the stiffness it would add is below 1e-6 of the contact's. For a piece marked strict (its pins
// carried force: the row it left out holds it after all), only round-off makes rows dependent.
constexpr double held_sine = 1e-3, strict_sine = 1e-9;
// Joint analysis of pieces that touch only each other, up to this many rigid modes; beyond, one piece
// after the other (the first pinned then holds the next: exact unless such a heap carries load).
constexpr int joint_limit = 600;

// Orthonormal rows in `dim` dimensions (Gram-Schmidt); add() says whether a row grew the rank.
class Span {
 public:
  explicit Span(int dim) : dim_(dim) {}
  int rank() const { return static_cast<int>(basis_.size()) / dim_; }
  bool add(std::vector<double> v, double tolerance) {
    if (rank() == dim_) return false;
    const double size = std::sqrt(std::inner_product(v.begin(), v.end(), v.begin(), 0.0));
    if (!(size > 0)) return false;
    for (int pass = 0; pass < 2; ++pass)  // twice: one pass leaves round-off of the nearly parallel rows
      for (int b = 0; b < rank(); ++b) {
        const double* e = basis_.data() + b * dim_;
        const double c = std::inner_product(v.begin(), v.end(), e, 0.0);
        for (int i = 0; i < dim_; ++i) v[i] -= c * e[i];
      }
    const double left = std::sqrt(std::inner_product(v.begin(), v.end(), v.begin(), 0.0));
    if (!(left > tolerance * size)) return false;
    for (double& c : v) basis_.push_back(c / left);
    return true;
  }

 private:
  int dim_;
  std::vector<double> basis_;
};

}  // namespace

void ZeroModes::clusters(const Model& m) {
  const int n = static_cast<int>(m.grains.size());
  std::vector<char> holds(m.pairs.size());
  for (std::size_t p = 0; p < m.pairs.size(); ++p) {
    const auto& k = m.constants[p];
    holds[p] = m.intact[p] || k.a != 0 || k.b != 0 || k.c != 0;  // a failing pair still holds while it ramps down
  }
  if (holds == holds_ && static_cast<int>(cluster_.size()) == n) return;
  holds_ = std::move(holds);
  cluster_ = piece_roots(m, holds_);
  members_.assign(n, {});
  for (int k = 0; k < n; ++k) members_[cluster_[k]].push_back(k);
  // Pieces held by their prescribed components alone (reference rows: their rank does not change)
  // never need pins; the others are looked at in every state.
  loose_.clear();
  for (int r = 0; r < n; ++r) {
    if (members_[r].empty()) continue;
    bool has_free = false;
    for (int k : members_[r])
      for (int c = 0; c < 3; ++c) has_free |= m.free_index[3 * k + c] >= 0;
    if (has_free && prescribed_rank(m, r, nullptr) < 3) loose_.push_back(r);
  }
  loose_grain_.assign(n, 0);
  for (int r : loose_)
    for (int k : members_[r]) loose_grain_[k] = 1;
}

// Rows of grain k's components for the rigid motion (tx, ty, theta) of its piece about the centroid c,
// at the centres g = G + u (u null: the reference): x -> (1, 0, -(y - cy)), y -> (0, 1, x - cx),
// rotation -> (0, 0, L), L the mean radius (radians to length).
Row ZeroModes::row(const Model& m, int dof, const std::vector<double>* u) const {
  const int k = dof / 3, r = cluster_[k];
  const auto& c = centroid_[r];
  const double x = m.grains[k].x + (u ? (*u)[3 * k] : 0.0) - c[0];
  const double y = m.grains[k].y + (u ? (*u)[3 * k + 1] : 0.0) - c[1];
  return dof % 3 == 0 ? Row{1, 0, -y} : dof % 3 == 1 ? Row{0, 1, x} : Row{0, 0, m.length_scale};
}

void ZeroModes::centre(const Model& m, int r, const std::vector<double>* u) {
  double x = 0, y = 0;
  for (int k : members_[r]) x += m.grains[k].x + (u ? (*u)[3 * k] : 0.0), y += m.grains[k].y + (u ? (*u)[3 * k + 1] : 0.0);
  centroid_[r] = {x / members_[r].size(), y / members_[r].size()};
}

int ZeroModes::prescribed_rank(const Model& m, int r, const std::vector<double>* u) {
  if (centroid_.size() != m.grains.size()) centroid_.assign(m.grains.size(), {0, 0});
  centre(m, r, u);
  Span s(3);
  for (int k : members_[r])
    for (int c = 0; c < 3; ++c)
      if (m.free_index[3 * k + c] < 0) {
        const Row v = row(m, 3 * k + c, u);
        s.add({v[0], v[1], v[2]}, 1e-9);
      }
  return s.rank();
}

void ZeroModes::find(const Model& m, const std::vector<double>& u, const std::vector<std::array<int, 2>>& contacts,
                     const std::vector<char>& strict, const std::vector<char>& sticks) {
  clusters(m);
  dofs_.clear();
  causes_.clear();
  if (loose_.empty()) return;  // every piece held by its constraints: nothing to pin, no work
  const int n = static_cast<int>(m.grains.size());
  // Per loose piece: its index, rows from its prescribed components, whether anything touches it.
  std::vector<int> index(n, -1);
  for (std::size_t q = 0; q < loose_.size(); ++q) index[loose_[q]] = static_cast<int>(q);
  const int L = static_cast<int>(loose_.size());
  std::vector<Span> span(L, Span(3));
  std::vector<std::vector<Row>> rows(L);  // every row a loose piece has, in the order added
  std::vector<char> held(L, 0), touched(L, 0), constrained(L, 0);
  const auto sine = [&](int q) { return strict.empty() || !strict[loose_[q]] ? held_sine : strict_sine; };
  const auto add = [&](int q, const Row& v) {
    if (span[q].add({v[0], v[1], v[2]}, sine(q))) rows[q].push_back(v);
    return span[q].rank() == 3;
  };
  for (int q = 0; q < L; ++q) {
    centre(m, loose_[q], &u);
    for (int k : members_[loose_[q]])
      for (int c = 0; c < 3; ++c)
        if (m.free_index[3 * k + c] < 0) add(q, row(m, 3 * k + c, &u)), constrained[q] = 1;
  }
  // The normal row of a contact on the piece of its grain k (sign: +1 for j, -1 for i).
  const auto normal_row = [&](const std::array<int, 2>& c, int k, double sign) {
    const int i = c[0], j = c[1];
    const double dx = (m.grains[j].x - m.grains[i].x) + (u[3 * j] - u[3 * i]);
    const double dy = (m.grains[j].y - m.grains[i].y) + (u[3 * j + 1] - u[3 * i + 1]);
    const double d = std::sqrt(dx * dx + dy * dy), nx = sign * dx / d, ny = sign * dy / d;
    const Row rx = row(m, 3 * k, &u), ry = row(m, 3 * k + 1, &u);
    return Row{nx * rx[0] + ny * ry[0], nx * rx[1] + ny * ry[1], nx * rx[2] + ny * ry[2]};
  };
  // A sticking frictional contact's tangential row (energies::friction's slip at the contact point): the
  // translation along t = (-n_y, n_x) of its grain k and, whatever the sign, minus its lever arm times
  // the rotation (the rotation row divided by L is the piece's angle).
  const auto sticking = [&](int c) { return !sticks.empty() && sticks[c]; };
  const auto tangent_row = [&](const std::array<int, 2>& c, int k, double sign) {
    const int i = c[0], j = c[1];
    const double dx = (m.grains[j].x - m.grains[i].x) + (u[3 * j] - u[3 * i]);
    const double dy = (m.grains[j].y - m.grains[i].y) + (u[3 * j + 1] - u[3 * i + 1]);
    const double d = std::sqrt(dx * dx + dy * dy), tx = -sign * dy / d, ty = sign * dx / d;
    const double rho_i = 0.5 * (m.grains[i].radius - m.grains[j].radius + d), lever = k == i ? rho_i : d - rho_i;
    const Row rx = row(m, 3 * k, &u), ry = row(m, 3 * k + 1, &u), rr = row(m, 3 * k + 2, &u);
    const double turn = lever / m.length_scale;
    return Row{tx * rx[0] + ty * ry[0] - turn * rr[0], tx * rx[1] + ty * ry[1] - turn * rr[1],
               tx * rx[2] + ty * ry[2] - turn * rr[2]};
  };
  // Contacts that touch a loose piece, by piece; a piece held by its constraints holds from the start.
  std::vector<std::vector<int>> touching(L);
  for (std::size_t c = 0; c < contacts.size(); ++c) {
    const int a = index[cluster_[contacts[c][0]]], b = index[cluster_[contacts[c][1]]];
    if (cluster_[contacts[c][0]] == cluster_[contacts[c][1]]) continue;
    if (a >= 0) touching[a].push_back(static_cast<int>(c)), touched[a] = 1;
    if (b >= 0) touching[b].push_back(static_cast<int>(c)), touched[b] = 1;
  }
  const auto other = [&](int c, int q) {
    const int ci = cluster_[contacts[c][0]];
    return ci == loose_[q] ? contacts[c][1] : contacts[c][0];
  };
  const auto holding = [&](int k) { const int q = index[cluster_[k]]; return q < 0 || held[q]; };
  // Propagation: a piece whose contacts with held pieces fix all three of its modes is held in turn.
  std::vector<int> queue;
  for (int q = 0; q < L; ++q)
    if (span[q].rank() == 3) held[q] = 1, queue.push_back(q);
  const auto take = [&](int q) {
    for (int c : touching[q]) {
      const int k = other(c, q);
      if (!holding(k)) continue;
      const int mine = k == contacts[c][0] ? contacts[c][1] : contacts[c][0];
      const double sign = mine == contacts[c][1] ? 1.0 : -1.0;
      if (add(q, normal_row(contacts[c], mine, sign)) || (sticking(c) && add(q, tangent_row(contacts[c], mine, sign)))) {
        held[q] = 1;
        return true;
      }
    }
    return false;
  };
  for (int q = 0; q < L; ++q)
    if (!held[q] && take(q)) queue.push_back(q);
  while (!queue.empty()) {
    const int h = queue.back();
    queue.pop_back();
    for (int c : touching[h]) {
      const int k = other(c, h), q = index[cluster_[k]];
      if (q >= 0 && !held[q] && take(q)) queue.push_back(q);
    }
  }
  // The rest, in groups that touch each other: pins that complete the rows of the group (its own and
  // those of the contacts among its pieces) to every rigid mode of the group, so that the forces on
  // the pinned components follow from the equations left: pinning changes no equilibrium.
  const auto pin = [&](int q, Span& sp, int offset, int dim) {
    const int r = loose_[q];
    const auto& c = centroid_[r];
    std::vector<std::pair<double, int>> order;  // (squared distance to the centroid, grain): the piece's own
    for (int k : members_[r]) {
      const double x = m.grains[k].x + u[3 * k] - c[0], y = m.grains[k].y + u[3 * k + 1] - c[1];
      order.push_back({x * x + y * y, k});
    }
    std::stable_sort(order.begin(), order.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    for (const auto& [dist, k] : order)
      for (int comp = 0; comp < 3 && sp.rank() < dim; ++comp) {
        const int d = 3 * k + comp;
        if (m.free_index[d] < 0) continue;
        const Row v = row(m, d, &u);
        std::vector<double> w(dim, 0.0);
        for (int i = 0; i < 3; ++i) w[offset + i] = v[i];
        if (!sp.add(std::move(w), sine(q))) continue;  // a pin as nearly held as a contact row is not a new one
        dofs_.push_back(d);
        // A lone grain's rotation is its own cause; a piece that nothing touches or holds is a rattler.
        causes_.push_back(comp == 2 && members_[r].size() == 1 ? PinCause::rotation
                          : touched[q] || constrained[q]       ? PinCause::floppy
                                                               : PinCause::rattler);
      }
  };
  std::vector<char> grouped(L, 0);
  std::vector<int> slot(L, -1);
  for (int q = 0; q < L; ++q) {
    if (held[q] || grouped[q]) continue;
    std::vector<int> members{q};
    grouped[q] = 1;
    for (std::size_t t = 0; t < members.size(); ++t)
      for (int c : touching[members[t]]) {
        const int p = index[cluster_[other(c, members[t])]];
        if (p >= 0 && !held[p] && !grouped[p]) grouped[p] = 1, members.push_back(p);
      }
    const int dim = 3 * static_cast<int>(members.size());
    if (members.size() == 1 || dim > joint_limit) {
      // One piece after the other: each pinned piece holds those that touch it later.
      for (int p : members) {
        take(p);
        pin(p, span[p], 0, 3);
        held[p] = 1;
      }
      continue;
    }
    for (std::size_t t = 0; t < members.size(); ++t) slot[members[t]] = static_cast<int>(t);
    Span all(dim);
    double group_sine = held_sine;
    for (int p : members) group_sine = std::min(group_sine, sine(p));
    for (std::size_t t = 0; t < members.size(); ++t)
      for (const Row& v : rows[members[t]]) {
        std::vector<double> w(dim, 0.0);
        for (int i = 0; i < 3; ++i) w[3 * t + i] = v[i];
        all.add(std::move(w), group_sine);
      }
    for (std::size_t t = 0; t < members.size(); ++t)
      for (int c : touching[members[t]]) {
        const int i = contacts[c][0], j = contacts[c][1];
        const int qi = index[cluster_[i]], qj = index[cluster_[j]];
        if (qi != members[t] || qj < 0 || slot[qj] < 0) continue;  // within the group, each contact once
        for (int part = 0; part < (sticking(c) ? 2 : 1); ++part) {
          std::vector<double> w(dim, 0.0);
          const Row vi = part == 0 ? normal_row(contacts[c], i, -1.0) : tangent_row(contacts[c], i, -1.0);
          const Row vj = part == 0 ? normal_row(contacts[c], j, 1.0) : tangent_row(contacts[c], j, 1.0);
          for (int a = 0; a < 3; ++a) w[3 * slot[qi] + a] += vi[a], w[3 * slot[qj] + a] += vj[a];
          all.add(std::move(w), group_sine);
        }
      }
    for (std::size_t t = 0; t < members.size(); ++t) pin(members[t], all, 3 * static_cast<int>(t), dim);
    for (int p : members) slot[p] = -1, held[p] = 1;
  }
  // Ascending, as the solver's rows.
  std::vector<int> order(dofs_.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int a, int b) { return dofs_[a] < dofs_[b]; });
  std::vector<int> d(order.size());
  std::vector<PinCause> k(order.size());
  for (std::size_t t = 0; t < order.size(); ++t) d[t] = dofs_[order[t]], k[t] = causes_[order[t]];
  dofs_ = std::move(d), causes_ = std::move(k);
}

}  // namespace lagrain::assembly

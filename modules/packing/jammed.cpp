// lagrain.packing: lattice = "jammed" (O'Hern et al., PRE 68, 011306, 2003). Random centres in a box
// with walls; the radii scaled up and down by bisection on the packing fraction, each time minimising
// the contact energy (energies::contact, walls of the same law) by damped Newton (Levenberg-Marquardt
// on a sparse Cholesky, as the path's descent past a fold) from the last jammed state, until the
// smallest packing fraction at which the energy stays positive is known to 1e-8; that jammed state is
// shrunk uniformly so that no two grains overlap. Serial, in a fixed order: same seed, same bits.
module;
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <numbers>
#include <random>
#include <vector>
module lagrain.packing;
import lagrain.scene;
import lagrain.geometry;
import lagrain.energies;
import lagrain.linalg;

namespace lagrain::packing {

namespace {

// Packing-fraction resolution of the bisection (relative), and where it starts: above the jamming
// point of bidisperse discs (about 0.84 in the bulk, lower against walls).
constexpr double resolution = 1e-5, start_fraction = 0.86, first_decompression = 0.02;
// A minimum is unjammed when the energy per grain is below this (overlaps below ~1e-12 of a radius,
// the contact law's own round-off), jammed when the largest force is below `balanced` times the mean
// overlap of the contacts while that is above `pressed` radii (forces balance while the grains still
// press on each other, by far more than round-off: the bisection's 1e-8 leaves overlaps of ~5e-9).
constexpr double unjammed_energy = 1e-24, balanced = 1e-3, pressed = 1e-10;
constexpr int max_iterations = 400;
// Verlet skin (radii): pairs within r_i + r_j + skin are the pattern of the Hessian.
constexpr double skin = 0.3;

// Uniform in [0, 1) from the top 53 bits: the same numbers on every platform and library.
double unit_uniform(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

class Jammer {
 public:
  Jammer(int n, double ratio, double aspect, std::uint64_t seed) : n_(n), rho_(n), x_(2 * n), g_(2 * n) {
    for (int k = 0; k < n; ++k) rho_[k] = k % 2 ? ratio : 1.0;  // every other grain large: half of them
    for (double r : rho_) area_ += std::numbers::pi * r * r;
    const double box = area_ / 0.84;  // the grains at unit scale fill it near the jamming point
    width_ = std::sqrt(box * aspect), height_ = box / width_;
    std::mt19937_64 rng(seed);
    for (int k = 0; k < n; ++k) x_[2 * k] = width_ * unit_uniform(rng), x_[2 * k + 1] = height_ * unit_uniform(rng);
  }

  JammedReport run() {
    JammedReport rep;
    double hi = start_fraction;
    while (!minimise(hi, rep) && hi < 0.95) hi += 0.02;  // a few grains in a wide box jam late
    std::vector<double> jammed = x_;
    double lo = hi - first_decompression;
    while (minimise(lo, rep)) hi = lo, jammed = x_, lo -= first_decompression;  // still jammed
    while (hi - lo > resolution * hi) {
      const double mid = 0.5 * (lo + hi);
      x_ = jammed;
      if (minimise(mid, rep)) hi = mid, jammed = x_;
      else lo = mid;
    }
    x_ = jammed;
    scale(hi);
    build();
    count_contacts(rep);
    shrunk_ = shrink();
    rep.packing_fraction = hi * shrunk_ * shrunk_;
    return rep;
  }

  // The jammed state shrunk so that nothing overlaps, scaled so that the small radius is `radius` (after run()).
  std::vector<geometry::Grain> grains(double radius) const {
    const double f = radius / (s_ * shrunk_), large = radius * rho_[n_ > 1 ? 1 : 0];
    std::vector<geometry::Grain> g(n_);
    for (int k = 0; k < n_; ++k) g[k] = {f * x_[2 * k], f * x_[2 * k + 1], k % 2 ? large : radius};
    return g;
  }

 private:
  int n_;
  std::vector<double> rho_, r_;  // radii at unit scale; current radii s * rho
  std::vector<double> x_, g_;    // centres and the energy's gradient (x, y per grain)
  double width_ = 1, height_ = 1, area_ = 0, s_ = 1;
  double shrunk_ = 1;  // run()'s factor on every radius that leaves no overlap
  std::vector<std::array<int, 2>> near_;  // pairs within r_i + r_j + skin at the last build, sorted
  std::vector<double> built_at_;
  linalg::SymmetricMatrix H_;              // the Hessian's upper triangle on near_'s pattern
  std::vector<std::array<int, 10>> slot_;  // per pair: value index of its upper 4x4 entries
  std::vector<int> diagonal_;              // value index of each unknown's diagonal
  std::unique_ptr<linalg::SparseSolver> solver_;

  void scale(double fraction) {
    s_ = std::sqrt(fraction * width_ * height_ / area_);
    r_.resize(n_);
    for (int k = 0; k < n_; ++k) r_[k] = s_ * rho_[k];
  }

  // The factor on every radius that leaves no overlap (between grains, or with a wall).
  double shrink() const {
    double c = 1;
    for (const auto& [i, j] : near_) {
      const double dx = x_[2 * j] - x_[2 * i], dy = x_[2 * j + 1] - x_[2 * i + 1];
      c = std::min(c, std::sqrt(dx * dx + dy * dy) / (r_[i] + r_[j]));
    }
    for (int k = 0; k < n_; ++k)
      c = std::min({c, x_[2 * k] / r_[k], (width_ - x_[2 * k]) / r_[k], x_[2 * k + 1] / r_[k],
                    (height_ - x_[2 * k + 1]) / r_[k]});
    return c;
  }

  // Verlet list (a cell grid: O(n)) and the Hessian's pattern on it; rebuilt when a grain has moved
  // half the skin since.
  void build() {
    std::vector<geometry::Grain> at(n_);
    for (int k = 0; k < n_; ++k) at[k] = {x_[2 * k], x_[2 * k + 1], r_[k] + 0.5 * skin * s_};
    near_.clear();
    try {
      for (const auto& p : geometry::find_pairs(at, 0.0)) near_.push_back({p.i, p.j});
    } catch (const scene::SceneError&) {  // coincident centres: no direction between them, no pair
    }
    built_at_ = x_;
    std::vector<std::vector<int>> nb(n_);
    for (int k = 0; k < n_; ++k) nb[k].push_back(k);
    for (const auto& [i, j] : near_) nb[i].push_back(j), nb[j].push_back(i);
    H_.n = 2 * n_;
    H_.colptr.assign(2 * n_ + 1, 0);
    H_.rowind.clear();
    for (int c = 0; c < 2 * n_; ++c) {
      auto& list = nb[c / 2];
      std::sort(list.begin(), list.end());
      for (int k : list)
        for (int a = 0; a < 2; ++a)
          if (2 * k + a <= c) H_.rowind.push_back(2 * k + a);
      H_.colptr[c + 1] = static_cast<int>(H_.rowind.size());
    }
    H_.values.assign(H_.rowind.size(), 0.0);
    const auto index = [&](int row, int col) {
      if (row > col) std::swap(row, col);
      const auto first = H_.rowind.begin() + H_.colptr[col], last = H_.rowind.begin() + H_.colptr[col + 1];
      return static_cast<int>(std::lower_bound(first, last, row) - H_.rowind.begin());
    };
    diagonal_.resize(2 * n_);
    for (int d = 0; d < 2 * n_; ++d) diagonal_[d] = index(d, d);
    slot_.resize(near_.size());
    for (std::size_t p = 0; p < near_.size(); ++p) {
      const int dof[4] = {2 * near_[p][0], 2 * near_[p][0] + 1, 2 * near_[p][1], 2 * near_[p][1] + 1};
      int s = 0;
      for (int a = 0; a < 4; ++a)
        for (int b = a; b < 4; ++b) slot_[p][s++] = index(dof[a], dof[b]);
    }
    solver_ = std::make_unique<linalg::SparseSolver>(linalg::SolverOptions{.backend = linalg::Backend::supernodal});
  }
  bool stale() const {
    const double limit = 0.25 * skin * s_ * skin * s_;
    for (int k = 0; k < n_; ++k) {
      const double dx = x_[2 * k] - built_at_[2 * k], dy = x_[2 * k + 1] - built_at_[2 * k + 1];
      if (!(dx * dx + dy * dy <= limit)) return true;
    }
    return false;
  }

  struct Energy {
    double energy = 0, overlap = 0, gmax = 0;  // overlap: summed over contacts
    int contacts = 0;
  };
  // Energy, gradient into g_ and, with `hessian`, H_'s values.
  Energy evaluate(bool hessian) {
    std::fill(g_.begin(), g_.end(), 0.0);
    if (hessian) std::fill(H_.values.begin(), H_.values.end(), 0.0);
    Energy e;
    energies::Vec4 g;
    energies::Mat4 h;
    for (std::size_t p = 0; p < near_.size(); ++p) {
      const auto [i, j] = near_[p];
      const double dx = x_[2 * j] - x_[2 * i], dy = x_[2 * j + 1] - x_[2 * i + 1], sum = r_[i] + r_[j];
      if (dx * dx + dy * dy >= sum * sum) continue;
      const auto c = energies::contact(r_[i], r_[j], 1.0, dx, dy, &g, hessian ? &h : nullptr);
      if (!c.active()) continue;
      e.energy += c.energy, e.overlap += c.overlap, ++e.contacts;
      const int dof[4] = {2 * i, 2 * i + 1, 2 * j, 2 * j + 1};
      for (int a = 0; a < 4; ++a) g_[dof[a]] += g[a];
      if (!hessian) continue;
      int s = 0;
      for (int a = 0; a < 4; ++a)
        for (int b = a; b < 4; ++b) H_.values[slot_[p][s++]] += h[a * 4 + b];
    }
    for (int k = 0; k < n_; ++k) {  // walls: the same law against a flat face
      const double r = r_[k];
      const double d[4] = {r - x_[2 * k], x_[2 * k] + r - width_, r - x_[2 * k + 1], x_[2 * k + 1] + r - height_};
      for (int w = 0; w < 4; ++w)
        if (d[w] > 0) {
          e.energy += 0.5 * d[w] * d[w], e.overlap += d[w], ++e.contacts;
          g_[2 * k + w / 2] += w % 2 ? d[w] : -d[w];
          if (hessian) H_.values[diagonal_[2 * k + w / 2]] += 1.0;
        }
    }
    for (double c : g_) e.gmax = std::max(e.gmax, std::abs(c));
    return e;
  }

  // Damped Newton at this packing fraction from the current centres; true when the minimum is jammed.
  bool minimise(double fraction, JammedReport& rep) {
    scale(fraction);
    build();
    ++rep.minimisations;
    double mu = 1e-4;  // Levenberg-Marquardt's shift, in units of the contact stiffness
    Energy e = evaluate(true);
    std::vector<double> rhs(2 * n_), dx;
    for (int it = 0; it < max_iterations; ++it) {
      if (e.energy < unjammed_energy * n_ * s_ * s_) return false;
      if (e.overlap > pressed * s_ * e.contacts && e.gmax <= balanced * e.overlap / e.contacts) return true;
      ++rep.iterations;
      for (int d = 0; d < 2 * n_; ++d) H_.values[diagonal_[d]] += mu;
      const auto status = solver_->factorize(H_);
      for (int d = 0; d < 2 * n_; ++d) H_.values[diagonal_[d]] -= mu;
      if (status != linalg::FactorStatus::positive_definite) {
        mu *= 4;
        continue;
      }
      for (int d = 0; d < 2 * n_; ++d) rhs[d] = -g_[d];
      solver_->solve(rhs, dx);
      const std::vector<double> before = x_;
      for (int d = 0; d < 2 * n_; ++d) x_[d] += dx[d];
      const bool moved = stale();
      if (moved) build();
      const Energy trial = evaluate(!moved);
      // Near the minimum the energy changes below its own round-off: a smaller force decides there.
      if (trial.energy < e.energy || (trial.gmax < e.gmax && trial.energy <= e.energy * (1 + 1e-12))) {
        e = moved ? evaluate(true) : trial;
        mu = std::max(0.25 * mu, 1e-12);
      } else {
        x_ = before;
        if (moved) build();
        e = evaluate(true);
        mu *= 4;
      }
    }
    return e.energy >= unjammed_energy * n_ * s_ * s_;  // undecided after the limit: by its energy
  }

  // Contacts of the jammed state (overlap beyond round-off) and its rattlers: grains with fewer than
  // three contacts (walls count), removed until none is left (Donev et al. 2005).
  void count_contacts(JammedReport& rep) const {
    std::vector<std::array<int, 2>> touching;
    for (const auto& [i, j] : near_) {
      const double dx = x_[2 * j] - x_[2 * i], dy = x_[2 * j + 1] - x_[2 * i + 1];
      if (energies::contact(r_[i], r_[j], 1.0, dx, dy, nullptr, nullptr).active()) touching.push_back({i, j});
    }
    std::vector<int> walls(n_, 0);
    for (int k = 0; k < n_; ++k)
      walls[k] = (x_[2 * k] < r_[k]) + (x_[2 * k] + r_[k] > width_) + (x_[2 * k + 1] < r_[k]) +
                 (x_[2 * k + 1] + r_[k] > height_);
    std::vector<char> rattler(n_, 0);
    for (bool removed = true; removed;) {
      removed = false;
      std::vector<int> z(walls);
      for (const auto& [i, j] : touching)
        if (!rattler[i] && !rattler[j]) ++z[i], ++z[j];
      for (int k = 0; k < n_; ++k)
        if (!rattler[k] && z[k] < 3) rattler[k] = 1, removed = true;
    }
    int bonds = 0;
    for (const auto& [i, j] : touching) bonds += !rattler[i] && !rattler[j];
    rep.rattlers = static_cast<int>(std::count(rattler.begin(), rattler.end(), 1));
    const int held = n_ - rep.rattlers;
    rep.contacts_per_grain = held > 0 ? 2.0 * bonds / held : 0;
  }
};

}  // namespace

std::vector<geometry::Grain> jammed_packing(const scene::GrainsOptions& o, JammedReport* report) {
  Jammer j(o.count, o.size_ratio, o.aspect, o.seed);
  const JammedReport rep = j.run();
  if (report) *report = rep;
  return j.grains(o.radius);
}

}  // namespace lagrain::packing

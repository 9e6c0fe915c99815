// lagrain.energies:contact — unilateral contact of two discs:
// E_c = (k/2) max(0, r_i + r_j - |d| - e)^2 with d = g_j - g_i and e = 1e-12 (r_i + r_j) (round-off), on
// (x_i, y_i, x_j, y_j); and Coulomb friction over one increment (friction below), which adds the rotations.
module;
#include <array>
#include <cmath>
export module lagrain.energies:contact;

export namespace lagrain::energies {

using Vec4 = std::array<double, 4>;
using Mat4 = std::array<double, 16>;  // row-major, symmetric

// An overlap up to this times r_i + r_j is round-off of touching (centre differences carry about
// eps times the coordinates): no contact, in the energy, its derivatives and every count alike. The
// law acts on the overlap beyond it, so that force and energy stay continuous where contact begins.
inline constexpr double contact_round_off = 1e-12;

// A grain of a piece that its constraints do not hold, in equilibrium against contacts alone, often
// rests on one at zero force: Newton leaves that overlap within its own tolerance of e, on either side.
// Such a contact holds from a gap of contact_hold (r_i + r_j) on (assembly: stiffness k n n^T without
// force, and a row of the zero modes), so that its piece is not pinned and released at every iteration.
inline constexpr double contact_hold = 1e-8;

// Overlap delta = r_i + r_j - |d|; in contact (active) when delta > e = contact_round_off (r_i + r_j),
// then energy (k/2) (delta - e)^2.
struct ContactEnergy {
  double overlap = 0, energy = 0;
  bool touching = false;  // the overlap is beyond round-off: the law acts
  bool holding = false;   // apart by less than contact_hold (r_i + r_j), or touching: see contact_hold
  bool active() const { return touching; }
};

// Energy, gradient on (x_i, y_i, x_j, y_j) and (when hessian != nullptr) Hessian; zero when apart
// or touching within round-off. With n = d/|d| and p = delta - e: dE/dd = -k p n,
// d2E/dd2 = k n n^T - (k p / |d|) (I - n n^T).
inline ContactEnergy contact(double ri, double rj, double k, double dx, double dy, Vec4* gradient, Mat4* hessian) {
  const double L = std::hypot(dx, dy);
  ContactEnergy out{ri + rj - L, 0};
  if (gradient) gradient->fill(0.0);
  if (hessian) hessian->fill(0.0);
  // Apart, touching within round-off, or coincident centres (no direction).
  const double beyond = out.overlap - contact_round_off * (ri + rj);
  out.holding = out.overlap > -contact_hold * (ri + rj) && L > 0;
  if (!(beyond > 0) || !(L > 0)) return out;
  out.touching = true;
  out.energy = 0.5 * k * beyond * beyond;
  const double nx = dx / L, ny = dy / L;
  const double f = -k * beyond;  // dE/d|d|
  if (gradient) *gradient = {-f * nx, -f * ny, f * nx, f * ny};
  if (!hessian) return out;
  const double t = k * beyond / L;  // the tangential (geometric) stiffness, negative
  const double hxx = k * nx * nx - t * (1 - nx * nx), hyy = k * ny * ny - t * (1 - ny * ny);
  const double hxy = k * nx * ny + t * nx * ny;
  const double h2[4] = {hxx, hxy, hxy, hyy};
  // u = (x_i, y_i, x_j, y_j) -> d = (x_j - x_i, y_j - y_i): signs -, -, +, +.
  constexpr double sg[4] = {-1, -1, 1, 1};
  for (int p = 0; p < 4; ++p)
    for (int q = 0; q < 4; ++q) (*hessian)[p * 4 + q] = sg[p] * sg[q] * h2[(p % 2) * 2 + q % 2];
  return out;
}

// The contact energy's second derivative along v = (v_xi, v_yi, v_xj, v_yj), in strain form as
// energies::curvature: k (n . w)^2 - (k p / |d|) (n x w)^2 with w = v_j - v_i.
inline double contact_curvature(double ri, double rj, double k, double dx, double dy, const Vec4& v) {
  const double L = std::hypot(dx, dy);
  const double beyond = ri + rj - L - contact_round_off * (ri + rj);
  if (!(beyond > 0) || !(L > 0)) return 0;
  const double nx = dx / L, ny = dy / L, wx = v[2] - v[0], wy = v[3] - v[1];
  const double along = nx * wx + ny * wy, across = nx * wy - ny * wx;
  return k * along * along - k * beyond / L * across * across;
}

// The contact Hessian times v in the same strain form: k (n . w) n - (k p / |d|) (n x w) n_perp on d,
// with w = v_j - v_i, as (-, -, +, +) on (x_i, y_i, x_j, y_j).
inline void contact_apply(double ri, double rj, double k, double dx, double dy, const Vec4& v, Vec4& out) {
  out.fill(0.0);
  const double L = std::hypot(dx, dy);
  const double beyond = ri + rj - L - contact_round_off * (ri + rj);
  if (!(beyond > 0) || !(L > 0)) return;
  const double nx = dx / L, ny = dy / L, wx = v[2] - v[0], wy = v[3] - v[1];
  const double along = k * (nx * wx + ny * wy), across = -k * beyond / L * (nx * wy - ny * wx);
  const double hx = along * nx - across * ny, hy = along * ny + across * nx;
  out = {-hx, -hy, hx, hy};
}

// Coulomb friction over one increment of the path (Cundall and Strack's tangential spring): the
// tangential force f_t that j feels along t = (-n_y, n_x), from f_start at the increment's start, where
// the centre difference was d0 and the rotations have since turned by dth_i, dth_j. The contact point
// lies on the line of centres in the middle of the overlap, at rho_i = (r_i - r_j + |d|) / 2 from g_i
// and rho_j = |d| - rho_i from g_j, and the increment's slip of j's material past i's there is
//   s = rho_i (alpha - dth_i) + rho_j (alpha - dth_j),   alpha the angle from d0 to d,
// which a rigid motion of the pair leaves zero exactly. Trial f_start - k_t s: below bound = mu f_n
// it sticks; at or beyond it slips, f_t = bound with the trial's sign, and bound (|trial| - bound) / k_t
// is the work the slip dissipates. The force acts at the contact point: on the unknowns
// (x_i, y_i, x_j, y_j, th_i, th_j) the residual gains -f_t a, a = (-t, t, -rho_i, -rho_j), and the
// matrix stiffness a a^T: k_t sticking, 0 slipping (the increment's tangent with bound and
// direction held: docs/model.md, "Friction"). With `holds`, a trial exactly at the bound (an increment
// that starts there and has not moved) sticks: the same force, stiffness k_t.
struct FrictionForce {
  double ft = 0;           // tangential force on j along t
  bool slipping = false;   // at the bound
  double work = 0;         // dissipated by this increment's slip
  double stiffness = 0;    // k_t sticking, 0 slipping
  std::array<double, 6> a{};  // d(slip) on (x_i, y_i, x_j, y_j, th_i, th_j) at fixed lever arms
  double tilt = 0;            // alpha - (dth_i + dth_j) / 2: d(slip)/dd = t + tilt n
};

inline FrictionForce friction(double ri, double rj, double kt, double bound, double dx, double dy, double dx0,
                              double dy0, double dth_i, double dth_j, double f_start, bool holds = false) {
  FrictionForce out;
  const double L = std::hypot(dx, dy);
  if (!(L > 0)) return out;
  const double nx = dx / L, ny = dy / L, tx = -ny, ty = nx;
  const double alpha = std::atan2(dx0 * dy - dy0 * dx, dx0 * dx + dy0 * dy);
  const double rho_i = 0.5 * (ri - rj + L), rho_j = L - rho_i;
  const double slip = rho_i * (alpha - dth_i) + rho_j * (alpha - dth_j);
  const double trial = f_start - kt * slip;
  out.a = {-tx, -ty, tx, ty, -rho_i, -rho_j};
  out.tilt = alpha - 0.5 * (dth_i + dth_j);
  if (std::abs(trial) < bound || (holds && std::abs(trial) == bound)) {
    out.ft = trial, out.stiffness = kt;
  } else {
    out.ft = std::copysign(bound, trial), out.slipping = true;
    out.work = kt > 0 ? bound * (std::abs(trial) - bound) / kt : 0.0;
  }
  return out;
}

}  // namespace lagrain::energies

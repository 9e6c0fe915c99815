// lagrain.energies implementation: the strains of eqs. (1)-(3) as jets in q = (dx, dy, alpha_i,
// alpha_j), then the energy of eq. (4), its gradient and Hessian mapped to the six unknowns.
module;
#include <array>
#include <cmath>
module lagrain.energies;

namespace lagrain::energies {
namespace {

// Derivatives of one strain measure with respect to q = (dx, dy, alpha_i, alpha_j).
struct Jet {
  double value = 0;
  std::array<double, 4> grad{};
  std::array<double, 16> hess{};  // row-major 4x4
};

// h(d) = (w . d)/|d| for a constant w, with n = d/L: gradient (w - h n)/L and Hessian
// [3 h n n^T - h I - (w n^T + n w^T)] / L^2.
void add_projection(double scale, double wx, double wy, double nx, double ny, double L, double h,
                    bool with_hessian, Jet& out) {
  out.grad[0] += scale * (wx - h * nx) / L;
  out.grad[1] += scale * (wy - h * ny) / L;
  if (!with_hessian) return;
  const double s = scale / (L * L);
  out.hess[0] += s * (3 * h * nx * nx - h - 2 * wx * nx);
  const double off = s * (3 * h * nx * ny - (wx * ny + nx * wy));
  out.hess[1] += off;
  out.hess[4] += off;
  out.hess[5] += s * (3 * h * ny * ny - h - 2 * wy * ny);
}

// The part r_k * cos(beta_k) of eq. (1) and r_k * sin(beta_k) of eq. (3), with
// e = (cos(alpha_k + alpha0), sin(alpha_k + alpha0)) the grain's material direction:
// cos beta = e . n, sin beta = n x e; d/dalpha cos beta = -sin beta, d/dalpha sin beta = cos beta.
struct Side {
  double cosb, sinb;        // cos beta_k, sin beta_k
  double ex, ey;            // e
};

Side side(const PairGeometry& g, double alpha, double nx, double ny) {
  const double ca = std::cos(alpha), sa = std::sin(alpha);
  Side s;
  s.ex = ca * g.n0x - sa * g.n0y;  // addition formulas: no atan2, no wrapping
  s.ey = sa * g.n0x + ca * g.n0y;
  s.cosb = s.ex * nx + s.ey * ny;
  s.sinb = nx * s.ey - ny * s.ex;
  return s;
}

// The stretch dl = L - sum r_k cos beta_k - l0 and the slide dg = sum r_k sin beta_k as jets in q
// (with their Hessians when H).
void strain_jets(const PairGeometry& g, const PairState& st, bool H, Jet& dl, Jet& dg) {
  const double L = std::hypot(st.dx, st.dy);
  const double nx = st.dx / L, ny = st.dy / L;
  const Side s[2] = {side(g, st.alpha_i, nx, ny), side(g, st.alpha_j, nx, ny)};
  const double r[2] = {g.ri, g.rj};
  dl.value = L - g.l0;
  dl.grad[0] = nx;
  dl.grad[1] = ny;
  if (H) {
    dl.hess[0] = (1 - nx * nx) / L;
    dl.hess[1] = dl.hess[4] = -nx * ny / L;
    dl.hess[5] = (1 - ny * ny) / L;
  }
  for (int k2 = 0; k2 < 2; ++k2) {
    const Side& sk = s[k2];
    const int a = 2 + k2;  // index of alpha_k in q
    // cos beta = (e . d)/L: w = e. sin beta = (d x e)/L = (w . d)/L with w = (e_y, -e_x).
    dl.value -= r[k2] * sk.cosb;
    add_projection(-r[k2], sk.ex, sk.ey, nx, ny, L, sk.cosb, H, dl);
    dl.grad[a] += r[k2] * sk.sinb;
    dg.value += r[k2] * sk.sinb;
    add_projection(r[k2], sk.ey, -sk.ex, nx, ny, L, sk.sinb, H, dg);
    dg.grad[a] += r[k2] * sk.cosb;
    if (H) {
      // Mixed d-alpha terms: d/dd of (r sin beta) for dl, of (r cos beta) for dg.
      const double gsx = (sk.ey - sk.sinb * nx) / L, gsy = (-sk.ex - sk.sinb * ny) / L;
      const double gcx = (sk.ex - sk.cosb * nx) / L, gcy = (sk.ey - sk.cosb * ny) / L;
      dl.hess[0 * 4 + a] += r[k2] * gsx;
      dl.hess[1 * 4 + a] += r[k2] * gsy;
      dl.hess[a * 4 + 0] += r[k2] * gsx;
      dl.hess[a * 4 + 1] += r[k2] * gsy;
      dl.hess[a * 4 + a] += r[k2] * sk.cosb;
      dg.hess[0 * 4 + a] += r[k2] * gcx;
      dg.hess[1 * 4 + a] += r[k2] * gcy;
      dg.hess[a * 4 + 0] += r[k2] * gcx;
      dg.hess[a * 4 + 1] += r[k2] * gcy;
      dg.hess[a * 4 + a] -= r[k2] * sk.sinb;
    }
  }
}

}  // namespace

Strains strains(const PairGeometry& g, const PairState& st) {
  const double L = std::hypot(st.dx, st.dy);
  const double nx = st.dx / L, ny = st.dy / L;
  const Side si = side(g, st.alpha_i, nx, ny), sj = side(g, st.alpha_j, nx, ny);
  return {L - g.ri * si.cosb - g.rj * sj.cosb - g.l0, st.alpha_j - st.alpha_i,
          g.ri * si.sinb + g.rj * sj.sinb};
}

PairEnergy energy(const PairGeometry& g, const PairConstants& k, const PairState& s) {
  const Strains e = strains(g, s);
  return {0.5 * k.a * e.stretch * e.stretch, 0.5 * k.b * e.bend * e.bend,
          0.5 * k.c * e.slide * e.slide};
}

PairEnergy evaluate(const PairGeometry& g, const PairConstants& k, const PairState& st,
                    Vec6* gradient, Mat6* hessian) {
  const bool H = hessian != nullptr;
  Jet dl, dg;
  strain_jets(g, st, H, dl, dg);
  const double db = st.alpha_j - st.alpha_i;

  PairEnergy out{0.5 * k.a * dl.value * dl.value, 0.5 * k.b * db * db,
                 0.5 * k.c * dg.value * dg.value};
  if (!gradient && !H) return out;

  // E = sum k_m e_m^2 / 2: gradient sum k_m e_m grad e_m, Hessian sum k_m (grad grad^T + e_m hess).
  std::array<double, 4> g4{};
  std::array<double, 16> h4{};
  for (int p = 0; p < 4; ++p) g4[p] = k.a * dl.value * dl.grad[p] + k.c * dg.value * dg.grad[p];
  g4[2] -= k.b * db;
  g4[3] += k.b * db;
  if (H) {
    for (int p = 0; p < 4; ++p)
      for (int q = 0; q < 4; ++q)
        h4[p * 4 + q] = k.a * (dl.grad[p] * dl.grad[q] + dl.value * dl.hess[p * 4 + q]) +
                        k.c * (dg.grad[p] * dg.grad[q] + dg.value * dg.hess[p * 4 + q]);
    h4[2 * 4 + 2] += k.b;
    h4[3 * 4 + 3] += k.b;
    h4[2 * 4 + 3] -= k.b;
    h4[3 * 4 + 2] -= k.b;
  }
  // q = B u: dx = x_j - x_i, dy = y_j - y_i, alpha_i, alpha_j. Row map: u index -> (q index, sign).
  constexpr int qi[6] = {0, 1, 2, 0, 1, 3};
  constexpr double sg[6] = {-1, -1, 1, 1, 1, 1};
  if (gradient)
    for (int p = 0; p < 6; ++p) (*gradient)[p] = sg[p] * g4[qi[p]];
  if (H)
    for (int p = 0; p < 6; ++p)
      for (int q = 0; q < 6; ++q) (*hessian)[p * 6 + q] = sg[p] * sg[q] * h4[qi[p] * 4 + qi[q]];
  return out;
}

double curvature(const PairGeometry& g, const PairConstants& k, const PairState& st, const Vec6& v) {
  Jet dl, dg;
  strain_jets(g, st, true, dl, dg);
  const std::array<double, 4> q = {v[3] - v[0], v[4] - v[1], v[2], v[5]};  // q = B v
  // k (e'' along q) = k [(grad e . q)^2 + e q^T hess(e) q]
  const auto along = [&](const Jet& e) {
    double slope = 0, bend = 0;
    for (int p = 0; p < 4; ++p) {
      slope += e.grad[p] * q[p];
      for (int r = 0; r < 4; ++r) bend += q[p] * e.hess[p * 4 + r] * q[r];
    }
    return slope * slope + e.value * bend;
  };
  const double turn = q[3] - q[2];
  return k.a * along(dl) + k.b * turn * turn + k.c * along(dg);
}

void apply(const PairGeometry& g, const PairConstants& k, const PairState& st, const Vec6& v, Vec6& out) {
  Jet dl, dg;
  strain_jets(g, st, true, dl, dg);
  const std::array<double, 4> q = {v[3] - v[0], v[4] - v[1], v[2], v[5]};  // q = B v
  std::array<double, 4> h{};  // h4 q as sum k_m [(grad e_m . q) grad e_m + e_m hess(e_m) q]
  const auto add = [&](double km, const Jet& e) {
    double slope = 0;
    for (int p = 0; p < 4; ++p) slope += e.grad[p] * q[p];
    for (int p = 0; p < 4; ++p) {
      double bend = 0;
      for (int r = 0; r < 4; ++r) bend += e.hess[p * 4 + r] * q[r];
      h[p] += km * (slope * e.grad[p] + e.value * bend);
    }
  };
  add(k.a, dl);
  add(k.c, dg);
  const double turn = k.b * (q[3] - q[2]);
  h[2] -= turn;
  h[3] += turn;
  constexpr int qi[6] = {0, 1, 2, 0, 1, 3};  // B^T h, as evaluate maps the gradient
  constexpr double sg[6] = {-1, -1, 1, 1, 1, 1};
  for (int p = 0; p < 6; ++p) out[p] = sg[p] * h[qi[p]];
}

}  // namespace lagrain::energies

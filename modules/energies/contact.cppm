// lagrain.energies:contact — frictionless unilateral contact of two discs:
// E_c = (k/2) max(0, r_i + r_j - |d|)^2 with d = g_j - g_i. Rotations do not enter (no friction:
// a frictional law would make the path history-dependent), so the law acts on (x_i, y_i, x_j, y_j).
module;
#include <array>
#include <cmath>
export module lagrain.energies:contact;

export namespace lagrain::energies {

using Vec4 = std::array<double, 4>;
using Mat4 = std::array<double, 16>;  // row-major, symmetric

// Overlap delta = r_i + r_j - |d| (> 0: in contact), energy (k/2) delta^2 when delta > 0.
struct ContactEnergy {
  double overlap = 0, energy = 0;
  bool active() const { return overlap > 0; }
};

// Energy, gradient on (x_i, y_i, x_j, y_j) and (when hessian != nullptr) Hessian; zero when apart.
// With n = d/|d|: dE/dd = -k delta n, d2E/dd2 = k n n^T - (k delta / |d|) (I - n n^T).
inline ContactEnergy contact(double ri, double rj, double k, double dx, double dy, Vec4* gradient, Mat4* hessian) {
  const double L = std::hypot(dx, dy);
  ContactEnergy out{ri + rj - L, 0};
  if (gradient) gradient->fill(0.0);
  if (hessian) hessian->fill(0.0);
  if (!(out.overlap > 0) || !(L > 0)) return out;  // apart (or coincident centres: no direction)
  out.energy = 0.5 * k * out.overlap * out.overlap;
  const double nx = dx / L, ny = dy / L;
  const double f = -k * out.overlap;  // dE/d|d|
  if (gradient) *gradient = {-f * nx, -f * ny, f * nx, f * ny};
  if (!hessian) return out;
  const double t = k * out.overlap / L;  // the tangential (geometric) stiffness, negative
  const double hxx = k * nx * nx - t * (1 - nx * nx), hyy = k * ny * ny - t * (1 - ny * ny);
  const double hxy = k * nx * ny + t * nx * ny;
  const double h2[4] = {hxx, hxy, hxy, hyy};
  // u = (x_i, y_i, x_j, y_j) -> d = (x_j - x_i, y_j - y_i): signs -, -, +, +.
  constexpr double sg[4] = {-1, -1, 1, 1};
  for (int p = 0; p < 4; ++p)
    for (int q = 0; q < 4; ++q) (*hessian)[p * 4 + q] = sg[p] * sg[q] * h2[(p % 2) * 2 + q % 2];
  return out;
}

}  // namespace lagrain::energies

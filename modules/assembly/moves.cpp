// Contacts along a straight move of all grains from u0 to u1, for the path's step control: where the
// active set first changes (a descent's line search) and how close two unbonded grains come (a step
// that would pass one grain through another).
module;
#include <algorithm>
#include <array>
#include <cmath>
#include <vector>
module lagrain.assembly;

namespace lagrain::assembly {

double first_contact_change(const Model& m, const std::vector<double>& u0, const std::vector<double>& u1) {
  if (!m.contact) return 1;
  // Pairs that touch anywhere on the move are within r_i + r_j + D of each other at its midpoint.
  double D = 0;
  std::vector<double> mid(u0.size());
  for (std::size_t k = 0; 3 * k + 1 < u0.size(); ++k) {
    D = std::max(D, std::hypot(u1[3 * k] - u0[3 * k], u1[3 * k + 1] - u0[3 * k + 1]));
    mid[3 * k] = 0.5 * (u0[3 * k] + u1[3 * k]), mid[3 * k + 1] = 0.5 * (u0[3 * k + 1] + u1[3 * k + 1]);
  }
  std::vector<std::array<int, 3>> near;
  if (!near_pairs(m, mid, 0.5 * D, 0, near, m.intact)) return 1;
  double first = 1;
  for (const auto& c : near) {
    const auto d0 = difference(m, c[0], c[1], u0), d1 = difference(m, c[0], c[1], u1);
    // Active while |d| < s (energies::contact): the roots of |d0 + t w|^2 = s^2 in (0, 1).
    const double s = (m.grains[c[0]].radius + m.grains[c[1]].radius) * (1 - energies::contact_round_off);
    const double wx = d1[0] - d0[0], wy = d1[1] - d0[1];
    const double A = wx * wx + wy * wy, B = d0[0] * wx + d0[1] * wy, C = d0[0] * d0[0] + d0[1] * d0[1] - s * s;
    const double disc = B * B - A * C;
    if (!(A > 0) || !(disc >= 0)) continue;
    for (const double t : {(-B - std::sqrt(disc)) / A, (-B + std::sqrt(disc)) / A})
      if (t > 0 && t < first) first = t;
  }
  return first;
}

double closest_approach(const Model& m, const std::vector<double>& u0, const std::vector<double>& u1) {
  // Each centre stays within D/2 of its midpoint position, so pairs that come within r_i + r_j
  // are within r_i + r_j + D there. D is the largest motion of any grain, so a sheared membrane
  // whose top row moves by 30 radii would search 30 radii around every grain (10^6 grains: 23 GiB).
  // Tighter for the same step: with the motion d_k = A p_k + b + e_k split into an affine part (any
  // A, b; least squares keeps e small) and a rest |e_k| <= E, two grains approach by at most
  // |A| |p_i - p_j| / 2 + E about the midpoints p, so only pairs with |p_i - p_j| <= (r_i + r_j + E) /
  // (1 - |A| / 2) can touch during the step.
  const std::size_t n = m.grains.size();
  double D = 0;
  std::vector<double> mid(u0.size());
  double cx = 0, cy = 0, bx = 0, by = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const double dx = u1[3 * k] - u0[3 * k], dy = u1[3 * k + 1] - u0[3 * k + 1];
    D = std::max(D, dx * dx + dy * dy);  // squared until the end: hypot is slow, and this runs every step
    mid[3 * k] = 0.5 * (u0[3 * k] + u1[3 * k]), mid[3 * k + 1] = 0.5 * (u0[3 * k + 1] + u1[3 * k + 1]);
    cx += m.grains[k].x + mid[3 * k], cy += m.grains[k].y + mid[3 * k + 1], bx += dx, by += dy;
  }
  D = std::sqrt(D);
  if (n > 0) cx /= n, cy /= n, bx /= n, by /= n;
  double sxx = 0, sxy = 0, syy = 0, dxx = 0, dxy = 0, dyx = 0, dyy = 0;  // covariances about the centroid
  for (std::size_t k = 0; k < n; ++k) {
    const double px = m.grains[k].x + mid[3 * k] - cx, py = m.grains[k].y + mid[3 * k + 1] - cy;
    const double dx = u1[3 * k] - u0[3 * k] - bx, dy = u1[3 * k + 1] - u0[3 * k + 1] - by;
    sxx += px * px, sxy += px * py, syy += py * py;
    dxx += dx * px, dxy += dx * py, dyx += dy * px, dyy += dy * py;
  }
  const double det = sxx * syy - sxy * sxy;
  double a11 = 0, a12 = 0, a21 = 0, a22 = 0;  // A = (sum d p^T)(sum p p^T)^-1; 0 for a collinear packing
  if (det > 1e-12 * (sxx * syy) && det > 0) {
    a11 = (dxx * syy - dxy * sxy) / det, a12 = (dxy * sxx - dxx * sxy) / det;
    a21 = (dyx * syy - dyy * sxy) / det, a22 = (dyy * sxx - dyx * sxy) / det;
  }
  double E = 0, rmax = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const double px = m.grains[k].x + mid[3 * k] - cx, py = m.grains[k].y + mid[3 * k + 1] - cy;
    const double ex = u1[3 * k] - u0[3 * k] - bx - (a11 * px + a12 * py);
    const double ey = u1[3 * k + 1] - u0[3 * k + 1] - by - (a21 * px + a22 * py);
    E = std::max(E, ex * ex + ey * ey), rmax = std::max(rmax, m.grains[k].radius);
  }
  E = std::sqrt(E);
  const double t = a11 * a11 + a12 * a12 + a21 * a21 + a22 * a22, dt = a11 * a22 - a12 * a21;
  const double half = 0.5 * std::sqrt(0.5 * (t + std::sqrt(std::max(0.0, t * t - 4 * dt * dt))));  // |A| / 2
  // near_pairs with radii grown by g and relative reach rho finds |p_i - p_j| <= (r_i + r_j + 2 g)(1 + rho).
  double grow = 0.5 * D, reach = 0;
  if (std::isfinite(E) && half < 0.5 && (2 * rmax + E) / (1 - half) < 2 * rmax + D)
    grow = 0.5 * E, reach = half / (1 - half);
  std::vector<std::array<int, 3>> near;
  if (!std::isfinite(D) || !near_pairs(m, mid, grow, reach, near, m.intact)) return 0;
  double closest = INFINITY;
  for (const auto& c : near) {
    const auto a = difference(m, c[0], c[1], u0), b = difference(m, c[0], c[1], u1);
    const double ex = b[0] - a[0], ey = b[1] - a[1], ee = ex * ex + ey * ey;
    const double t = ee > 0 ? std::clamp(-(a[0] * ex + a[1] * ey) / ee, 0.0, 1.0) : 0.0;
    closest = std::min(closest, std::hypot(a[0] + t * ex, a[1] + t * ey) /
                                    (m.grains[c[0]].radius + m.grains[c[1]].radius));
  }
  return closest;
}

}  // namespace lagrain::assembly

// lagrain.energies — the grain-pair law of eqs. (1)-(4): strain measures, energy, exact gradient
// and Hessian with respect to u = (x_i, y_i, alpha_i, x_j, y_j, alpha_j).
// Pure arithmetic, no allocation: called once per pair per Newton iteration. The derivation lives in
// energies.cpp.
module;
#include <array>
export module lagrain.energies;
export import :contact;  // the contact law of grains no intact pair joins

export namespace lagrain::energies {

// What a pair knows of its reference configuration.
struct PairGeometry {
  double ri = 0, rj = 0;      // radii
  double n0x = 1, n0y = 0;    // unit vector (G_j - G_i)/|G_j - G_i|, i.e. (cos alpha0, sin alpha0)
  double l0 = 0;              // reference gap |G_j - G_i| - r_i - r_j (zero for touching grains)
  double d0x = 0, d0y = 0;    // G_j - G_i itself: current differences are formed from it (see assembly)
};

struct PairConstants {
  double a = 0, b = 0, c = 0;  // stretching, bending, sliding
};

// Current kinematics of the two grains: centre difference d = g_j - g_i and rotations.
struct PairState {
  double dx = 0, dy = 0, alpha_i = 0, alpha_j = 0;
};

struct Strains {
  double stretch = 0, bend = 0, slide = 0;  // dl, db, dg
};

struct PairEnergy {
  double stretch = 0, bend = 0, slide = 0;  // the three parts of eq. (4)
  double total() const { return stretch + bend + slide; }
};

using Vec6 = std::array<double, 6>;
using Mat6 = std::array<double, 36>;  // row-major, symmetric

Strains strains(const PairGeometry& g, const PairState& s);
PairEnergy energy(const PairGeometry& g, const PairConstants& k, const PairState& s);
// Energy, gradient and (when hessian != nullptr) Hessian in one pass.
PairEnergy evaluate(const PairGeometry& g, const PairConstants& k, const PairState& s,
                    Vec6* gradient, Mat6* hessian);
// v^T H v, the energy's second derivative along v, in strain form: sum k_m [(grad e_m . v)^2 +
// e_m v^T hess(e_m) v]. Unlike v^T (H v) it forms no terms of size a |v|^2 that cancel: along a nearly
// inextensible mode (a, c >> b) it is exact to round-off of its own size, not of a's.
double curvature(const PairGeometry& g, const PairConstants& k, const PairState& s, const Vec6& v);
// H v in the same strain form: its round-off lies along the stiff strains' gradients, which K_ff^-1
// maps to almost nothing, where the round-off of the matrix product reaches the soft modes.
void apply(const PairGeometry& g, const PairConstants& k, const PairState& s, const Vec6& v, Vec6& out);

}  // namespace lagrain::energies

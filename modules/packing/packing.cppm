// lagrain.packing — packings the program makes itself: lattice = "jammed", a bidisperse packing at
// its jamming point between four walls, made with the program's own contact law (energies) and its
// own Newton minimiser (linalg's sparse Cholesky); after geometry in the data flow, before assembly.
module;
#include <vector>
export module lagrain.packing;
import lagrain.scene;
import lagrain.geometry;

export namespace lagrain::packing {

// What the generator reached.
struct JammedReport {
  double packing_fraction = 0;    // of the written packing, the walls as its box
  double contacts_per_grain = 0;  // grain-grain contacts per grain that is not a rattler, at jamming
  int rattlers = 0;               // grains with fewer than three contacts (walls count), recursively
  int minimisations = 0;          // Newton minimisations of the bisection, and their iterations
  int iterations = 0;
};

// The packing of `options` (lattice = "jammed": count, radius, size_ratio, aspect, seed): grain k is
// large when k is odd; the walls are x = 0, y = 0 and the packing's extent. Same options, same bits.
std::vector<geometry::Grain> jammed_packing(const scene::GrainsOptions& options, JammedReport* report = nullptr);

}  // namespace lagrain::packing

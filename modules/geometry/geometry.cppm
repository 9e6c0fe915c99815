// lagrain.geometry — the reference packing: grain centres and radii, the interacting pairs
// (found in O(n) with a cell grid) and the grain selections that constraints and loads name.
module;
#include <cstddef>
#include <filesystem>
#include <vector>
export module lagrain.geometry;
import lagrain.scene;

export namespace lagrain::geometry {

struct Grain {
  double x = 0.0, y = 0.0, radius = 0.0;  // reference centre G_k and radius r_k
};

struct Pair {
  int i = 0, j = 0;                       // i < j
};

// Grains of the lattice (ids j*nx+i), of the packing file (ids in row order); lattice = "jammed" is lagrain.packing's.
// Throws scene::SceneError naming the file and row on a bad packing file.
std::vector<Grain> build_grains(const scene::GrainsOptions& options);

// Pairs i<j with |G_j-G_i| <= (r_i+r_j)(1+tolerance), sorted by (i, j). Cell grid: O(n); on two
// threads when asked and there are at least kParallelPairs grains (the same list).
constexpr int kParallelPairs = 100000;
std::vector<Pair> find_pairs(const std::vector<Grain>& grains, double contact_tolerance, int threads = 1);

// Ids of the selected grains, ascending. Throws scene::SceneError (naming the selection's line)
// when the selection is empty or names an id that does not exist.
// With wall_gap >= 0 (a packing made between walls), bottom/top/left/right are the grains against
// that wall: their surface within wall_gap (r_k + r_k) of the packing's extent.
std::vector<int> select(const std::vector<Grain>& grains, const scene::Selection& selection,
                        const std::filesystem::path& scene_file, double wall_gap = -1);

}  // namespace lagrain::geometry

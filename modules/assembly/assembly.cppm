// lagrain.assembly — from a scene to the discrete problem, and its numeric assembly.
// Model: grains, pairs with their constants, the free/prescribed split of the 3n components and
// the loads. Assembler: the sparsity of K_ff built once; residual, K_ff, dr/dlambda = K_fp ubar - f
// and reactions assembled in parallel over colours of pairs that share no grain (race-free and
// bitwise independent of the thread count), with no allocation per call.
module;
#include <array>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>
export module lagrain.assembly;
import lagrain.scene;
import lagrain.geometry;
import lagrain.packing;
import lagrain.energies;
import lagrain.linalg;

export namespace lagrain::assembly {

// Component c of grain k is unknown 3k + c.
enum Component : int { x = 0, y = 1, rotation = 2 };
inline constexpr const char* component_name(int c) { return c == 0 ? "x" : c == 1 ? "y" : "rotation"; }

// Failure thresholds of one pair (infinite: the criterion is off).
struct PairLimits {
  double stretch = INFINITY, slide = INFINITY, bend = INFINITY, energy = INFINITY;
};

struct Model {
  std::vector<geometry::Grain> grains;
  std::vector<geometry::Pair> pairs;
  std::vector<energies::PairGeometry> geometry;    // per pair
  std::vector<energies::PairConstants> constants;  // per pair, after scatter
  std::vector<int> free_index;       // per unknown: its index among the free ones, or -1
  std::vector<int> free_dofs;        // free index -> unknown
  std::vector<int> prescribed_dofs;  // prescribed unknowns, ascending
  std::vector<double> ubar;          // per prescribed unknown: u_p = u0 + lambda * ubar
  std::vector<double> u0;            // per prescribed unknown: its value at lambda = 0 (frozen grains)
  std::vector<PairLimits> limits;    // per pair, after scatter; empty when nothing can fail
  bool stretch_both_signs = false;   // compression reaching the stretch threshold breaks too
  std::vector<double> load;          // per unknown: external load per unit lambda
  // Contact (contact.cpp) acts between any two grains no intact pair joins: never bonded or failed.
  std::vector<char> intact;          // per pair: not failed (the continuation clears it on failure)
  bool contact = true;               // [contact] enabled
  double contact_stiffness = 1;      // k of (k/2) overlap^2
  double friction = 0;               // [contact] friction: Coulomb's mu (0: frictionless, no history)
  double tangential_stiffness = 1;   // [contact] tangential_stiffness: k_t of a sticking contact
  double length_scale = 1;           // mean radius: weighs rotations in norms
  double force_scale = 1;            // 1e-3 max(a, c, b/r^2) r sqrt(free): a force of a strain of
                                     // r/1000 on every free component; the convergence test's floor
  scene::Loose loose = scene::Loose::refuse;  // [grains] loose: what check_support does with loose pieces
  std::vector<int> dropped;          // loose = "drop": ids (before the drop) of the grains removed
  packing::JammedReport jammed;      // lattice = "jammed": what the generator reached (minimisations 0: not one)
  int dofs() const { return static_cast<int>(free_index.size()); }
  int free() const { return static_cast<int>(free_dofs.size()); }
  bool loaded() const;               // any non-zero load
};

// Builds the model a scene describes; throws scene::SceneError for contradictory or empty input.
Model build_model(const scene::Scene& scene);

// Throws scene::SceneError when the model cannot be solved: a loose grain (with loose = "refuse"; else
// one that carries a load), a cluster free to move rigidly that its constraints were meant to hold, or
// a solve larger than the machine's memory. O(n); build_model calls it last.
void check_support(const Model& model, const std::filesystem::path& scene_file);

// Everything one evaluation at (u, lambda) produces.
struct Evaluation {
  double stretch = 0, bend = 0, slide = 0;  // energy parts
  double contact = 0;              // contact energy
  int contacts = 0;                // active contacts (overlap beyond round-off, see Contact)
  std::vector<double> residual;    // r_f = dE/du_f - lambda f_f
  std::vector<double> dr_dlambda;  // K_fp ubar - f_f (with the matrix only)
  std::vector<double> reactions;   // s_p = dE/du_p, per prescribed unknown
  double reaction = 0;             // R = sum_p s_p ubar_p
  double residual_norm = 0, reference_norm = 0;  // |r_f| and max(|s_p|, |lambda f|, force_scale)
  // Friction (Model::friction > 0): what this increment's slip dissipates, the sum from the path's start
  // through this state, and the contacts at the bound. `contact` holds the tangential springs' energy too.
  double friction_work = 0, dissipated = 0;
  int slipping = 0;
  double energy() const { return stretch + bend + slide + contact; }
  double relative_residual() const { return residual_norm / reference_norm; }
};

// Two grains in contact: i < j, overlap r_i + r_j - |g_j - g_i| > energies::contact_round_off (r_i + r_j)
// (closer is touching within round-off: no force, no stiffness, not counted).
struct Contact {
  int i = 0, j = 0;
  double overlap = 0, energy = 0;
  double fx = 0, fy = 0;  // the force i exerts on j: minus the law's gradient on g_j, plus friction's
  double nx = 0, ny = 0;  // n: the line of centres from g_i to g_j, unit
  double fn = 0;          // the normal law's force, k (overlap - round-off)
  double ft = 0;          // friction: the tangential part, along t = (-n_y, n_x)
  bool slipping = false;  // friction: at the Coulomb bound
};

// The tangential state of a frictional contact at an equilibrium (energies::friction): its tangential
// force and the centre difference and rotations it was reached at, from which the next increment's
// slip counts. A path's history: the states the path passed determine it, not the configuration.
struct Friction {
  int i = 0, j = 0;  // i < j
  double ft = 0;     // force on j along t
  double dx = 0, dy = 0, rot_i = 0, rot_j = 0;
  bool slipping = false;
  // At the bound where its increment starts, it sticks until it slips on: the same force, K_ff its
  // spring (the kink's stiffer side). Set only by a damped descent, for a contact whose slip one of its
  // refused steps reversed, and kept through the descent's later increments; never path state.
  bool holds = false;
};
struct FrictionState {
  std::vector<Friction> contacts;  // every active contact, sorted by (i, j)
  double dissipated = 0;           // the frictional work from the path's start
  std::vector<double> u;           // all unknowns at the state: a contact that closes in the next
                                   // increment starts from f_t = 0 at the centres and turns of here
};

// Contact candidates are the grain pairs no intact pair joins with |d| <= (r_i + r_j)(1 + candidate_reach);
// the pattern of K_ff holds those within pattern_reach when it grows, so that it grows rarely.
inline constexpr double candidate_reach = 0.125, pattern_reach = 0.25;
// A step along which two such grains come closer than this times r_i + r_j is cut back (a jump past).
inline constexpr double closest_allowed = 0.8;

// Grain pairs (i < j, sorted) no intact pair joins with |d| <= (r_i + r_j)(1 + reach) at u: a cell
// grid on the current centres, O(n). Empty when the centres are not finite or two coincide.
std::vector<std::array<int, 2>> contact_candidates(const Model& model, const std::vector<double>& u, double reach);
// The active contacts at u (as the energy, K_ff and path.csv's `contacts` count them), sorted by
// (i, j); the second form with the intact flags of another moment (per pair; empty: all intact).
std::vector<Contact> active_contacts(const Model& model, const std::vector<double>& u);
std::vector<Contact> active_contacts(const Model& model, const std::vector<double>& u, const std::vector<char>& intact);
// With the tangential forces of a state's friction (null: none) added to each contact's force.
std::vector<Contact> active_contacts(const Model& model, const std::vector<double>& u, const std::vector<char>& intact,
                                     const FrictionState* friction);
// The smallest |d| / (r_i + r_j) over grains no intact pair joins along the straight motion from
// u0 to u1 (infinity when none come near): a grain that jumps past another shows here.
double closest_approach(const Model& model, const std::vector<double>& u0, const std::vector<double>& u1);
// The fraction t in (0, 1] of the straight motion from u0 to u1 at which the first two grains no
// intact pair joins start or stop being in contact (the active set's first kink); 1 when none do.
double first_contact_change(const Model& model, const std::vector<double>& u0, const std::vector<double>& u1);

// Why a component is pinned (docs/model.md, "Zero modes").
enum class PinCause : char {
  rotation,  // the rotation of a grain without bonds: frictionless contact exerts no torque
  rattler,   // a rigid motion of a piece (a grain, or grains held together by bonds) that nothing touches
  floppy,    // a rigid motion of a piece whose contacts do not fix it (one contact, contacts on a line)
};
inline constexpr const char* pin_cause_name(PinCause c) {
  return c == PinCause::rotation ? "rotation" : c == PinCause::rattler ? "rattler" : "floppy";
}

// The zero modes of a state, found from the bonds, the active contacts and the prescribed
// components (zero_modes.cpp): the fewest free components whose pinning leaves K_ff regular and
// changes no equilibrium. Pieces held by their constraints are never looked at again.
class ZeroModes {
 public:
  // At u with these active contacts (i < j); the pieces follow the model's pairs that still hold.
  // strict (per grain, read at each piece's root; empty: none): pieces whose rows count to round-off.
  // sticks (per contact; empty: none): a sticking frictional contact holds its tangent too.
  void find(const Model& model, const std::vector<double>& u, const std::vector<std::array<int, 2>>& contacts,
            const std::vector<char>& strict = {}, const std::vector<char>& sticks = {});
  int piece(int grain) const { return cluster_[grain]; }
  // Per grain: whether its piece is one the prescribed components alone do not hold (a rattler, a
  // grain or cluster cut loose by failures), whose contacts hold from energies::contact_hold on.
  const std::vector<char>& loose_grains(const Model& model) { clusters(model); return loose_grain_; }
  const std::vector<int>& dofs() const { return dofs_; }  // unknowns, ascending
  const std::vector<PinCause>& causes() const { return causes_; }
 private:
  void clusters(const Model& model);  // the pieces, again only when the holding pairs changed
  std::vector<char> holds_;                  // per pair, as the pieces were last found
  std::vector<int> cluster_;                 // per grain: its piece (the smallest id in it)
  std::vector<std::vector<int>> members_;    // per piece root: its grains
  std::vector<int> loose_;                   // pieces not held by their prescribed components alone
  std::vector<char> loose_grain_;            // per grain: in one of loose_
  std::vector<std::array<double, 2>> centroid_;
  std::vector<int> dofs_;
  std::vector<PinCause> causes_;
  std::array<double, 3> row(const Model& m, int dof, const std::vector<double>* u) const;
  void centre(const Model& m, int piece, const std::vector<double>* u);
  int prescribed_rank(const Model& m, int piece, const std::vector<double>* u);
};

// The assembly's parallel loops (docs/performance.md, Threads).
struct AssemblerOptions {
  int parallel_min_pairs = 50000;  // fewer pairs are assembled on one thread: the barriers between
                                   // colours cost more than they save (measured: docs/performance.md)
  int chunk = 256;                 // pairs a thread takes at a time
};

class Assembler {
 public:
  explicit Assembler(const Model& model, AssemblerOptions options = {});
  // u: all 3n unknowns (prescribed ones already set to lambda * ubar). With want_matrix, also
  // assembles K_ff into matrix() and dr_dlambda.
  void evaluate(const std::vector<double>& u, double lambda, bool want_matrix, Evaluation& out);
  // Friction: the state the increment starts from (null: none, every contact frictionless), read by
  // every evaluate until set again; and the state the last evaluate reached (its u left empty: the
  // caller's), which is the next increment's start if that evaluation is kept.
  void set_friction(const FrictionState* start) { friction_start_ = start; }
  const FrictionState& friction_state() const { return friction_now_; }
  // The part of the residual's Jacobian that K_ff, being symmetric, leaves out: per frictional contact,
  // rank-one terms u v^T on free indices (-1: prescribed): a slipping force mu f_n grows with the normal
  // force, a sticking one with the slip's tilt term, and f_t turns with t and its lever arms
  // (docs/model.md, "Friction"). GMRES applies them all; a direct update adds the slipping ones by
  // Sherman-Morrison-Woodbury (linear.cpp).
  struct Coupling {
    std::array<int, 6> rows;
    std::array<double, 6> u;
    std::array<int, 4> cols;
    std::array<double, 4> v;
    bool slipping;
  };
  const std::vector<Coupling>& couplings() const { return couplings_; }
  const linalg::SymmetricMatrix& matrix() const { return matrix_; }
  // v^T K_ff v at u for v on the free unknowns, pair by pair in strain form (energies::curvature):
  // the Rayleigh quotient of a near-null mode to round-off of its own size, where v^T (K_ff v) has
  // round-off of a |v|^2. Contacts are the candidates of the last evaluate.
  double curvature(const std::vector<double>& u, const std::vector<double>& v) const;
  // K_ff v at u in the same strain form (energies::apply), on the free unknowns.
  void apply(const std::vector<double>& u, const std::vector<double>& v, std::vector<double>& out) const;
  const Model& model() const { return model_; }
  // The zero modes pinned at the last evaluation (docs/model.md, "Zero modes"): free indices, ascending, and
  // why; their rows and columns of K_ff are those of a spring of the pairs' stiffness, their residual
  // and dr/dlambda zero. pin_version() changes whenever the set does.
  const std::vector<int>& pinned() const { return pinned_; }
  const std::vector<char>& pinned_mask() const { return is_pinned_; }  // per free unknown: 1 if pinned
  const std::vector<PinCause>& pin_causes() const { return zero_.causes(); }
  const std::vector<int>& pinned_dofs() const { return zero_.dofs(); }
  int pin_version() const { return pin_version_; }
  // Pinned components may carry at most this times the residual's reference force: beyond, their piece's
  // rows are counted to round-off and pinned again (the path's tolerance / 10: set by the tracer).
  void set_pin_tolerance(double t) { pin_tolerance_ = t; }
  // A hash of the active contacts and the pinned components of the last evaluation: equal sets, equal hashes.
  std::uint64_t contact_signature() const { return signature_; }
  int colours() const { return static_cast<int>(colour_start_.size()) - 1; }
  // Per-pair energies of the last evaluation (for colouring and output).
  const std::vector<energies::PairEnergy>& pair_energies() const { return pair_energy_; }
  // Sparsity patterns of K_ff built so far: 1, plus one per growth for new contact candidates (a
  // solver analyses again when this changes).
  int patterns() const { return patterns_; }
  // The contact pairs the pattern holds beyond the interactions (i, j flattened): a checkpoint keeps
  // them so that a resumed run factorises the same pattern; hold_contacts makes them the pattern's.
  std::vector<int> pattern_contacts() const;
  void hold_contacts(const std::vector<int>& flat);

 private:
  const Model& model_;
  AssemblerOptions options_;
  linalg::SymmetricMatrix matrix_;
  std::vector<int> order_;               // pairs sorted by colour
  std::vector<int> colour_start_;        // order_[colour_start_[c] .. colour_start_[c+1]) share no grain
  std::vector<std::array<int, 21>> slot_;  // per pair: value index of each upper local entry, or -1
  std::vector<energies::PairEnergy> pair_energy_;
  std::vector<double> force_;            // dE/du on all unknowns
  std::vector<double> ubar_full_;        // ubar on all unknowns (0 on free ones)
  std::vector<double> kfp_ubar_;         // K_fp ubar on all unknowns
  // Contact (contact.cpp): candidates of the current evaluation and the pairs the pattern holds.
  std::vector<std::array<int, 3>> candidates_;  // i, j, and the failed pair joining them or -1
  std::vector<std::array<int, 2>> held_;        // contact pairs (not pairs) the pattern holds, sorted
  int patterns_ = 0;
  // Zero modes (zero_modes.cpp): the active contacts of the last evaluation, the pins found there.
  ZeroModes zero_;
  std::vector<std::array<int, 2>> active_;   // with those that hold without force (energies::contact_hold)
  std::vector<std::array<int, 2>> holding_;  // those of active_ that hold without force
  std::vector<int> pinned_;
  std::vector<char> is_pinned_;          // per free unknown
  std::vector<double> pin_stiffness_;    // per free unknown: the pinned row's diagonal
  int pin_version_ = 0;
  std::uint64_t signature_ = 0;
  double pin_tolerance_ = 0;
  void pin(const std::vector<double>& u, Evaluation& out, bool want_matrix);
  void build_pattern();                  // K_ff's pattern and the pairs' slots, from pairs + pattern_contacts_
  bool detect(const std::vector<double>& u);  // candidates_ at u, growing the pattern; false if not finite
  // Verlet's skin: the unknowns and intact flags of the last detection, and how far (candidate_reach
  // times the smallest radius) a grain may move from there before the candidates must be found again.
  std::vector<double> detected_at_;
  std::vector<char> detected_intact_;
  double skin_ = INFINITY;
  bool within_skin(const std::vector<double>& u) const;
  void add_contacts(const std::vector<double>& u, bool want_matrix, Evaluation& out);
  // Friction: the start of the increment, the state reached, and per sticking contact (i, j, its
  // stiffness) with its direction a (energies::FrictionForce) for curvature and apply.
  const FrictionState* friction_start_ = nullptr;
  FrictionState friction_now_;
  struct TangentRow {
    int i, j;
    double stiffness;
    std::array<double, 6> a;
  };
  std::vector<TangentRow> tangent_rows_;
  std::vector<Coupling> couplings_;
  std::vector<char> sticks_;  // per active_ contact
  void scatter(const int* dof, int n, const double* H);  // an n x n block into K_ff and K_fp ubar
  double contact_curvature(const std::vector<double>& u, const std::vector<double>& v) const;  // v on all unknowns
  void add_contact_apply(const std::vector<double>& u, const std::vector<double>& v, std::vector<double>& sum) const;
};

// The kinematics of pair p at the unknowns u: the centre difference as (G_j - G_i) + (u_j - u_i),
// never as (G_j + u_j) - (G_i + u_i), whose round-off grows with the distance from the origin
// (eps |G| per pair: a floor of about 1e-12 on the residual of a 100 x 100 membrane).
energies::PairState pair_state(const Model& model, std::size_t p, const std::vector<double>& u);

// The prescribed unknowns at lambda: u_p = u0_p + lambda * ubar_p, written into u.
void apply_prescribed(const Model& model, double lambda, std::vector<double>& u);

// The clusters of the interaction graph (pairs with active[p]) and, for those whose rigid-body
// motions the prescribed components do not all hold, the fewest free components that would: for
// each missing mode, one component of the grain nearest the cluster's centroid. With u, the active
// contacts there hold too: a contact of a cluster with a held one holds its motion along the normal,
// and a cluster so held in all three modes holds others in turn (rotations of single grains never are:
// the contact is frictionless).
// The piece of each grain (the smallest id in it): the components of the pairs with joined[p].
std::vector<int> piece_roots(const Model& model, const std::vector<char>& joined);
struct Support {
  std::vector<int> cluster;  // per grain: its cluster (the smallest grain id in it)
  std::vector<int> pins;     // free unknowns to prescribe, ascending
};
Support rigid_support(const Model& model, const std::vector<char>& active, const std::vector<double>* u = nullptr);

// Sets the prescribed unknowns (ascending) with their ubar and u0; the free ones follow from them.
void set_prescribed(Model& model, std::vector<int> dofs, std::vector<double> ubar, std::vector<double> u0);

// Makes these free unknowns prescribed at their values in u (u0 = u, ubar = 0): a cluster cut loose
// is held where it is without stressing it.
void freeze(Model& model, const std::vector<int>& dofs, const std::vector<double>& u);

}  // namespace lagrain::assembly

// Within the module (contact.cpp, moves.cpp): the contact search on current centres.
namespace lagrain::assembly {
// Grain pairs with |c_j - c_i| <= (r_i + r_j + 2 grow)(1 + reach) at the centres c = G + u (i, j and the
// index of the pair joining them or -1), without the intact pairs (`intact`, per pair; empty: all).
// False when a centre is not finite or two coincide.
bool near_pairs(const Model& m, const std::vector<double>& u, double grow, double reach,
                std::vector<std::array<int, 3>>& out, const std::vector<char>& intact);
// The centre difference g_j - g_i as (G_j - G_i) + (u_j - u_i), as for pairs (round-off).
std::array<double, 2> difference(const Model& m, int i, int j, const std::vector<double>& u);
// Threads for geometry::find_pairs over n grains: the free cores from kParallelPairs up; below, one
// without reading the machine's load (the contact's search runs at every evaluation).
inline int pair_threads(std::size_t n) { return n >= geometry::kParallelPairs ? linalg::phase_threads() : 1; }
}  // namespace lagrain::assembly

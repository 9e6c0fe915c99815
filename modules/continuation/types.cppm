// lagrain.continuation:types — what the path follower hands out: converged steps, critical points,
// the summary, and the path state (which is the checkpoint, with its versioned serialisation).
module;
#include <cmath>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>
export module lagrain.continuation:types;
import lagrain.assembly;

export namespace lagrain::continuation {

enum class Event { none, limit, bifurcation, failure };
const char* event_name(Event e);
// How a step was reached: by the path's corrector, or at fixed lambda by descent past a kink of
// contact the path could not follow, or by a snap of an unstable state (descents.csv).
enum class Reached { path, descent, snap };
const char* reached_name(Reached r);

// One converged equilibrium.
struct Step {
  int step = 0;
  double lambda = 0;
  double stretch = 0, bend = 0, slide = 0;  // energy parts
  double contact = 0;                       // contact energy (issue 11)
  int contacts = 0;                         // active contacts (issue 11)
  double reaction = 0;                      // R = sum_p s_p ubar_p
  double load_displacement = 0;             // f . u: the displacement lambda f works through
  int iterations = 0;                       // corrector iterations (linear solves) of this step
  double residual = 0;                      // relative residual |r_f| / max(|s_p|, |lambda f|, tiny)
  int negative_eigenvalues = 0;             // inertia of K_ff (zero eigenvalues not counted)
  Event event = Event::none;
  Reached reached = Reached::path;
  double arc_length = 0;                    // cumulative, in the scaled norm (see docs/model.md)
  double dlambda_ds = 0;                    // lambda component of the unit tangent
  std::vector<double> tangent;              // its free components du_f/ds (model.free_dofs order)
  std::vector<double> history;              // relative residual before each iteration, then the last
  std::vector<int> broken;                  // pairs that failed into this state (event = failure)
  std::vector<std::string> criteria;        // for each: "stretch", "slide", "bend" or "energy"
  std::vector<double> u;                    // all 3n unknowns: (ux, uy, rotation) per grain
  // Zero modes pinned in this state (docs/model.md, "Zero modes"): unknowns, ascending, and why each
  // (assembly::PinCause: 0 rotation, 1 rattler, 2 floppy).
  std::vector<int> pinned;
  std::vector<char> pin_causes;
  // Friction ([contact] friction > 0; else null): each contact's tangential force and whether it slips,
  // and the frictional work from the path's start (path.csv's `dissipated`).
  std::shared_ptr<const assembly::FrictionState> friction;
  int slipping = 0;
  double dissipated() const { return friction ? friction->dissipated : 0.0; }
  double energy() const { return stretch + bend + slide + contact; }
};

enum class Termination {
  not_run,        // trace was not called
  reached_end,    // lambda reached lambda_end
  no_convergence, // cut-backs reached min_step
  step_limit,     // max_steps converged steps without reaching lambda_end
  singular,       // K_ff singular where a solve was needed (unconstrained motion)
  stopped,        // the observer asked to stop (e.g. SIGINT)
  rejoined,       // set by `diagram`: the branch came back to a bifurcation point another branch met
};
const char* termination_name(Termination t);

struct CriticalPoint {
  int step = 0;
  double lambda = 0;
  Event type = Event::none;
  std::string branch;      // what was done: "passed", "switched", "stayed (...)", ...
  int before = 0, after = 0;  // negative eigenvalues of K_ff on either side
};

struct Break {
  int pair = 0, step = 0;   // the step is the first equilibrium without the pair
  double lambda = 0;
  std::string criterion;
};

// Everything the path needs to go on exactly as it would have from the start of a step: saved
// before each step (the checkpoint), and the seed of a new branch at a bifurcation (diagram).
struct PathState {
  int step = 0;                 // the number the next recorded step gets
  double arc = 0, ds = 0;
  int neg_ref = 0, lambda_sign = 1, refinements = 0;
  double lambda = 0;
  std::vector<double> u;        // the last equilibrium, all unknowns
  double tangent_lambda = 0;
  std::vector<double> tangent;  // its tangent (or the new branch's direction), free components
  std::vector<double> mode;     // warm start of the inverse iteration
  std::vector<char> active;     // per pair: not failed
  std::vector<int> prescribed_dofs;  // the free/prescribed split (the scene's)
  std::vector<double> ubar, u0;
  double psi2 = 0, s0 = 0;      // the arc-length norm
  int steps = 0, iterations = 0, cutbacks = 0, pinned = 0;  // pinned: the most components pinned in one state
  std::vector<int> pins;        // the components pinned at u (a check on resuming: the same model gives the same)
  std::vector<CriticalPoint> critical;
  std::vector<Break> broken;
  std::vector<int> contact_pattern;  // contact pairs K_ff's pattern holds (Assembler::pattern_contacts)
  assembly::FrictionState friction;  // friction: the state at u, where the next increment starts
  // Non-empty: the next step is a branch switch from this bifurcation point, and this is the known
  // branch's tangent there (the switch's hyperplane is parallel to it; the step must leave it).
  double known_lambda = 0;
  std::vector<double> known;
  // Where the branch being followed began (all unknowns; empty: the reference state): a branch
  // that meets another goes on along it away from here.
  double origin_lambda = 0;
  std::vector<double> origin;
};
using Checkpoint = PathState;  // the checkpoint is the path state

// Versioned binary form (no integrity frame: output adds magic, fingerprint and checksum).
std::string serialize(const PathState& state);
// Checks every size and count against the bytes left before using it; throws std::runtime_error
// saying what is wrong on any inconsistency (never reads past the end).
PathState deserialize(std::string_view bytes);

// Ceres-style summary: what was asked, what was done, why it ended; prints itself.
struct Summary {
  std::string method = "none";
  int grains = 0, pairs = 0, unknowns = 0, free = 0, colours = 0;
  double lambda_end = 0, tolerance = 0, initial_step = 0;
  int threads_given = 0, threads_used = 0;  // linalg::threads() at the start; given 0: the cores available
  Termination termination = Termination::not_run;
  std::string message = "trace was not called";
  int steps = 0;              // converged steps after the reference state
  int iterations = 0;         // all corrector iterations, including failed attempts
  int cutbacks = 0;
  int descents = 0;           // steps taken by descent at fixed lambda where Riks met kinks of contact
  int kink_crossings = 0;     // steps across a kink of contact where the inertia or lambda's direction changed
  int snaps = 0;              // unstable states where Riks stalled, left by descent along the unstable mode
  double final_lambda = 0;
  std::vector<CriticalPoint> critical;
  std::vector<Break> broken;  // failed interactions, in order
  // At each simple bifurcation: the state to start its new branch from (tangent = its direction;
  // flip it for the other half). `diagram` traces them.
  std::vector<PathState> branch_points;
  // Zero modes (docs/model.md, "Zero modes"): components pinned in the last state, by cause, and the most
  // pinned in one state along the path.
  int pinned_rotation = 0, pinned_rattler = 0, pinned_floppy = 0, pinned = 0;
  // Friction ([contact] friction > 0): its coefficient, the last state's contacts and those slipping,
  // the work dissipated from the path's start.
  double friction = 0, dissipated = 0;
  int frictional_contacts = 0, slipping = 0;
  std::vector<int> dropped;   // [grains] loose = "drop": the grains removed (ids of the generated packing)
  // lattice = "jammed": the packing fraction, contacts per grain that is not a rattler, rattlers (NaN: not one).
  double packing_fraction = NAN, packing_contacts = NAN;
  int packing_rattlers = 0;
  // Where the failures lie (reference midpoints of the broken pairs): the principal direction, in
  // degrees from x in (-90, 90], and the width: twice the interquartile range across it (the width
  // of a uniform band).
  double band_angle = NAN, band_width = NAN;
  double assemble_seconds = 0, factorize_seconds = 0, solve_seconds = 0, analyze_seconds = 0,
         total_seconds = 0;
  int factorizations = 0, solves = 0;  // every numeric factorisation, failed LL^T attempts too
  int single_solves = 0, single_declined = 0;  // of the solves, GMRES's in single precision; factors refused it
  int analyses = 0;           // symbolic analyses: 1 per solver, plus one per growth of the pattern by contact
  double factor_nonzeros = 0;
  std::string ordering;
  std::string solver_asked, solver_used;  // the backend asked for; the factorisation the last solve used
  int fallbacks = 0;                      // supernodal LL^T attempts that failed over to LDL^T (indefinite K)
  int trimmed_factorizations = 0;         // supernodal ones on fewer threads: other tasks held the cores
  // The corrector's linear systems (issue 12): "direct" or "krylov" ([path] linear_solver); why
  // each numeric factorisation was made (reason, count; those made, in a fixed order); GMRES solves
  // and their iterations (each one solve with a factor).
  std::string linear_solver = "direct";
  std::vector<std::pair<std::string, int>> factorization_reasons;
  int krylov_solves = 0, krylov_iterations = 0;
  bool ok() const { return termination == Termination::reached_end; }
  std::string brief() const;  // one line
  std::string full() const;   // a table of sizes, counts, times, and the termination
};

// Called with each converged step, in order, starting with step 0 (the reference state).
// Returning false stops the path after that step.
using Observer = std::function<bool(const Step&)>;
using CheckpointSink = std::function<void(const PathState&)>;

}  // namespace lagrain::continuation

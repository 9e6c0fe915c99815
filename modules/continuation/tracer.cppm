// lagrain.continuation:tracer — the path follower's state and the declarations of its parts, each
// defined in a file of its own: engine.cpp (evaluation, factorisation, the metric), tangent.cpp
// (the bordered tangent), stepper.cpp (Riks and load control steps), critical.cpp (detection and
// location of folds and bifurcations), branching.cpp (switching and where branches meet),
// failure.cpp (interactions that fail), follow.cpp (the path loop and the path state), root.cpp
// (the one bracketing root finder). Not exported.
module;
#include <array>
#include <chrono>
#include <cmath>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>
module lagrain.continuation:tracer;
import :types;
import lagrain.scene;
import lagrain.assembly;
import lagrain.linalg;

namespace lagrain::continuation {

// Critical points and failure thresholds are located until |lambda_a - lambda_b| <= this |lambda|.
inline constexpr double locate_tolerance = 1e-7;
// The lambda scale never falls below this times |lambda_end| (a critical point near lambda = 0).
inline constexpr double lambda_floor = 1e-6;
// Halvings of one step at most to separate eigenvalue crossings (one per step: "simple" is judged).
inline constexpr int max_refinements = 40;
// Load control: energy balance slack (relative) before a step counts as a jump to another branch.
inline constexpr double energy_mismatch = 0.05;
// Residual growths in one corrector before it is taken as diverging and the step cut back.
inline constexpr int diverging_growths = 3;
// An eigenvalue within this times K_ff's largest entry of zero (about 100 eps |K|: backward error
// and pivot growth) may have the wrong sign in a factorisation's inertia: the bifurcation locator
// decides its side by the strain-form Rayleigh quotient there.
inline constexpr double inertia_round_off = 1e-14;
// Two unit modes with |a . b| at least this are the same eigenvector (the crossing one).
inline constexpr double same_mode_overlap = 0.99;
// Trial points at most per location (fold; bifurcation and failure threshold).
inline constexpr int limit_trials = 60, locate_trials = 100;
// Pairs within this (relative) of their threshold fail together with the first.
inline constexpr double simultaneous_failure = 1e-6;
// A failure point whose largest ratio exceeds one by less than this is located.
inline constexpr double overload_resolved = 1e-12;
// The smallest stiffness-ramp increment when failed pairs are let go; below it the run fails.
inline constexpr double min_ramp = 1.0 / 1024;
// Load control: a running sum of increments within this times `step` of lambda_end lands on it.
inline constexpr double land_roundoff = 1e-9;
// Riks: the step changes by at most these factors per step (sqrt of target / used iterations).
inline constexpr double min_growth = 0.5, max_growth = 2.0;
// Inverse iteration: at most this many solves, until the eigenvalue moves by less than the tolerance.
inline constexpr int eigen_iterations = 60;
inline constexpr double eigen_tolerance = 1e-10;
// Refinements at most of the inverse iteration's vector against the strain-form residual.
inline constexpr int mode_refinements = 3;
// The share of a generic vector mixed into a warm start (it must not lack the sought mode).
inline constexpr double warm_mix = 1e-3;
// Bordered tangent: refinement sweeps against the true K_ff (they also mend a near-singular factor).
inline constexpr int tangent_refinements = 4;
// Singular K_ff: the fallback factorises K_ff + shift * max|diag| I and refines against K_ff.
inline constexpr double singular_shift = 1e-9;
// Riks: a step whose tangent turns by more than acos(max_turn) is halved (a corner from one
// branch to another at a branch point would otherwise pass unseen).
inline constexpr double max_turn = 0.8;
// Contact: a Riks step on a stable path cut back below this times `step` (kinks of contacts that open
// and close, grains pinned and released) is taken instead at fixed lambda by descent to the nearest
// minimum of the potential, `step` further along lambda (halved until it converges).
inline constexpr double descent_below = 1.0 / 64;
inline constexpr int descent_halvings = 6;
// A snap's kick along the unstable mode, in arc length relative to `step`: tried at this size, then
// ten and a hundred times smaller, until one sign lowers the potential.
inline constexpr double snap_kick = 0.1;
// Bisections of the shift that finds an unstable state's negative mode (each one factorisation).
inline constexpr int shift_bisections = 12;
// A descent gives up after this many iterations without progress,
inline constexpr int descent_iterations = 400;
// ... counted from the last iteration that lowered Pi by descent_progress of itself (with friction
// also: of what the descent has released so far, or halved the residual); at most descent_limit in all.
inline constexpr double descent_progress = 0.01;
inline constexpr int descent_limit = 4000;
// The damping of a descent is quartered after a kept step; with friction only halved (a gentler
// return to Newton's step, which across the kinks of stick and slip alternates with refusals).
inline constexpr double descent_relax = 0.25, descent_relax_friction = 0.5;
// A step across a kink of contact whose inertia or lambda direction changed is halved down to this
// (relative to `step`) before the change is taken for the kink's rather than a critical point's.
inline constexpr double kink_resolution = 1e-3;
// Friction: Sherman-Morrison-Woodbury adds at most this many rank-one terms (two per slipping contact)
// to a direct update or a tangent; beyond, their solves and dense LU would cost more than the
// iterations they save, and GMRES (linear_solver = "krylov") applies them all anyway.
inline constexpr std::size_t woodbury_limit = 256;
// Branch switching: the first step is halved at most this many times until it leaves the known branch.
inline constexpr int switch_tries = 5;

// Why a numeric factorisation is made; the summary counts each (issue 12).
enum class Refactor {
  reference,       // the first state (or the one a path state resumes from)
  equilibrium,     // a converged state: its inertia, its tangent, the next corrector's preconditioner
  newton,          // linear_solver = "direct": a corrector iteration
  no_factor,       // krylov: no factor to precondition with (after pinning rebuilt the solver)
  krylov_limit,    // krylov: GMRES needed more than krylov_max_iterations
  krylov_stalled,  // krylov: GMRES stalled or met a NaN
  contact,         // krylov: GMRES failed after the contact set changed since the factor
  failure,         // krylov: GMRES failed after failed pairs changed K_ff since the factor
  mode,            // the null vector at a bifurcation point (inverse iteration)
  descent,         // a damped step of the descent past a failure's fold (K_ff + mu W)
  locate,          // a corrector iteration while a critical point is located (always direct)
};
inline constexpr int refactor_kinds = 11;
const char* refactor_name(Refactor r);

using Clock = std::chrono::steady_clock;

// A unit tangent (du_f/ds, dlambda/ds) in the scaled arc-length norm.
struct Tangent {
  std::vector<double> u;
  double lambda = 0;
};

struct Point {
  std::vector<double> u;  // all 3n unknowns
  double lambda = 0;
  // Friction: the state the increment to this point starts from (null: frictionless or none yet). A
  // point made from a kept one starts from that one's state; keep() makes it the kept point's own.
  std::shared_ptr<const assembly::FrictionState> friction;
};

// A converged equilibrium with what the solver learnt there.
struct Solved {
  Point x;
  int iterations = 0;
  std::vector<double> history;
  Tangent t;                // unit tangent, oriented by the tangent the step started from
  int negative = 0;         // negative eigenvalues of K_ff (not counting zero ones)
  bool singular = false;    // K_ff singular to working precision
  bool landed = false;      // lambda == lambda_end exactly
  Reached reached = Reached::path;  // by descent or a snap at fixed lambda (descent_step)
  double stretch = 0, bend = 0, slide = 0, reaction = 0, residual = 0;
  double reference = 0;     // the residual's reference force (Evaluation::reference_norm)
  double contact = 0;       // contact energy (issue 11)
  int contacts = 0;         // active contacts (issue 11)
  int slipping = 0;         // friction: contacts at the Coulomb bound
  double load_displacement = 0;  // f . u: what lambda f works through
  double mu = NAN;          // eigenvalue of K_ff nearest zero, when it was computed
  std::vector<double> mode; // its eigenvector (free components, unit 2-norm)
  bool kinked = false;      // the corrector crossed a kink of contact (the active set or the pins changed)
  std::uint64_t signature = 0;  // the active contacts and pins there (Assembler::contact_signature)
  std::vector<int> pinned;  // zero modes pinned there (unknowns) and why (assembly::PinCause)
  std::vector<char> pin_causes;
};

inline int sign(double v) { return v > 0 ? 1 : v < 0 ? -1 : 0; }

// Friction: marks as holding (assembly::Friction::holds) each contact of `start` that starts at the
// bound and, in `other`, holds (held = true) or sticks (held = false); says whether any was new.
bool hold_where(assembly::FrictionState& start, const assembly::FrictionState& other, bool held);

// Regula falsi with the Illinois modification over the step length sigma in [a, b], whose ends lie
// on either side of a root of f (root.cpp). The one root finder of the path: folds, bifurcations
// and failure thresholds.
struct Bracket {
  double a = 0, b = 0, fa = 0, fb = 0;
};
enum class Side { lower, upper, stop, failed };
struct RootSearch {
  // Solves at sigma = c, sets f(c) and says which end c replaces (lower: a), or that the search ends.
  std::function<Side(double c, double& fc)> trial;
  std::function<bool(const Bracket&)> done;       // the bracket is small enough
  std::function<bool(const Bracket&)> secant_ok;  // when empty, always; otherwise bisect when false
  int max_trials = locate_trials;
};
Bracket illinois(Bracket bracket, const RootSearch& search);

// The most loaded pair that can still fail (failure.cpp).
struct Overload {
  double ratio = 0;  // largest measure / threshold of the pair
  int pair = -1;
  const char* criterion = "none";
};

// The references the path loop carries from step to step.
struct Loop {
  double ds = 0;
  Tangent t0;            // the tangent the next step starts along
  int neg_ref = 0, lambda_sign = 1;
  int refinements = 0;   // halvings of this step to separate crossings
  Tangent known;         // u non-empty: the next step switches branch; the known branch's tangent
  Point origin;          // where the branch being followed began (u empty: the reference state)
};

// What a step crossed (follow.cpp).
enum class Crossing { none, fold, branch_point, turning_branch_point };

class Tracer {
 public:
  Tracer(const assembly::Model& model, const scene::PathOptions& options, const Observer& observer,
         const CheckpointSink& checkpoint);
  Summary run();                          // from the reference state
  Summary start(const PathState& state);  // from a checkpoint or a branch point

 private:
  // engine.cpp: evaluation, linear algebra, the metric.
  void rebuild();
  bool evaluate(Point& x);
  linalg::FactorStatus factorize(Refactor why);
  // definite_only: whether K is positive definite, with no inertia (SparseSolver::factorize_definite).
  linalg::FactorStatus factorize(const linalg::SymmetricMatrix& K, Refactor why, bool definite_only = false);
  double wdot(const std::vector<double>& a, const std::vector<double>& b) const;
  double mdot(const Tangent& a, const Tangent& b) const;
  std::vector<double> velocity(const std::vector<double>& rl);
  const std::vector<double>& border();
  Tangent normalised(Tangent t) const;
  void setup_norm();
  static void flip(Tangent& t);
  void toward_end(Solved& s);
  void orient_at_kink(const Solved& s0, Solved& s1);
  double nearest_eigenvalue(const Point& x, std::vector<double>& mode);
  double largest_entry() const;  // max |K_ff| of the current matrix
  void keep(Solved& s);
  // Friction: x (evaluated there) becomes where its own increment starts; evaluated again from there
  // when it touches anything. `held`: its contacts that hold (assembly::Friction::holds) still hold
  // where they start at the bound again (a damped descent's increments).
  void restart_friction(Point& x, bool touching, const assembly::FrictionState* held = nullptr);
  double lambda_scale(double lambda) const;
  Summary finish(Termination t, std::string message);
  Summary stopped(const Solved& s);

  // tangent.cpp: the bordered (Keller) tangent at the current evaluation and factorisation.
  Tangent bordered_tangent(const Tangent& t0, bool singular);
  bool bordered_solve(linalg::SparseSolver& solver, const std::vector<double>& c, double d,
                      std::vector<double>& z, double& zl);
  void oriented_tangent(Solved& s, const Tangent& t0);

  // linear.cpp: the corrector's Newton update (du_, dl) at the current evaluation; false: singular.
  bool newton_update(const Tangent* plane, double rel, double& dl);
  void direct_update(const Tangent* plane, double& dl);
  void add_couplings(const std::vector<std::vector<double>*>& xs);
  // out += U V^T in (friction's couplings, on the free unknowns): K_ff's product made the Jacobian's.
  void multiply_couplings(const std::vector<double>& in, std::vector<double>& out) const;
  bool krylov_update(const Tangent* plane, double rel, double& dl);
  Refactor stale_reason(linalg::KrylovStatus status) const;

  // stepper.cpp: one step, Riks or load control.
  bool correct(Point& x, const Tangent* plane, int& iterations, std::vector<double>& history);
  bool crossed_end(double lambda) const;
  bool advance(const Solved& s0, const Tangent& t0, double sigma, bool land, Solved& out);
  bool land_at_end(const Solved& s0, const Tangent& t0, double sigma, Solved& out);
  bool jumped(const Point& x0, const Point& predicted, const Point& x) const;
  bool same_branch(const Solved& a, const Solved& b) const;
  double arc(const Solved& a, const Solved& b) const;

  // critical.cpp and branching.cpp: folds and bifurcations, and leaving a branch at one.
  Solved locate_limit(const Solved& s0, const Tangent& t0, double ds, Solved s1, bool on_branch = false);
  Solved locate_bifurcation(const Solved& s0, const Tangent& t0, double ds, Solved s1, Solved* beyond = nullptr);
  Tangent known_tangent(const Solved& sc, const Tangent& t0) const;
  Tangent switch_tangent(const Solved& sc, const Tangent& known) const;
  static Tangent combine(const Tangent& x, double a, const Tangent& y, double b);
  std::pair<Tangent, Tangent> null_plane(const Solved& sc) const;
  bool left_branch(const Solved& b, const Tangent& known, const Solved& s) const;
  bool leave(const Solved& b, Loop& loop, Solved& out);

  // failure.cpp: interactions that reach their thresholds.
  Overload overload(const std::vector<double>& u, std::vector<Overload>* hits = nullptr,
                    double at_least = INFINITY) const;
  Solved locate_failure(const Solved& s0, const Tangent& t0, double ds, Solved s1);
  bool settle(Solved& cur, Tangent& t0, std::string& why);
  bool descend(Point& x, int& iterations, std::vector<double>& history);

  bool snap(const Solved& s0, const Tangent& t0, Solved& out, bool& held);
  double negative_mode(const Point& x, std::vector<double>& mode);
  double potential(const Point& x) const;

  // follow.cpp: the path loop and its events (a value ends the path), recording, the path state.
  Summary follow(Solved s0, Loop& loop);
  std::optional<Summary> on_cut_back(Solved& s0, const Solved& s1, Loop& loop);
  bool descent_step(Solved& s0, Loop& loop, std::optional<Summary>& end);
  std::optional<Summary> on_regular(Solved& s0, Solved s1, Loop& loop);
  std::optional<Summary> on_failure(Solved& s0, Solved s1, Loop& loop);
  Crossing crossing(const Solved& s1, const Loop& loop) const;
  std::optional<Summary> on_limit(Solved& s0, Solved s1, Loop& loop);
  std::optional<Summary> on_kink_crossing(Solved& s0, Solved s1, Loop& loop);
  std::optional<Summary> on_instability(Solved& s0, Solved s1, Loop& loop);
  std::optional<Summary> on_turning_branch_point(Solved& s0, Solved s1, Loop& loop);
  std::optional<Summary> on_bifurcation(Solved& s0, Solved s1, Loop& loop);
  std::optional<Summary> on_switch(Solved& s0, Loop& loop);
  void go_on(Solved& s0, Solved next, Loop& loop, int negative, int lambda_sign);
  bool record(const Solved& sv, Event event, double ds, const char* branch = "",
              const std::vector<std::pair<int, std::string>>& broken = {}, int before = 0, int after = 0);
  PathState state(const Solved& s0, const Loop& l) const;
  PathState branch_point(const Solved& sc, const Loop& seed, int after) const;
  Summary all_prescribed(Solved s);

  assembly::Model m_;  // a copy: failure removes pairs and pins what it cuts loose
  const scene::PathOptions& o_;
  const Observer& observer_;
  const CheckpointSink& checkpoint_;
  std::unique_ptr<assembly::Assembler> asm_;
  std::unique_ptr<linalg::SparseSolver> solver_;
  linalg::SolverStats past_;  // of solvers replaced after pinning
  assembly::Evaluation ev_;
  const bool riks_;
  const bool snapping_;  // unstable = "snap" (or automatic, with failure): states that lose stability snap
  const int dir_;
  std::vector<char> active_;  // per pair: not failed
  std::vector<double> weight_, rhs_, du_, mode_;
  // add_couplings: Z = K^-1 U and the LU of I + V^T Z of the slipping couplings, for one factorisation
  // (number `factor`) at one evaluation.
  struct Woodbury {
    long factor = -1, evaluation = -1;
    std::vector<assembly::Assembler::Coupling> cs;
    std::vector<char> held;
    std::vector<std::vector<double>> Z;
    std::vector<double> C;
    std::vector<int> perm;
    bool regular = true;
    double vdot(int r, const std::vector<double>& z) const {
      double sum = 0;
      for (int b = 0; b < 4; ++b)
        if (cs[r].cols[b] >= 0 && held[cs[r].cols[b]]) sum += cs[r].v[b] * z[cs[r].cols[b]];
      return sum;
    }
  } woodbury_;
  double psi2_ = 1, s0_ = 1, arc_ = 0;
  Tangent tangent_;
  int negative_ = 0, step_ = 0;
  int patterns_seen_ = 0;  // the Assembler's pattern count the solver analysed (issue 11)
  // Issue 12: factorisations by reason; whether solver_ holds a usable factor, and what the
  // factorised K_ff had (its contact count, the model's version: bumped when failed pairs change it).
  std::array<int, refactor_kinds> reasons_{};
  bool factored_ = false;
  bool direct_only_ = false;  // set while a critical point is located (critical.cpp)
  int factor_contacts_ = 0, factor_version_ = 0, model_version_ = 0, factor_pins_ = 0;
  // Zero modes: the pins of the state a Riks step starts from, and whether an evaluation since had others.
  const std::vector<int>* pin_reference_ = nullptr;
  bool pins_moved_ = false;
  bool kinked_ = false;  // the last correct() saw the contact signature change
  // border(): -P^-1 dr/dlambda on factorisation number border_factor_ (of factor_count_ so far),
  // dr/dlambda as it was at the factorisation (evaluation number factor_evaluation_).
  std::vector<double> border_, factor_rl_;
  int factor_count_ = 0, border_factor_ = -1;
  long evaluations_ = 0, factor_evaluation_ = -1;
  Clock::time_point start_;
  Summary summary_;
};

// Principal direction and spread of the broken pairs' reference midpoints (summary.cpp).
void measure_band(const assembly::Model& model, Summary& summary);

}  // namespace lagrain::continuation

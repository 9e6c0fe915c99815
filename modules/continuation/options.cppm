// lagrain.continuation.options — how a path is traced, beside the algorithms that use it: the scene
// reader fills it from [path], commands and tests build it in code, and all of them (and trace()
// itself) go through its one validate().
module;
export module lagrain.continuation.options;
export import lagrain.options;

export namespace lagrain::continuation {

enum class Method { riks, newton, relax };
enum class Branch { switch_branch, stay };
// Where a state loses stability (docs/model.md, "Snaps"): follow the unstable branch (Riks), or snap
// at fixed lambda to the stable state below; automatic snaps with failure thresholds, else follows.
enum class Unstable { automatic, follow, snap };
// How the corrector solves its Newton systems (docs/model.md, "Linear systems of the corrector").
enum class LinearSolver { direct, krylov };
// Who factorises K_ff: automatic is CHOLMOD on one process, MUMPS under an MPI launcher with more ranks.
enum class Factorization { automatic, cholmod, mumps };

struct PathOptions {
  Method method = Method::riks;
  double lambda_end = 1.0;      // stop when lambda reaches it; non-zero (its sign is the direction)
  double step = 0.05;           // initial arc length (newton: the lambda increment); > 0
  int max_steps = 400;          // converged steps at most; >= 1
  double tolerance = 1e-10;     // relative residual, see docs/model.md "Convergence"; in (0, 1)
  int max_iterations = 25;      // Newton/Riks corrector iterations per step before a cut-back; >= 1
  int target_iterations = 5;    // the step grows when fewer are needed, shrinks when more; in [1, max_iterations]
  double min_step = 1e-9;       // relative to `step`: cut-backs stop here and the run fails; in (0, 1]
  double max_step = 10.0;       // relative to `step`: growth stops here; >= 1
  Branch branch = Branch::switch_branch;  // at a simple bifurcation
  Unstable unstable = Unstable::automatic;  // where a state loses stability
  double relax_tolerance = 1e-6;      // relax: relative residual (as `tolerance`) that ends FIRE at a lambda; in (0, 1)
  int relax_max_iterations = 1000000; // relax: FIRE iterations per lambda before the run fails; >= 1
  // krylov: GMRES preconditioned by the factorisation of the last converged state, refactorising
  // only when it needs more than krylov_max_iterations or stalls (one factorisation per step in the
  // steady state); direct: a factorisation per corrector iteration. Default krylov: the faster one
  // measured at every size (docs/performance.md).
  LinearSolver linear_solver = LinearSolver::krylov;
  // krylov: a solve stops at |K du + r| <= min(krylov_tolerance, relative residual) |r|: tight
  // enough that the iterates are the direct solver's (the same iterations, the same steps); in (0, 1).
  double krylov_tolerance = 1e-8;
  // krylov: GMRES iterations per solve before refactorising; each costs one solve with the factor,
  // 1/20-1/35 of a factorisation at 10^4-10^5 grains, so 20 stays below one factorisation; >= 1.
  int krylov_max_iterations = 20;
  int threads = 0;              // threads of every parallel part; 0: the cores available (--threads wins); >= 0
  Factorization factorization = Factorization::automatic;  // "cholmod" or "mumps" (every MPI rank of the run)

  // Throws options::OptionError naming the first bad key ("path.step") and what is wrong with it.
  void validate() const;
};

}  // namespace lagrain::continuation

// lagrain.linalg:krylov — restarted GMRES with right preconditioning, on operators given as
// functions: the corrector applies K_ff (or its bordered matrix) and, as the preconditioner, the
// factorisation of an earlier state. GMRES, not MINRES: K_ff is indefinite past a fold and on
// unstable branches, and an LDL^T preconditioner of an indefinite matrix is not positive definite.
module;
#include <functional>
#include <vector>
export module lagrain.linalg:krylov;

export namespace lagrain::linalg {

// y = Op(x); y has x's size on return.
using Operator = std::function<void(const std::vector<double>& x, std::vector<double>& y)>;

struct KrylovOptions {
  // Stop once |b - A x| <= tolerance |b| (x starts at 0).
  double tolerance = 1e-8;
  // Iterations (preconditioner applications) at most over all restarts.
  int max_iterations = 20;
  // Krylov vectors kept before a restart (two per iteration: the basis and its preconditioned images).
  int restart = 30;
  // Stalled: after `stall_window` iterations the residual fell by less than `stall_factor`.
  int stall_window = 5;
  double stall_factor = 0.5;
};

enum class KrylovStatus {
  converged,
  iteration_limit,  // max_iterations reached first
  stalled,          // the residual stopped falling (see KrylovOptions)
  not_finite,       // an operator gave a NaN or infinity (e.g. a preconditioner with a zero pivot)
};
const char* krylov_status_name(KrylovStatus s);

struct KrylovResult {
  KrylovStatus status = KrylovStatus::not_finite;
  int iterations = 0;
  double residual = 0;  // |b - A x| / |b| at the end (the Arnoldi estimate, exact in exact arithmetic)
};

// Solves A x = b by GMRES(restart) on A M^-1, x = M^-1 y: the residual minimised is that of the
// unpreconditioned system. x is overwritten (sized like b); b = 0 gives x = 0 at once.
KrylovResult gmres(const Operator& A, const Operator& M, const std::vector<double>& b, std::vector<double>& x,
                   const KrylovOptions& options = {});

}  // namespace lagrain::linalg

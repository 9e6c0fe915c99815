// lagrain.continuation.options implementation: the ranges of [path], in the order of the scene keys.
module;
#include <string>
#include <fmt/format.h>
module lagrain.continuation.options;

namespace lagrain::continuation {

void PathOptions::validate() const {
  using namespace lagrain::options;
  check_number("path.lambda_end", lambda_end);
  if (lambda_end == 0) throw OptionError("path.lambda_end", "must be a non-zero number, got 0");
  check_number("path.step", step, above(0));
  check_integer("path.max_steps", max_steps, at_least(1));
  check_number("path.tolerance", tolerance, between(0, 1, true, true));
  check_integer("path.max_iterations", max_iterations, at_least(1));
  check_integer("path.target_iterations", target_iterations, between(1, max_iterations));
  check_number("path.min_step", min_step, between(0, 1, true, false));
  check_number("path.max_step", max_step, at_least(1));
  check_number("path.relax_tolerance", relax_tolerance, between(0, 1, true, true));
  check_integer("path.relax_max_iterations", relax_max_iterations, at_least(1));
  check_integer("path.threads", threads, at_least(0));
  if (linear_solver != LinearSolver::direct && linear_solver != LinearSolver::krylov)
    throw OptionError("path.linear_solver", fmt::format("unknown linear solver {}", static_cast<int>(linear_solver)));
  check_number("path.krylov_tolerance", krylov_tolerance, between(0, 1, true, true));
  check_integer("path.krylov_max_iterations", krylov_max_iterations, at_least(1));
  if (method != Method::riks && method != Method::newton && method != Method::relax)
    throw OptionError("path.method", fmt::format("unknown method {}", static_cast<int>(method)));
  if (branch != Branch::switch_branch && branch != Branch::stay)
    throw OptionError("path.branch", fmt::format("unknown branch choice {}", static_cast<int>(branch)));
  if (factorization != Factorization::automatic && factorization != Factorization::cholmod &&
      factorization != Factorization::mumps)
    throw OptionError("path.factorization", fmt::format("unknown factorization {}", static_cast<int>(factorization)));
}

}  // namespace lagrain::continuation

// The model curve of `lagrain fit`: a scene's reaction at given lambdas as a function of its default
// constants, with exact sensitivities. The pair law is linear in a, b, c, so the residual and the
// reaction are r = sum_j p_j r_j and R = sum_j p_j R_j with r_j, R_j those of the same membrane with
// unit constant j (its scatter factors) and the others zero. A pair's constant is p_f (1 + A x_f),
// linear in the scatter amplitude A too: its r_A, R_A are those of the constants p_f x_f; at an equilibrium (u_f, lambda) the
// tangent system K_ff du_f/dp_j = -r_j gives dR/dp_j = R_j + (K_fp ubar + f_f) . du_f/dp_j, computed
// with one more solve: K_ff w = K_fp ubar + f_f, dR/dp_j = R_j - w . r_j (K_ff is symmetric).
module;
#include <algorithm>
#include <cmath>
#include <exception>
#include <memory>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.scene;
import lagrain.energies;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.linalg;

namespace lagrain::app {

namespace {

double& constant(scene::InteractionOptions& in, const std::string& name) {
  if (name == "a") return in.a;
  if (name == "b") return in.b;
  if (name == "c") return in.c;
  if (name == "amplitude") {
    if (!in.scatter.a && !in.scatter.b && !in.scatter.c)
      throw InvalidInput("--params amplitude: the scene scatters no constant ([interactions.scatter] fields)");
    return in.scatter.amplitude;
  }
  throw InvalidInput(fmt::format("--params: unknown parameter '{}' (a, b, c or amplitude)", name));
}

double& constant(energies::PairConstants& k, const std::string& name) {
  return name == "a" ? k.a : name == "b" ? k.b : k.c;
}
double constant(const energies::PairConstants& k, const std::string& name) {
  return name == "a" ? k.a : name == "b" ? k.b : k.c;
}

// Newton at fixed lambda from u (prescribed components set here), to the scene's tolerance and one
// iteration past it (quadratic convergence: the reaction to round-off, as the fit needs); leaves
// the matrix of the final state factorised. False if it does not converge or K_ff is singular.
bool equilibrium_at(const assembly::Model& model, assembly::Assembler& as, linalg::SparseSolver& solver,
                    const scene::PathOptions& path, double lambda, std::vector<double>& u, assembly::Evaluation& ev) {
  assembly::apply_prescribed(model, lambda, u);
  std::vector<double> rhs(model.free()), du;
  bool converged = false;
  for (int it = 0; it <= path.max_iterations; ++it) {
    as.evaluate(u, lambda, true, ev);
    if (solver.factorize(as.matrix()) == linalg::FactorStatus::singular) return false;
    if (converged) return true;
    converged = ev.relative_residual() <= path.tolerance;
    for (int f = 0; f < model.free(); ++f) rhs[f] = -ev.residual[f];
    solver.solve(rhs, du);
    for (int f = 0; f < model.free(); ++f) u[model.free_dofs[f]] += du[f];
  }
  return false;
}

}  // namespace

scene::Scene with_constants(scene::Scene sc, const std::vector<std::string>& params, const std::vector<double>& values) {
  for (std::size_t j = 0; j < params.size(); ++j) constant(sc.interactions, params[j]) = values[j];
  return sc;
}

std::vector<double> constants_of(scene::Scene sc, const std::vector<std::string>& params) {
  std::vector<double> out;
  for (const auto& name : params) out.push_back(constant(sc.interactions, name));
  return out;
}

ModelCurve model_curve(const scene::Scene& base, const std::vector<std::string>& params,
                       const std::vector<double>& values, const std::vector<double>& lambdas) {
  ModelCurve out;
  for (double v : values)
    if (!(v > 0)) {
      out.message = fmt::format("a constant is not positive ({})", v);
      return out;
    }
  try {
    const scene::Scene sc = with_constants(base, params, values);
    const assembly::Model model = assembly::build_model(sc);
    // The membrane with every default constant 1: its pair constants are the scatter factors.
    scene::Scene unit_scene = sc;
    unit_scene.interactions.a = unit_scene.interactions.b = unit_scene.interactions.c = 1;
    const assembly::Model unit = assembly::build_model(unit_scene);

    // 1. The path, every converged state kept.
    std::vector<double> path_lambda;
    std::vector<std::vector<double>> states;
    const auto summary = continuation::trace(model, sc.path, [&](const continuation::Step& s) {
      path_lambda.push_back(s.lambda), out.path_lambda.push_back(s.lambda), out.path_reaction.push_back(s.reaction);
      states.push_back(s.u);
      return true;
    });
    out.path_message = summary.brief();

    // 2. The unit models r_j, R_j: the same membrane and split, constant j alone, no loads.
    std::vector<assembly::Model> units(params.size(), model);
    std::vector<std::unique_ptr<assembly::Assembler>> unit_as;
    scene::InteractionOptions defaults = sc.interactions;
    const double amplitude = defaults.scatter.amplitude;
    for (std::size_t j = 0; j < params.size(); ++j) {
      for (std::size_t p = 0; p < model.pairs.size(); ++p) {
        auto& k = units[j].constants[p];
        if (params[j] != "amplitude") {
          k = {0, 0, 0};
          constant(k, params[j]) = constant(unit.constants[p], params[j]);
          continue;
        }
        // x_f = (F_f - 1) / A from the factor F_f = 1 + A x_f (0 for a constant not scattered).
        for (const char* f : {"a", "b", "c"})
          constant(k, f) = constant(defaults, f) * (constant(unit.constants[p], f) - 1) / amplitude;
      }
      std::fill(units[j].load.begin(), units[j].load.end(), 0.0);
      unit_as.push_back(std::make_unique<assembly::Assembler>(units[j]));
    }

    // 3. At each lambda: an equilibrium from the path's bracketing states, then the sensitivities.
    assembly::Assembler as(model);
    linalg::SparseSolver solver;
    assembly::Evaluation ev, uev;
    std::vector<double> rhs(model.free()), w;
    for (double lambda : lambdas) {
      std::size_t k = 0;
      while (k + 1 < path_lambda.size() && (lambda - path_lambda[k]) * (lambda - path_lambda[k + 1]) > 0) ++k;
      if (k + 1 >= path_lambda.size()) {
        out.message = fmt::format("lambda = {} is not on the path ({})", lambda, summary.brief());
        return out;
      }
      const double a = path_lambda[k], b = path_lambda[k + 1], t = a == b ? 1 : (lambda - a) / (b - a);
      std::vector<double> u(states[k].size());
      for (std::size_t i = 0; i < u.size(); ++i) u[i] = states[k][i] + t * (states[k + 1][i] - states[k][i]);
      if (!equilibrium_at(model, as, solver, sc.path, lambda, u, ev)) {
        out.message = fmt::format("no equilibrium found at lambda = {}", lambda);
        return out;
      }
      for (int f = 0; f < model.free(); ++f) rhs[f] = ev.dr_dlambda[f] + model.load[model.free_dofs[f]];
      solver.solve(rhs, w);
      out.reaction.push_back(ev.reaction);
      std::vector<double> row;
      for (std::size_t j = 0; j < params.size(); ++j) {
        unit_as[j]->evaluate(u, lambda, false, uev);
        row.push_back(uev.reaction - linalg::dot(w, uev.residual));
      }
      out.jacobian.push_back(std::move(row));
    }
    out.ok = true;
  } catch (const InvalidInput&) {
    throw;
  } catch (const std::exception& e) {
    out.message = e.what();
  }
  return out;
}

}  // namespace lagrain::app

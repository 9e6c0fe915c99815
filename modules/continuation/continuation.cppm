// lagrain.continuation — the equilibrium path: Riks arc length (bordered Keller tangent predictor,
// corrector in the hyperplane normal to it), plain load control for comparison, and FIRE relaxation.
// Every converged step is handed to an observer as it is found, so a failure loses nothing.
// The parts: types (what is handed out), tracer (the path follower's state and its steps), critical
// points, failure, the path state's serialisation, the summary.
module;
#include <vector>
#include <string>
export module lagrain.continuation;
export import :types;
export import lagrain.continuation.options;
import lagrain.scene;
import lagrain.assembly;
import lagrain.linalg;

export namespace lagrain::continuation {

// Traces the path from the reference state, or from `start` when given: a checkpoint (resume) or
// a branch point of an earlier trace (Summary::branch_points, the diagram's new branches). Bad
// options throw options::OptionError (options.validate()) before anything is done.
Summary trace(const assembly::Model& model, const PathOptions& options, const Observer& observer,
              const CheckpointSink& checkpoint = {}, const PathState* start = nullptr);

// The arc-length metric, per free unknown: 1 for x and y, the mean radius squared for rotations
// (metres and radians do not mix).
std::vector<double> free_weights(const assembly::Model& model);

}  // namespace lagrain::continuation

// Shared by the implementation units, not exported.
namespace lagrain::continuation {

// method = "relax": FIRE at each lambda (relax.cpp).
Summary relax(const assembly::Model& model, const scene::PathOptions& options, const Observer& observer);
// The "Problem" and "Asked" parts of a summary.
Summary describe(const assembly::Model& model, const scene::PathOptions& options, int colours, std::string method);
// f . u over the free unknowns: the displacement the loads work through.
double load_displacement(const assembly::Model& model, const std::vector<double>& u);
// The sparse solver's options for [path] factorization (automatic: MUMPS when MPI runs more than one rank).
linalg::SolverOptions solver_options(const scene::PathOptions& options);
// The linear-algebra part of a summary: times, counts, the last factor's size and ordering.
void take_solver_stats(Summary& summary, const linalg::SolverStats& stats);

}  // namespace lagrain::continuation

// The summary: names of events and terminations, the one-line and full reports, what was asked,
// and where failures lie.
module;
#include <memory>
#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>
#include <fmt/format.h>
module lagrain.continuation;
import :tracer;
import lagrain.assembly;

namespace lagrain::continuation {

const char* event_name(Event e) {
  switch (e) {
    case Event::limit: return "limit";
    case Event::bifurcation: return "bifurcation";
    case Event::failure: return "failure";
    default: return "none";
  }
}

const char* reached_name(Reached r) {
  switch (r) {
    case Reached::descent: return "descent";
    case Reached::snap: return "snap";
    default: return "path";
  }
}

const char* termination_name(Termination t) {
  switch (t) {
    case Termination::reached_end: return "reached lambda_end";
    case Termination::no_convergence: return "no convergence";
    case Termination::step_limit: return "step limit";
    case Termination::singular: return "singular stiffness";
    case Termination::stopped: return "stopped";
    case Termination::rejoined: return "rejoined";
    default: return "not run";
  }
}

std::string Summary::brief() const {
  std::string crit;
  int limits = 0, bifs = 0;
  for (const auto& c : critical) (c.type == Event::limit ? limits : bifs) += 1;
  const std::string failures = broken.empty() ? "" : fmt::format(", {} failed interactions", broken.size());
  return fmt::format("{}: {} — {} steps to lambda = {:.6g}, {} iterations, {} cut-backs, {} limit / {} "
                     "bifurcation points{}, {:.3g} s",
                     method, ok() ? "reached lambda_end" : message, steps, final_lambda, iterations, cutbacks,
                     limits, bifs, failures, total_seconds);
}

std::string Summary::full() const {
  std::string s;
  auto row = [&](const std::string& k, const std::string& v) { s += fmt::format("  {:<28}{}\n", k, v); };
  s += "lagrain path summary\n\nProblem\n";
  row("grains", fmt::format("{}", grains));
  row("interactions", fmt::format("{}", pairs));
  if (std::isfinite(packing_fraction))
    row("jammed packing", fmt::format("packing fraction {:.4f}, {:.3f} contacts per grain that is not a rattler, {} rattlers",
                                      packing_fraction, packing_contacts, packing_rattlers));
  row("unknowns (free)", fmt::format("{} ({})", unknowns, free));
  row("assembly colours", fmt::format("{}", colours));
  s += "\nAsked\n";
  row("method", method);
  row("lambda_end", fmt::format("{:.17g}", lambda_end));
  row("step", fmt::format("{:.17g}", initial_step));
  row("tolerance", fmt::format("{:.3g}", tolerance));
  row("linear solver", solver_asked);
  row("threads (given / used)", fmt::format("{} / {}", threads_given > 0 ? std::to_string(threads_given) : "auto", threads_used));
  s += "\nDone\n";
  row("converged steps", fmt::format("{}", steps));
  row("final lambda", fmt::format("{:.17g}", final_lambda));
  row("corrector iterations", fmt::format("{}", iterations));
  row("cut-backs", fmt::format("{}", cutbacks));
  row("descent steps", fmt::format("{} (at fixed lambda, past kinks of contact: docs/model.md, Kinks of contact)", descents));
  row("kink crossings", fmt::format("{} (steps across a kink of contact that changed the inertia or turned lambda: not "
                                    "critical points; docs/model.md, Kinks of contact)", kink_crossings));
  row("snaps", fmt::format("{} (unstable states left at fixed lambda for the stable state below: "
                           "docs/model.md, Snaps)", snaps));
  row("factorisations / solves", fmt::format("{} / {}", factorizations, solves));
  row("numeric factorisations", fmt::format("{}", factorizations));
  if (trimmed_factorizations > 0)
    row("threads trimmed", fmt::format("{} of them on fewer threads than used: other tasks held the cores "
                                       "(docs/performance.md, Threads)", trimmed_factorizations));
  std::string why;
  for (const auto& [reason, count] : factorization_reasons) why += fmt::format("{}{} {}", why.empty() ? "" : ", ", reason, count);
  row("factorisation reasons", why.empty() ? "none" : why);
  row("corrector linear systems", linear_solver == "krylov"
                                      ? fmt::format("krylov: {} GMRES solves, {} iterations ({:.2f} per solve)", krylov_solves,
                                                    krylov_iterations, krylov_solves ? double(krylov_iterations) / krylov_solves : 0.0)
                                      : std::string("direct: a factorisation per iteration"));
  if (linear_solver == "krylov")
    row("single-precision solves", fmt::format("{} of {} (GMRES's preconditioner; {} factors failed the check)",
                                               single_solves, solves, single_declined));
  row("iterations / factorisation", factorizations ? fmt::format("{:.2f}", double(iterations) / factorizations) : "-");
  row("symbolic analyses", fmt::format("{}", analyses));
  row("factorisation used", fmt::format("{} (last); {} LL^T attempts fell back to LDL^T", solver_used, fallbacks));
  row("ordering", ordering);
  row("factor non-zeros", fmt::format("{:.0f}", factor_nonzeros));
  s += "\nTime (seconds)\n";
  row("assembly", fmt::format("{:.4f}", assemble_seconds));
  row("symbolic analysis", fmt::format("{:.4f}", analyze_seconds));
  row("numeric factorisation", fmt::format("{:.4f}", factorize_seconds));
  row("solves", fmt::format("{:.4f}", solve_seconds));
  row("total", fmt::format("{:.4f}", total_seconds));
  s += "\nFailure\n";
  row("interactions failed", fmt::format("{}", broken.size()));
  row("components pinned", fmt::format("{} in the last state ({} rotations, {} of rattlers, {} floppy); at most {} in "
                                       "one state (docs/model.md, Zero modes)",
                                       pinned_rotation + pinned_rattler + pinned_floppy, pinned_rotation,
                                       pinned_rattler, pinned_floppy, pinned));
  if (!dropped.empty())
    row("loose grains dropped", fmt::format("{}: {}{}", dropped.size(),
                                           fmt::join(dropped.begin(), dropped.begin() + std::min<std::size_t>(dropped.size(), 20), ", "),
                                           dropped.size() > 20 ? ", ..." : ""));
  if (std::isfinite(band_angle)) {
    row("band orientation", fmt::format("{:.1f} degrees from x", band_angle));
    row("band width", fmt::format("{:.3g} (twice the interquartile range across it)", band_width));
  }
  if (friction > 0) {
    s += "\nFriction\n";
    row("coefficient", fmt::format("{}", friction));
    row("contacts slipping", fmt::format("{} of {} in the last state", slipping, frictional_contacts));
    row("work dissipated", fmt::format("{:.6g}", dissipated));
    row("inertia", "of the incremental problem (Hill): slipping contacts free tangentially, sticking ones "
                   "their spring (docs/model.md, Friction)");
  }
  s += "\nCritical points\n";
  if (critical.empty()) s += "  none\n";
  else s += fmt::format("  {:>11}  {:>31}  {:<12} {:<9} {}\n", "step", "lambda", "type", "inertia", "what was done");
  for (const auto& c : critical)
    s += fmt::format("  step {:>6}  lambda {:>24.17g}  {:<12} {:<9} {}\n", c.step, c.lambda, event_name(c.type),
                     fmt::format("{} -> {}", c.before, c.after), c.branch);
  s += fmt::format("\nTermination: {} — {}\n", termination_name(termination), message);
  return s;
}

Summary describe(const assembly::Model& model, const scene::PathOptions& options, int colours, std::string method) {
  Summary s;
  s.method = std::move(method);
  s.grains = static_cast<int>(model.grains.size());
  s.pairs = static_cast<int>(model.pairs.size());
  s.dropped = model.dropped;
  s.friction = model.friction;
  if (model.jammed.minimisations > 0)
    s.packing_fraction = model.jammed.packing_fraction, s.packing_contacts = model.jammed.contacts_per_grain,
    s.packing_rattlers = model.jammed.rattlers;
  s.unknowns = model.dofs();
  s.free = model.free();
  s.colours = colours;
  s.lambda_end = options.lambda_end;
  s.tolerance = options.tolerance;
  s.initial_step = options.step;
  s.solver_asked = linalg::describe(solver_options(options));
  s.linear_solver = options.linear_solver == scene::LinearSolver::krylov ? "krylov" : "direct";
  const linalg::Threads threads = linalg::threads();
  s.threads_given = threads.given;
  s.threads_used = threads.used;
  return s;
}

linalg::SolverOptions solver_options(const scene::PathOptions& options) {
  linalg::SolverOptions o;
  const bool many = linalg::ranks().size > 1;
  if (options.factorization == scene::Factorization::mumps || (options.factorization == scene::Factorization::automatic && many))
    o.backend = linalg::Backend::mumps;
  return o;
}

std::vector<double> free_weights(const assembly::Model& model) {
  std::vector<double> w(model.free());
  for (int f = 0; f < model.free(); ++f)
    w[f] = model.free_dofs[f] % 3 == 2 ? model.length_scale * model.length_scale : 1.0;
  return w;
}

void take_solver_stats(Summary& s, const linalg::SolverStats& st) {
  s.analyze_seconds = st.analyze_seconds;
  s.factorize_seconds = st.factorize_seconds;
  s.solve_seconds = st.solve_seconds;
  s.factorizations = st.factorizations;
  s.solves = st.solves;
  s.analyses = st.analyses;
  s.factor_nonzeros = st.factor_nonzeros;
  s.ordering = st.ordering;
  s.solver_used = st.used;
  s.fallbacks = st.fallbacks;
  s.trimmed_factorizations = st.trimmed_factorizations;
  s.single_solves = st.single_solves;
  s.single_declined = st.single_declined;
}

double load_displacement(const assembly::Model& model, const std::vector<double>& u) {
  double w = 0;
  for (int f = 0; f < model.free(); ++f) w += model.load[model.free_dofs[f]] * u[model.free_dofs[f]];
  return w;
}

// Principal direction and spread of the broken pairs' reference midpoints.
void measure_band(const assembly::Model& model, Summary& summary) {
  const auto& b = summary.broken;
  if (b.size() < 3) return;
  std::vector<std::pair<double, double>> at;  // the midpoints
  double mx = 0, my = 0;
  for (const auto& x : b) {
    const auto& gi = model.grains[model.pairs[x.pair].i];
    const auto& gj = model.grains[model.pairs[x.pair].j];
    at.push_back({0.5 * (gi.x + gj.x), 0.5 * (gi.y + gj.y)});
    mx += at.back().first, my += at.back().second;
  }
  mx /= b.size(), my /= b.size();
  double sxx = 0, syy = 0, sxy = 0;
  for (const auto& [x, y] : at) sxx += (x - mx) * (x - mx), syy += (y - my) * (y - my), sxy += (x - mx) * (y - my);
  sxx /= b.size(), syy /= b.size(), sxy /= b.size();
  const double angle = 0.5 * std::atan2(2 * sxy, sxx - syy);  // principal axis
  summary.band_angle = angle * 180 / M_PI;
  if (summary.band_angle <= -90) summary.band_angle += 180;
  // Width from the interquartile range of the offsets across the axis (w = 2 IQR for a uniform
  // band): scattered failures away from the band barely move it, unlike a standard deviation.
  std::vector<double> offset;
  for (const auto& [x, y] : at) offset.push_back(-std::sin(angle) * (x - mx) + std::cos(angle) * (y - my));
  std::sort(offset.begin(), offset.end());
  const auto quantile = [&](double q) {
    const double pos = q * (offset.size() - 1);
    const std::size_t k = static_cast<std::size_t>(pos);
    return k + 1 < offset.size() ? offset[k] + (pos - k) * (offset[k + 1] - offset[k]) : offset.back();
  };
  summary.band_width = 2 * (quantile(0.75) - quantile(0.25));
}

}  // namespace lagrain::continuation

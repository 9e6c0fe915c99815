// `lagrain fit`: least-squares identification of default constants from a measured reaction curve.
// Ceres (Levenberg-Marquardt) drives it through one DynamicCostFunction whose residuals are the
// model's reaction minus the target's at every target lambda, with the exact Jacobian of
// model_curve; the only file that sees Ceres.
module;
#include <ceres/ceres.h>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>
#include <fmt/format.h>
#include <omp.h>
module lagrain.app;
import lagrain.scene;
import lagrain.output;
import lagrain.io;
import lagrain.render;

namespace fs = std::filesystem;

namespace lagrain::app {

namespace {

struct Target {
  std::vector<double> lambda, reaction;
};

// `lambda,reaction` rows; a first line that is not numbers is a header naming the two columns (so a
// run's path.csv is a target as it is); `#` lines are comments.
Target read_target(const std::string& file) {
  std::ifstream in(file);
  if (!in) throw InvalidInput(fmt::format("--target {}: cannot be read", file));
  Target t;
  std::size_t lc = 0, rc = 1, need = 2;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    const auto cells = split_cells(line, ',');
    const auto numeric = [](const std::string& c, double& v) {
      char* end = nullptr;
      v = std::strtod(c.c_str(), &end);
      return !c.empty() && end && *end == 0 && std::isfinite(v);
    };
    double l = 0, r = 0;
    if (t.lambda.empty() && n == 1 && !numeric(cells.empty() ? "" : cells[0], l)) {
      const auto lit = std::find(cells.begin(), cells.end(), "lambda"), rit = std::find(cells.begin(), cells.end(), "reaction");
      if (lit == cells.end() || rit == cells.end())
        throw InvalidInput(fmt::format("{}:1: the header names no 'lambda' and 'reaction' columns", file));
      lc = lit - cells.begin(), rc = rit - cells.begin(), need = std::max(lc, rc) + 1;
      continue;
    }
    if (cells.size() < need || !numeric(cells[lc], l) || !numeric(cells[rc], r))
      throw InvalidInput(fmt::format("{}:{}: expected finite numbers lambda,reaction, got '{}'", file, n, line));
    t.lambda.push_back(l), t.reaction.push_back(r);
  }
  if (t.lambda.empty()) throw InvalidInput(fmt::format("--target {}: no points", file));
  return t;
}

// Residuals R_model(lambda_i) - R_target_i in the logarithms q = log p of the constants (they stay
// positive, and a step is relative: b may be ten times smaller than a); Jacobian dR/dq = p dR/dp.
class CurveCost : public ceres::DynamicCostFunction {
 public:
  CurveCost(const scene::Scene& sc, const std::vector<std::string>& params, const Target& target)
      : scene_(sc), params_(params), target_(target) {
    AddParameterBlock(static_cast<int>(params.size()));
    SetNumResiduals(static_cast<int>(target.lambda.size()));
  }
  bool Evaluate(double const* const* p, double* residuals, double** jacobians) const override {
    std::vector<double> values(p[0], p[0] + params_.size());
    for (double& v : values) v = std::exp(v);
    const auto curve = model_curve(scene_, params_, values, target_.lambda);
    if (!curve.ok) return false;  // Ceres shrinks its trust region and tries a shorter step
    const std::size_t n = params_.size();
    for (std::size_t i = 0; i < target_.lambda.size(); ++i) {
      residuals[i] = curve.reaction[i] - target_.reaction[i];
      if (jacobians && jacobians[0])
        for (std::size_t j = 0; j < n; ++j) jacobians[0][i * n + j] = curve.jacobian[i][j] * values[j];
    }
    return true;
  }

 private:
  const scene::Scene& scene_;
  const std::vector<std::string>& params_;
  const Target& target_;
};

// Every iteration: the constants (from the logarithms Ceres holds, updated each iteration) and the cost.
class Recorder : public ceres::IterationCallback {
 public:
  Recorder(const std::vector<double>& p, std::vector<std::vector<double>>& rows) : p_(p), rows_(rows) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    std::vector<double> row{double(s.iteration)};
    for (double q : p_) row.push_back(std::exp(q));
    row.push_back(s.cost);
    rows_.push_back(std::move(row));
    return ceres::SOLVER_CONTINUE;
  }

 private:
  const std::vector<double>& p_;
  std::vector<std::vector<double>>& rows_;
};

// (J^T J)^-1 by Gauss-Jordan with partial pivoting (n is the number of parameters: a few); empty if singular.
std::vector<std::vector<double>> normal_inverse(const std::vector<std::vector<double>>& J, std::size_t n) {
  std::vector<std::vector<double>> A(n, std::vector<double>(2 * n, 0.0));
  for (std::size_t r = 0; r < n; ++r) {
    for (std::size_t c = 0; c < n; ++c)
      for (const auto& row : J) A[r][c] += row[r] * row[c];
    A[r][n + r] = 1;
  }
  for (std::size_t c = 0; c < n; ++c) {
    std::size_t piv = c;
    for (std::size_t r = c + 1; r < n; ++r)
      if (std::abs(A[r][c]) > std::abs(A[piv][c])) piv = r;
    if (A[piv][c] == 0) return {};
    std::swap(A[c], A[piv]);
    const double d = A[c][c];
    for (auto& v : A[c]) v /= d;
    for (std::size_t r = 0; r < n; ++r)
      if (r != c) {
        const double f = A[r][c];
        for (std::size_t k = 0; k < 2 * n; ++k) A[r][k] -= f * A[c][k];
      }
  }
  for (auto& row : A) row.erase(row.begin(), row.begin() + n);
  return A;
}

}  // namespace

int fit(const FitOptions& o) {
  // 1. Scene, parameters and target, all checked before DIR is touched.
  scene::Scene sc;
  Target target;
  std::vector<double> p;
  try {
    sc = scene::load_scene(o.scene_file);
    if (sc.failure.any())
      throw InvalidInput(fmt::format("{}: fit: a scene with [failure] has a reaction that jumps with the constants; "
                                     "fit its intact part (remove [failure])", o.scene_file));
    if (o.params.empty()) throw InvalidInput("--params: at least one of a, b, c");
    for (std::size_t j = 0; j < o.params.size(); ++j)
      for (std::size_t k = 0; k < j; ++k)
        if (o.params[j] == o.params[k]) throw InvalidInput(fmt::format("--params: '{}' twice", o.params[j]));
    p = constants_of(sc, o.params);
    for (std::size_t j = 0; j < p.size(); ++j)
      if (!(p[j] > 0))
        throw InvalidInput(fmt::format("{}: fit: the starting value of {} is {} (it must be > 0)", o.scene_file, o.params[j], p[j]));
    target = read_target(o.target_file);
    if (target.lambda.size() < o.params.size())
      throw InvalidInput(fmt::format("--target {}: {} points for {} parameters", o.target_file, target.lambda.size(), o.params.size()));
  } catch (const std::exception& e) {
    error_line(e.what());
    return 2;
  }
  io::FolderLock lock;  // taken before the solve, so a second fit into DIR is refused at once
  if (const int status = lock_folder(o.out_dir, lock)) return status;
  const std::vector<double> start = p;
  const std::size_t n = p.size(), m = target.lambda.size();

  // 2. Levenberg-Marquardt on q = log p.
  std::vector<std::vector<double>> rows;
  std::vector<double> q(n);
  for (std::size_t j = 0; j < n; ++j) q[j] = std::log(p[j]);
  ceres::Problem problem;
  problem.AddResidualBlock(new CurveCost(sc, o.params, target), nullptr, q.data());
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.max_num_iterations = o.max_iterations;
  options.function_tolerance = 1e-16;
  options.gradient_tolerance = 1e-16;
  options.parameter_tolerance = 1e-14;
  options.num_threads = 1;
  options.update_state_every_iteration = true;
  Recorder recorder(q, rows);
  options.callbacks.push_back(&recorder);
  options.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  // One thread, as work-precision: every evaluation traces the whole path of a (small) scene, where
  // threads only add a barrier per colour of pairs and stall whenever other work shares the cores.
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  FLAGS_minloglevel = 3;  // glog: a failed evaluation is our one-line error below, not Ceres' log line
  ceres::Solve(options, &problem, &summary);
  for (std::size_t j = 0; j < n; ++j) p[j] = std::exp(q[j]);

  // 3. Standard errors from (J^T J)^-1 s^2 at the fitted values, s^2 = 2 cost / (m - n).
  const auto curve = model_curve(sc, o.params, p, target.lambda);
  omp_set_num_threads(threads);
  if (!curve.ok) {
    error_line(fmt::format("fit: the fitted constants give no curve: {}", curve.message));
    return 1;
  }
  double ss = 0;
  for (std::size_t i = 0; i < m; ++i) ss += (curve.reaction[i] - target.reaction[i]) * (curve.reaction[i] - target.reaction[i]);
  const double s2 = m > n ? ss / double(m - n) : NAN;
  const auto inv = normal_inverse(curve.jacobian, n);
  std::vector<double> se(n, NAN);
  for (std::size_t j = 0; j < n && !inv.empty(); ++j) se[j] = std::sqrt(inv[j][j] * s2);

  // 4. fit.csv, fit.txt, fit.png.
  const bool converged = summary.termination_type == ceres::CONVERGENCE;
  try {
    const fs::path dir = o.out_dir;
    fs::create_directories(dir);
    std::string csv = "iteration";
    for (const auto& name : o.params) csv += "," + name;
    csv += ",cost\n";
    if (rows.empty() || !std::equal(p.begin(), p.end(), rows.back().begin() + 1)) {
      std::vector<double> last{rows.empty() ? 0.0 : rows.back()[0] + 1};
      last.insert(last.end(), p.begin(), p.end());
      last.push_back(ss / 2);
      rows.push_back(std::move(last));
    }
    for (const auto& row : rows) {
      csv += fmt::format("{}", int(row[0]));
      for (std::size_t k = 1; k < row.size(); ++k) csv += "," + output::number(row[k]);
      csv += "\n";
    }
    output::write_atomic(dir / "fit.csv", csv);
    std::string txt = fmt::format("lagrain fit of {} to {} ({} points)\n\n", o.scene_file, o.target_file, m);
    txt += fmt::format("  {:<10}{:>24}{:>24}{:>24}\n", "parameter", "start", "fitted", "standard error");
    for (std::size_t j = 0; j < n; ++j)
      txt += fmt::format("  {:<10}{:>24.17g}{:>24.17g}{:>24.6g}\n", o.params[j], start[j], p[j], se[j]);
    txt += fmt::format("\n  cost (sum of squares / 2)   {:.17g}\n  residual variance s^2      {:.6g}\n", ss / 2, s2);
    txt += fmt::format("  path at the fitted values   {}\n\n", curve.path_message);
    txt += summary.FullReport() + "\n";
    output::write_atomic(dir / "fit.txt", txt);
    render::Chart chart{.title = fmt::format("fit of {}: measured and fitted reaction", fs::path(o.scene_file).filename().string()),
                        .xlabel = "lambda", .ylabel = "reaction", .series = {}};
    std::string fitted = "fitted:";
    for (std::size_t j = 0; j < n; ++j) fitted += fmt::format(" {} = {:.6g}", o.params[j], p[j]);
    chart.series.push_back({.name = fitted, .x = curve.path_lambda, .y = curve.path_reaction, .color = {214, 39, 40}});
    chart.series.push_back({.name = "measured", .x = target.lambda, .y = target.reaction, .color = {31, 119, 180},
                            .lines = false, .markers = true});
    render::Renderer renderer(1280, 720);
    render::write_png(dir / "fit.png", renderer.chart(chart));
  } catch (const std::exception& e) {
    error_line(e.what());
    return 1;
  }
  if (!o.quiet) {
    std::string line = fmt::format("fit: {} after {} iterations, cost {:.6g};", converged ? "converged" : "not converged",
                                   summary.iterations.size(), ss / 2);
    for (std::size_t j = 0; j < n; ++j) line += fmt::format(" {} = {:.10g} +- {:.3g}", o.params[j], p[j], se[j]);
    std::printf("%s\n", line.c_str());
  }
  if (!converged) {
    error_line(fmt::format("fit: the solver did not converge: {}", summary.message));
    return 1;
  }
  return 0;
}

}  // namespace lagrain::app

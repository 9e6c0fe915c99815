// `lagrain work-precision`: speed against accuracy of the path methods on one scene. Every run is
// traced in-process (no run folder); its error is the largest deviation of its reaction from a tight
// Riks reference over the reference's lambdas, its reaction interpolated linearly between its steps.
module;
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.io;
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.output;
import lagrain.render;

namespace fs = std::filesystem;

namespace lagrain::app {

namespace {

using Clock = std::chrono::steady_clock;

// FIRE iterations per lambda at most: bounds the command's time whatever the scene.
constexpr int relax_cap = 100000;

struct Path {
  continuation::Summary summary;
  std::vector<double> lambda, reaction;  // every converged step, step 0 included
};

Path trace_path(const assembly::Model& model, const scene::PathOptions& options, double& seconds) {
  Path p;
  const auto t0 = Clock::now();
  p.summary = continuation::trace(model, options, [&](const continuation::Step& s) {
    p.lambda.push_back(s.lambda);
    p.reaction.push_back(s.reaction);
    return true;
  });
  seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return p;
}

// The reaction of a path at lambda, linear between the steps that bracket it (the first such pair:
// the paths compared here do not turn back in lambda); NaN outside the path.
double reaction_at(const Path& p, double lambda) {
  for (std::size_t k = 0; k + 1 < p.lambda.size(); ++k) {
    const double a = p.lambda[k], b = p.lambda[k + 1];
    if ((lambda - a) * (lambda - b) > 0) continue;
    if (a == b) return p.reaction[k + 1];
    const double t = (lambda - a) / (b - a);
    return p.reaction[k] + t * (p.reaction[k + 1] - p.reaction[k]);
  }
  return std::numeric_limits<double>::quiet_NaN();
}

// max over the reference's lambdas in (0, lambda_end] of |R - R_ref|, over max |R_ref|.
double path_error(const Path& p, const Path& ref) {
  double worst = 0, scale = 0;
  for (std::size_t k = 0; k < ref.lambda.size(); ++k) {
    if (ref.lambda[k] == 0) continue;
    scale = std::max(scale, std::abs(ref.reaction[k]));
    const double r = reaction_at(p, ref.lambda[k]);
    if (!std::isfinite(r)) return std::numeric_limits<double>::quiet_NaN();
    worst = std::max(worst, std::abs(r - ref.reaction[k]));
  }
  return worst / scale;
}

struct Sweep {
  std::string method;                  // the CSV's method column
  std::string legend;
  std::array<std::uint8_t, 3> color;
  std::vector<double> settings;
  // The run's options for one setting, from the scene's [path].
  scene::PathOptions (*options)(scene::PathOptions base, double setting);
};

struct Point {
  std::string method;
  double setting = 0, seconds = 0, error = 0;
};

// The seconds at which a sweep's error would be `target`: log-log interpolation between the first
// two successive settings that bracket it; NaN when none does.
double seconds_at(const std::vector<Point>& pts, double target) {
  for (std::size_t k = 0; k + 1 < pts.size(); ++k) {
    const double e0 = pts[k].error, e1 = pts[k + 1].error;
    if (!(e0 > 0 && e1 > 0) || (e0 - target) * (e1 - target) > 0 || e0 == e1) continue;
    const double t = (std::log(target) - std::log(e0)) / (std::log(e1) - std::log(e0));
    return std::exp(std::log(pts[k].seconds) + t * (std::log(pts[k + 1].seconds) - std::log(pts[k].seconds)));
  }
  return std::numeric_limits<double>::quiet_NaN();
}

}  // namespace

int work_precision(const std::string& scene_file, const std::string& out_dir) {
  scene::Scene sc;
  assembly::Model model;
  if (!load(scene_file, sc, model)) return 2;
  // One thread: at this size threads only add barriers, which stall whenever other work shares the
  // cores and would time the machine's load rather than the methods.
  linalg::use_threads(1);
  const auto started = Clock::now();
  scene::PathOptions base = sc.path;
  base.max_steps = 1000000;  // the sweeps ask for steps far below the scene's own

  const std::vector<Sweep> sweeps = {
      {"riks_step", "Riks, arc-length step 0.4 ... 0.00625", {31, 119, 180}, {0.4, 0.2, 0.1, 0.05, 0.025, 0.0125, 0.00625},
       [](scene::PathOptions o, double v) {
         o.method = scene::Method::riks, o.step = v, o.max_step = 1;
         return o;
       }},
      {"riks_tolerance", "Riks at step 0.05, tolerance 1e-2 ... 1e-10", {44, 160, 44}, {1e-2, 1e-4, 1e-6, 1e-8, 1e-10},
       [](scene::PathOptions o, double v) {
         o.method = scene::Method::riks, o.step = 0.05, o.max_step = 1, o.tolerance = v;
         return o;
       }},
      {"newton_step", "load control, increment 0.4 ... 0.00625", {255, 127, 14}, {0.4, 0.2, 0.1, 0.05, 0.025, 0.0125, 0.00625},
       [](scene::PathOptions o, double v) {
         o.method = scene::Method::newton, o.step = v;
         return o;
       }},
      {"relax_tolerance", "relax (FIRE) at step 0.05, relax_tolerance 1e-2 ... 1e-6", {214, 39, 40},
       {1e-2, 1e-3, 1e-4, 1e-5, 1e-6},
       [](scene::PathOptions o, double v) {
         o.method = scene::Method::relax, o.step = 0.05, o.relax_tolerance = v, o.relax_max_iterations = relax_cap;
         return o;
       }},
  };

  try {
    std::printf("work-precision on %s: %zu grains, %d free unknowns, one thread; relax capped at %d FIRE iterations "
                "per lambda\n",
                scene_file.c_str(), model.grains.size(), model.free(), relax_cap);
    // Wall times share the cores with whatever else runs: the load says how much.
    if (double load[1]; getloadavg(load, 1) == 1) std::printf("load average at the start: %.2f\n", load[0]);
    std::fflush(stdout);
    scene::PathOptions ref_options = base;
    ref_options.method = scene::Method::riks, ref_options.tolerance = 1e-12, ref_options.step = 0.005,
    ref_options.max_step = 1;
    double ref_seconds = 0;
    const Path ref = trace_path(model, ref_options, ref_seconds);
    if (!ref.summary.ok()) {
      error_line("the reference path failed: " + ref.summary.message);
      return 1;
    }
    std::printf("reference: Riks, tolerance 1e-12, step 0.005: %zu steps, %.3f s\n", ref.lambda.size() - 1, ref_seconds);
    std::printf("%-16s %10s %12s %12s %8s %10s\n", "method", "setting", "seconds", "error", "steps", "iterations");
    std::fflush(stdout);

    std::string csv = "method,setting,seconds,error\n";
    render::Chart chart;
    chart.title = fmt::format("{}: error = max|R - R_ref| / max|R_ref|, R linear between steps",
                              fs::path(scene_file).stem().string());
    chart.xlabel = "seconds per path (median of 3 when under 1 s)";
    chart.ylabel = "reaction error";
    chart.log_x = chart.log_y = true;
    int failures = 0;
    std::vector<std::vector<Point>> results;
    for (const auto& sweep : sweeps) {
      render::Series series{sweep.legend, {}, {}, sweep.color, false, true, true};
      std::vector<Point> pts;
      for (double setting : sweep.settings) {
        const auto options = sweep.options(base, setting);
        std::vector<double> times(1);
        const Path p = trace_path(model, options, times[0]);
        if (times[0] < 1)  // short runs are noisy: the median of three
          for (int r = 0; r < 2; ++r) trace_path(model, options, times.emplace_back());
        const double seconds = io::median(times);
        double error = path_error(p, ref);
        if (!p.summary.ok()) {
          error_line(fmt::format("{} at {:g} did not reach lambda_end: {}", sweep.method, setting, p.summary.message));
          error = std::numeric_limits<double>::quiet_NaN();
          ++failures;
        }
        std::printf("%-16s %10g %12.4g %12.4g %8d %10d\n", sweep.method.c_str(), setting, seconds, error,
                    p.summary.steps, p.summary.iterations);
        std::fflush(stdout);
        csv += fmt::format("{},{},{},{}\n", sweep.method, output::number(setting), output::number(seconds),
                           output::number(error));
        series.x.push_back(seconds);
        series.y.push_back(error);
        pts.push_back({sweep.method, setting, seconds, error});
      }
      chart.series.push_back(std::move(series));
      results.push_back(std::move(pts));
    }

    const fs::path dir(out_dir);
    fs::create_directories(dir);
    io::write_atomic(dir / "work-precision.csv", csv);
    render::write_chart(dir / "work-precision", chart, 1280, 720);

    // Where each sweep reaches a given error, for the ratios of docs/performance.md.
    for (const double target : {1e-3, 1e-6}) {
      const double riks = seconds_at(results[0], target);
      std::printf("seconds to reach error %g (log-log interpolation between settings):\n", target);
      for (std::size_t k = 0; k < sweeps.size(); ++k) {
        const double t = seconds_at(results[k], target);
        if (!std::isfinite(t)) std::printf("  %-16s not reached\n", sweeps[k].method.c_str());
        else if (std::isfinite(riks)) std::printf("  %-16s %10.4g s  (%.3g x riks_step)\n", sweeps[k].method.c_str(), t, t / riks);
        else std::printf("  %-16s %10.4g s\n", sweeps[k].method.c_str(), t);
      }
    }
    double lo = INFINITY, hi = 0;
    for (const auto& pts : results)
      for (const auto& p : pts)
        if (p.error > 0) lo = std::min(lo, p.error), hi = std::max(hi, p.error);
    std::printf("errors span %.3g .. %.3g (%.2f decades); wrote %s and %s in %.1f s\n", lo, hi, std::log10(hi / lo),
                (dir / "work-precision.csv").c_str(), (dir / "work-precision.{png,svg,pdf}").c_str(),
                std::chrono::duration<double>(Clock::now() - started).count());
    return failures == 0 ? 0 : 1;
  } catch (const std::exception& e) {
    error_line(e.what());
    return 1;
  }
}

}  // namespace lagrain::app

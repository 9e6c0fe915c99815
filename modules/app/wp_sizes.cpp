// `lagrain work-precision --sizes`: speed against accuracy at realistic sizes, our methods and the peers
// a user would pick instead, every one a whole process on the same shear and its final state measured
// the same way (wp_runs.cpp) against a tight Riks reference.
module;
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <stdexcept>
#include <filesystem>
#include <limits>
#include <map>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.io;
import lagrain.scene;
import lagrain.assembly;
import lagrain.output;
import lagrain.render;

namespace fs = std::filesystem;

namespace lagrain::app {

namespace {

struct Size {
  int nx = 0, ny = 0;
  std::string name;  // "NXxNY"
};

Size parse_size(const std::string& s) {
  Size z;
  char x = 0;
  int used = 0;
  if (std::sscanf(s.c_str(), "%d%c%d%n", &z.nx, &x, &z.ny, &used) != 3 || x != 'x' || used != static_cast<int>(s.size()) ||
      z.nx < 2 || z.ny < 3)
    throw InvalidInput(fmt::format("--sizes: '{}' is not NXxNY with NX >= 2 and NY >= 3 (e.g. 100x100)", s));
  z.name = s;
  return z;
}

// One of our sweeps: its [path] keys at each setting.
struct Sweep {
  std::string method, legend;
  std::array<std::uint8_t, 3> color;
  std::vector<double> settings;
  std::string (*keys)(double setting);
};

const std::vector<Sweep>& our_sweeps() {
  static const std::vector<Sweep> sweeps = {
      {"riks_tolerance", "Riks, 5 steps of 0.2, tolerance 1e-2 ... 1e-10", {31, 119, 180}, {1e-2, 1e-4, 1e-6, 1e-8, 1e-10},
       [](double v) { return fmt::format("method = \"riks\"\nstep = 0.2\nmax_step = 1\ntolerance = {:g}\n", v); }},
      {"riks_one_step", "Riks, one step to lambda = 1, tolerance 1e-2 ... 1e-10", {23, 190, 207},
       {1e-2, 1e-4, 1e-6, 1e-8, 1e-10},
       [](double v) { return fmt::format("method = \"riks\"\nstep = 1.0\nmax_step = 1\ntolerance = {:g}\n", v); }},
      {"newton_tolerance", "load control, 5 increments of 0.2, tolerance 1e-2 ... 1e-10", {255, 127, 14},
       {1e-2, 1e-4, 1e-6, 1e-8, 1e-10},
       [](double v) { return fmt::format("method = \"newton\"\nstep = 0.2\ntolerance = {:g}\n", v); }},
      {"relax_tolerance", "relax (FIRE), 5 states, relax_tolerance 1e-2 ... 1e-6", {214, 39, 40},
       {1e-2, 1e-3, 1e-4, 1e-5, 1e-6},
       [](double v) { return fmt::format("method = \"relax\"\nstep = 0.2\nrelax_tolerance = {:g}\n", v); }},
  };
  return sweeps;
}

const std::map<std::string, std::pair<std::string, std::array<std::uint8_t, 3>>> peer_series = {
    {"scipy_tolerance", {"scipy/SuperLU Newton, 5 increments, tolerance 1e-2 ... 1e-10", {148, 103, 189}}},
    {"yade_unbalanced", {"YADE damped dynamics, unbalanced force 1e-2 ... 1e-6", {140, 86, 75}}},
};

// An empty chart series of a method or peer: its legend and colour.
render::Series series_of(const std::string& method) {
  const auto& sw = our_sweeps();
  if (const auto it = std::find_if(sw.begin(), sw.end(), [&](const Sweep& s) { return s.method == method; }); it != sw.end())
    return {it->legend, {}, {}, it->color, false, true, true};
  return {peer_series.at(method).first, {}, {}, peer_series.at(method).second, false, true, true};
}

// `program run` of one scene into dir: whole-process seconds (median of 3 under 10 s), the final state.
TimedRun run_ours(const WorkPrecisionOptions& o, const Size& z, const fs::path& dir, const std::string& method,
                  double setting, const std::string& keys) {
  fs::create_directories(dir);
  const fs::path scene = dir.string() + ".toml";
  io::write_atomic(scene, shear_scene("work-precision shear " + z.name, z.nx, z.ny, o.shift,
                                      fmt::format("lambda_end = 1.0\nmax_steps = 100000\nthreads = {}\n{}", o.threads, keys)));
  const std::vector<std::string> argv{o.program, "run", scene.string(), "--out", dir.string(), "--no-frames",
                                      "--threads", std::to_string(o.threads)};
  std::vector<double> times;
  for (int r = 0; r < o.repeats; ++r) {
    const auto p = run_process(argv, dir.string() + ".log", o.threads);
    if (p.status != 0)
      throw std::runtime_error(fmt::format("{} at {:g} on {} exited with {}: see {}.log", method, setting, z.name,
                                           p.status, dir.string()));
    times.push_back(p.seconds);
    if (p.seconds >= repeat_below_seconds) break;
  }
  const auto rows = output::read_path(dir / "path.csv");
  double its = 0;
  for (const auto& row : rows) its += row.iterations;
  return {method, setting, io::median(times), its, dir / "states" / (output::step_name(rows.back().step) + ".csv")};
}

constexpr double chart_floor = 1e-16;

struct Row {
  TimedRun run;
  StateError error;
};

// The fastest run of a sweep whose displacement error is at most `target` (NaN: none).
double seconds_to(const std::vector<Row>& rows, const std::string& method, double target) {
  double best = std::numeric_limits<double>::quiet_NaN();
  for (const auto& r : rows)
    if (r.run.method == method && r.error.displacement <= target && !(r.run.seconds >= best)) best = r.run.seconds;
  return best;
}

}  // namespace

int work_precision_sizes(const WorkPrecisionOptions& o) {
  try {
    std::vector<Size> sizes;
    for (const auto& s : o.sizes) sizes.push_back(parse_size(s));
    std::vector<std::string> peers;
    for (const auto& p : o.peers) {
      const std::string missing = peer_missing(p, o);
      if (missing.empty()) peers.push_back(p);
      else std::printf("%s: its rows are left out\n", missing.c_str());
    }
    const fs::path out(o.out_dir), work(o.work_dir);
    fs::create_directories(out);
    if (double load[1]; getloadavg(load, 1) == 1) std::printf("load average at the start: %.2f\n", load[0]);
    std::vector<std::string> methods;
    for (const auto& s : our_sweeps()) methods.push_back(s.method);
    for (const auto& p : peers) methods.push_back(p == "scipy" ? "scipy_tolerance" : "yade_unbalanced");
    std::map<std::string, std::vector<std::pair<double, double>>> to_target;  // method -> (grains, seconds)
    int failures = 0;
    for (const auto& z : sizes) {
      const fs::path dir = work / z.name;
      // The reference: Riks at tolerance 1e-12 in five steps; its model/ is every peer's input too.
      const TimedRun ref = run_ours(o, z, dir / "reference", "reference", 1e-12,
                                    "method = \"riks\"\nstep = 0.2\nmax_step = 1\ntolerance = 1e-12\n");
      scene::Scene sc;
      assembly::Model model;
      if (!load((dir / "reference.toml").string(), sc, model)) return 2;
      int contacts = 0;
      for (const auto& row : output::read_path(dir / "reference" / "path.csv")) contacts = std::max(contacts, row.contacts);
      const auto u_ref = read_unknowns(ref.state, model);
      const StateError self = state_error(model, u_ref, 1.0, u_ref, 1.0);
      std::printf("%s: %zu grains, %d free unknowns; reference (Riks, tolerance 1e-12, 5 steps) %.3f s, residual %.3g, "
                  "reaction %.17g, at most %d active contacts\n",
                  z.name.c_str(), model.grains.size(), model.free(), ref.seconds, self.residual, self.reaction_value,
                  contacts);
      std::printf("%-18s %10s %10s %12s %12s %12s %12s %10s\n", "method", "setting", "seconds", "displacement",
                  "rotation", "reaction", "residual", "iterations");
      std::fflush(stdout);
      std::vector<Row> rows;
      auto measure = [&](const TimedRun& r) {
        const StateError e = state_error(model, read_unknowns(r.state, model), 1.0, u_ref, self.reaction_value);
        std::printf("%-18s %10g %10.4g %12.4g %12.4g %12.4g %12.4g %10.0f\n", r.method.c_str(), r.setting, r.seconds,
                    e.displacement, e.rotation, e.reaction, e.residual, r.iterations);
        std::fflush(stdout);
        rows.push_back({r, e});
      };
      // A run that fails is said, counted and ends its sweep; the other sweeps and sizes go on.
      auto guarded = [&](const std::string& what, auto&& body) {
        try {
          body();
        } catch (const std::runtime_error& e) {
          error_line(fmt::format("{} on {}: {}", what, z.name, e.what()));
          ++failures;
        }
      };
      for (const auto& sweep : our_sweeps())
        guarded(sweep.method, [&] {
          for (const double v : sweep.settings) {
            const TimedRun r = run_ours(o, z, dir / fmt::format("{}-{:g}", sweep.method, v), sweep.method, v, sweep.keys(v));
            measure(r);
            if (r.seconds > o.budget) {
              std::printf("%-18s the rest of the sweep skipped: %.1f s is over the budget of %g s\n",
                          sweep.method.c_str(), r.seconds, o.budget);
              break;
            }
          }
        });
      // The peers know no contact: on a scene where it acts they would solve another problem.
      if (!peers.empty() && contacts > 0) std::printf("peers skipped: the reference has active contacts\n");
      for (const auto& p : contacts > 0 ? std::vector<std::string>{} : peers)
        guarded("peer " + p, [&] {
          for (const auto& r : p == "scipy" ? run_scipy(o, dir / "reference", dir, {0.2, 0.4, 0.6, 0.8, 1.0})
                                            : run_yade(o, dir / "reference", dir))
            measure(r);
        });

      std::string csv = "method,setting,seconds,displacement_error,rotation_error,reaction_error,residual,iterations,"
                        "grains,contacts\n";
      for (const auto& r : rows)
        csv += fmt::format("{},{},{},{},{},{},{},{},{},{}\n", r.run.method, output::number(r.run.setting),
                           output::number(r.run.seconds), output::number(r.error.displacement),
                           output::number(r.error.rotation), output::number(r.error.reaction),
                           output::number(r.error.residual), output::number(r.run.iterations), model.grains.size(),
                           r.error.contacts);
      io::write_atomic(out / fmt::format("work-precision-{}.csv", z.name), csv);
      render::Chart chart;
      chart.title = fmt::format("shear {} ({} grains): final state against Riks at tolerance 1e-12", z.name,
                                model.grains.size());
      chart.xlabel = "seconds, whole process (median of 3 when under 10 s)";
      chart.ylabel = "displacement error max|u - u_ref| / max|u_ref| (0 drawn at 1e-16)";
      chart.log_x = chart.log_y = true;
      for (const auto& m : methods) {
        render::Series series = series_of(m);
        for (const auto& r : rows)
          if (r.run.method == m)  // 0 (the reference's very state) drawn at the floor: a log axis has no 0
            series.x.push_back(r.run.seconds), series.y.push_back(std::max(r.error.displacement, chart_floor));
        chart.series.push_back(std::move(series));
        to_target[m].push_back({static_cast<double>(model.grains.size()), seconds_to(rows, m, 1e-6)});
      }
      render::write_chart(out / fmt::format("work-precision-{}", z.name), chart, 1280, 720);
      std::printf("wrote %s and .{png,svg,pdf}\n", (out / fmt::format("work-precision-{}.csv", z.name)).c_str());
    }

    // Seconds to a displacement error of 1e-6 against grains, and the fitted cost exponent.
    std::string csv = "method,grains,seconds_to_1e-6\n";
    render::Chart chart;
    chart.title = "seconds to a displacement error of 1e-6 (the fastest setting that reaches it)";
    chart.xlabel = "grains";
    chart.ylabel = "seconds, whole process";
    chart.log_x = chart.log_y = true;
    std::printf("seconds to a displacement error of 1e-6 (fastest setting reaching it), cost exponent p of seconds ~ grains^p:\n");
    for (const auto& m : methods) {
      render::Series series = series_of(m);
      double sx = 0, sy = 0, sxx = 0, sxy = 0;
      int n = 0;
      std::string line;
      for (const auto& [grains, seconds] : to_target[m]) {
        csv += fmt::format("{},{},{}\n", m, grains, output::number(seconds));
        line += std::isfinite(seconds) ? fmt::format(" {:.4g} s at {}", seconds, grains) : fmt::format(" - at {}", grains);
        if (!std::isfinite(seconds)) continue;
        series.x.push_back(grains), series.y.push_back(seconds);
        const double x = std::log(grains), y = std::log(seconds);
        sx += x, sy += y, sxx += x * x, sxy += x * y, ++n;
      }
      const double p = n >= 2 ? (n * sxy - sx * sy) / (n * sxx - sx * sx) : std::numeric_limits<double>::quiet_NaN();
      std::printf("  %-18s%s; exponent %s\n", m.c_str(), line.c_str(),
                  std::isfinite(p) ? fmt::format("{:.2f}", p).c_str() : "- (fewer than two sizes)");
      if (std::isfinite(p)) series.name += fmt::format(" (exponent {:.2f})", p);
      else if (n == 0) series.name += " (1e-6 not reached)";
      chart.series.push_back(std::move(series));
    }
    io::write_atomic(out / "work-precision-sizes.csv", csv);
    render::write_chart(out / "work-precision-sizes", chart, 1280, 720);
    std::printf("wrote %s and .{png,svg,pdf}\n", (out / "work-precision-sizes.csv").c_str());
    return failures == 0 ? 0 : 1;
  } catch (const InvalidInput& e) {
    error_line(e.what());
    return 2;
  } catch (const std::exception& e) {
    error_line(e.what());
    return 1;
  }
}

}  // namespace lagrain::app

module;
#include <unistd.h>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.scene;
import lagrain.geometry;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.continuation;
import lagrain.output;

namespace fs = std::filesystem;

namespace lagrain::app {

namespace {

std::atomic<bool> interrupted{false};
extern "C" void on_sigint(int) { interrupted = true; }

std::string read_text(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

}  // namespace

void error_line(const std::string& what) { std::fprintf(stderr, "lagrain: %s\n", what.c_str()); }

int run(const std::string& scene_file, const std::string& out_dir, bool no_frames) {
  // 1. Read and validate everything before touching the output folder.
  scene::Scene sc;
  assembly::Model model;
  try {
    sc = scene::load_scene(scene_file);
    model = assembly::build_model(sc);
  } catch (const scene::SceneError& e) {
    error_line(e.what());
    return 2;
  }
  const bool frames = sc.render.frames && !no_frames;

  // 2. Trace the path, writing each converged step as it comes.
  const bool tty = isatty(STDERR_FILENO);
  std::signal(SIGINT, on_sigint);
  try {
    output::RunWriter writer(out_dir, model, read_text(sc.file));
    std::vector<Snapshot> snapshots;
    auto observer = [&](const continuation::Step& s) {
      writer.add(s);
      snapshots.push_back({s.step, s.lambda, s.reaction, s.load_displacement, s.stretch, s.bend, s.slide,
                           s.negative_eigenvalues, s.event, s.broken, frames ? s.u : std::vector<double>{}});
      if (tty)
        std::fprintf(stderr, "\r  step %5d  lambda %-12.6g  iterations %2d  negative eigenvalues %d  %-12s", s.step,
                     s.lambda, s.iterations, s.negative_eigenvalues, continuation::event_name(s.event));
      return !interrupted.load();
    };
    const auto summary = continuation::trace(model, sc.path, observer);
    if (tty) std::fprintf(stderr, "\n");
    writer.finish(summary);
    std::printf("%s\n", summary.brief().c_str());
    std::fflush(stdout);
    draw_run(out_dir, sc, model, snapshots, frames, tty);
    if (frames) std::printf("frames: %zu PNG files in %s\n", snapshots.size(), (fs::path(out_dir) / "frames").c_str());
    if (!summary.ok()) {
      error_line(summary.message);
      return 1;
    }
    return 0;
  } catch (const std::exception& e) {
    error_line(e.what());
    return 1;
  }
}

int bench(std::vector<int> sides, int repeats) {
  if (sides.empty()) sides = {10, 100, 316};
  repeats = std::max(repeats, 1);
  std::printf("Newton iteration of a sheared square membrane (bottom clamped, top moved), median of %d\n", repeats);
  std::printf("%9s %9s %11s %12s %10s %10s %10s %10s %9s %9s\n", "grains", "unknowns", "nnz(K)", "nnz(L)",
              "assembly", "factor", "solve", "iteration", "factor%", "it/fact");
  for (int side : sides) {
    scene::Scene sc;
    sc.grains.nx = sc.grains.ny = side;
    scene::Constraint bottom, top;
    bottom.select.kind = scene::SelectKind::bottom;
    bottom.ux = bottom.uy = bottom.rotation = 0.0;
    top.select.kind = scene::SelectKind::top;
    top.ux = 1.0;
    top.uy = top.rotation = 0.0;
    sc.constraints = {bottom, top};
    using C = std::chrono::steady_clock;
    const auto s0 = C::now();
    const auto model = assembly::build_model(sc);
    const auto s1 = C::now();
    assembly::Assembler as(model);
    const auto s2 = C::now();
    linalg::SparseSolver solver;
    assembly::Evaluation ev;
    std::vector<double> u(model.dofs(), 0.0), du, rhs;
    // A deformed state: one Newton step at lambda = 0.05, so the timed matrices are not the reference one.
    assembly::apply_prescribed(model, 0.05, u);
    as.evaluate(u, 0.05, true, ev);
    solver.factorize(as.matrix());
    rhs.assign(ev.residual.size(), 0.0);
    for (std::size_t f = 0; f < rhs.size(); ++f) rhs[f] = -ev.residual[f];
    solver.solve(rhs, du);
    for (int f = 0; f < model.free(); ++f) u[model.free_dofs[f]] += du[f];
    std::fprintf(stderr, "  setup of %zu grains: model %.3f s, pattern %.3f s, symbolic analysis %.3f s (%s)\n",
                 model.grains.size(), std::chrono::duration<double>(s1 - s0).count(),
                 std::chrono::duration<double>(s2 - s1).count(), solver.stats().analyze_seconds,
                 solver.stats().ordering.c_str());
    std::vector<double> ta, tf, ts, ti;
    for (int r = 0; r < repeats; ++r) {
      const auto t0 = C::now();
      as.evaluate(u, 0.05, true, ev);
      const auto t1 = C::now();
      solver.factorize(as.matrix());
      const auto t2 = C::now();
      for (std::size_t f = 0; f < rhs.size(); ++f) rhs[f] = -ev.residual[f];
      solver.solve(rhs, du);
      const auto t3 = C::now();
      ta.push_back(std::chrono::duration<double>(t1 - t0).count());
      tf.push_back(std::chrono::duration<double>(t2 - t1).count());
      ts.push_back(std::chrono::duration<double>(t3 - t2).count());
      ti.push_back(std::chrono::duration<double>(t3 - t0).count());
    }
    const double a = median(ta), f = median(tf), s = median(ts), it = median(ti);
    std::printf("%9zu %9d %11zu %12.0f %10.4f %10.4f %10.4f %10.4f %8.1f%% %9.2f\n", model.grains.size(),
                model.free(), as.matrix().values.size(), solver.stats().factor_nonzeros, a, f, s, it,
                100 * f / it, it / f);
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace lagrain::app

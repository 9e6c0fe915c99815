module;
#include <unistd.h>
#include <algorithm>
#include <atomic>
#include <array>
#include <cmath>
#include <cstdint>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.scene;
import lagrain.geometry;
import lagrain.assembly;
import lagrain.energies;
import lagrain.linalg;
import lagrain.continuation;
import lagrain.io;
import lagrain.output;

namespace fs = std::filesystem;

namespace lagrain::app {

namespace {

std::atomic<bool> interrupted{false};
// SIGINT (Ctrl-C) and SIGTERM (kill, a batch system) alike: stop after the step, summary and charts written.
extern "C" void on_stop(int) { interrupted = true; }

}  // namespace

// Every error is one line: control characters a scene may carry in a value are escaped here, the
// one place all messages pass.
void error_line(const std::string& what) {
  std::string line;
  for (const unsigned char c : what)
    line += c == '\n' ? std::string("\\n") : c < 0x20 || c == 0x7f ? fmt::format("\\x{:02x}", c) : std::string(1, char(c));
  std::fprintf(stderr, "lagrain: %s\n", line.c_str());
}

int lock_folder(const fs::path& dir, io::FolderLock& lock) {
  try {
    lock = io::FolderLock(dir);
    return 0;
  } catch (const io::FolderBusy& e) {
    error_line(e.what());
    return 2;
  } catch (const std::exception& e) {
    error_line(e.what());
    return 1;
  }
}

namespace {

// The steps a resumed run already has, as its pictures need them: path.csv and broken.csv rows,
// the unknowns from states/ (u = x - X: to the last bit, which pictures do not see).
// The contacts of a written state at Coulomb's bound, for the frames of a resumed run: the tangential
// part of each written force against mu k (overlap - round-off), to the written digits' round-off.
std::vector<std::array<int, 2>> slipping_contacts(const assembly::Model& m, const std::vector<double>& u,
                                                  const io::Csv& contacts) {
  std::vector<std::array<int, 2>> out;
  for (const auto& row : contacts.rows) {
    const int i = std::stoi(row.at(0)), j = std::stoi(row.at(1));
    const double dx = (m.grains[j].x - m.grains[i].x) + (u[3 * j] - u[3 * i]);
    const double dy = (m.grains[j].y - m.grains[i].y) + (u[3 * j + 1] - u[3 * i + 1]);
    const double L = std::hypot(dx, dy), sum = m.grains[i].radius + m.grains[j].radius;
    const double fn = m.contact_stiffness * (sum - L - energies::contact_round_off * sum);
    const double ft = (std::stod(row.at(5)) * dx - std::stod(row.at(4)) * dy) / L;
    if (std::abs(ft) >= m.friction * fn * (1 - 1e-9)) out.push_back({i, j});
  }
  return out;
}

std::vector<Snapshot> written_steps(const fs::path& dir, const assembly::Model& m, bool with_states) {
  std::vector<Snapshot> out;
  for (const output::PathRow& r : output::read_path(dir / "path.csv")) {
    Snapshot s;
    s.step = r.step, s.lambda = r.lambda, s.stretch = r.stretch, s.bend = r.bend, s.slide = r.slide;
    s.reaction = r.reaction, s.negative_eigenvalues = r.negative_eigenvalues, s.event = r.event;
    s.load_displacement = r.load_displacement;
    s.contact = r.contact;
    if (with_states) {
      const fs::path file = dir / "states" / (output::step_name(s.step) + ".csv");
      const auto st = output::read_state(file);
      if (st.x.size() != m.grains.size())
        throw std::runtime_error(fmt::format("{}: {} grains, the model has {}", file.string(), st.x.size(), m.grains.size()));
      s.u.resize(m.dofs());
      for (std::size_t k = 0; k < m.grains.size(); ++k)
        s.u[3 * k] = st.x[k] - m.grains[k].x, s.u[3 * k + 1] = st.y[k] - m.grains[k].y, s.u[3 * k + 2] = st.rotation[k];
      const fs::path contacts = dir / "states" / fmt::format("contacts-{:05d}.csv", s.step);
      if (m.friction > 0 && fs::exists(contacts)) s.slipping = slipping_contacts(m, s.u, io::read_csv(contacts));
    }
    out.push_back(std::move(s));
  }
  for (const auto& row : io::read_csv(dir / "model" / "broken.csv").rows)
    for (auto& s : out)
      if (s.step == std::stoi(row.at(1))) s.broken.push_back(std::stoi(row.at(0)));
  return out;
}

}  // namespace

bool load(const std::string& scene_file, scene::Scene& sc, assembly::Model& model) {
  try {
    sc = scene::load_scene(scene_file);
    model = assembly::build_model(sc);
    return true;
  } catch (const scene::SceneError& e) {
    error_line(e.what());
  } catch (const std::exception& e) {  // e.g. out of memory while building: still refused, not a crash
    error_line(fmt::format("{}: cannot build the model: {}", scene_file, e.what()));
  }
  return false;
}

namespace {

int run_here(const std::string& scene_file, const std::string& out_dir, const RunOptions& options) {
  const bool quiet = options.quiet;
  // 1. Read and validate everything before touching the output folder.
  scene::Scene sc;
  assembly::Model model;
  if (!load(scene_file, sc, model)) return 2;
  if (sc.path.factorization == scene::Factorization::mumps && !linalg::mumps_built()) {
    error_line(fmt::format("{}: key 'path.factorization': \"mumps\" asked for, but this lagrain was built without "
                           "MUMPS (install libmumps-dev and libopenmpi-dev, then tools/setup)", sc.file.string()));
    return 2;
  }
  const bool frames = sc.render.frames && options.frames;
  const bool vtk = sc.output.vtk || options.vtk;
  linalg::use_threads(options.threads > 0 ? options.threads : sc.path.threads);
  // Relaxation keeps no checkpoint: each lambda's FIRE run starts from the last state anyway.
  if (options.resume && sc.path.method == scene::Method::relax) {
    error_line(fmt::format("--resume: {}: method = \"relax\" keeps no checkpoint; run the scene again without --resume",
                           sc.file.string()));
    return 2;
  }
  const fs::path dir = out_dir;
  if (options.resume && !fs::exists(dir / "scene.toml")) {
    error_line(fmt::format("--resume: {} holds no run to resume (no scene.toml)", dir.string()));
    return 2;
  }
  // One run per folder, taken before anything in it is read or written: a live run's files are its own.
  io::FolderLock lock;
  if (const int status = lock_folder(dir, lock)) return status;
  // A resumed run must be the same scene: the folder's copy of it says.
  continuation::Checkpoint checkpoint;
  if (options.resume) {
    try {
      if (io::read_all(dir / "scene.toml") != io::read_all(sc.file)) {
        error_line(fmt::format("--resume: {} holds a run of another scene ({} differs from {})", dir.string(),
                               (dir / "scene.toml").string(), sc.file.string()));
        return 2;
      }
      checkpoint = output::read_checkpoint(dir / "checkpoint.bin", model);
    } catch (const std::exception& e) {
      error_line(fmt::format("--resume: {}", e.what()));
      return 2;
    }
  }
  interrupted = false;  // a Ctrl-C stops this run, not the next one of a gallery

  // 2. Trace the path, writing each converged step as it comes.
  const bool tty = !quiet && isatty(STDERR_FILENO);
  std::signal(SIGINT, on_stop);
  std::signal(SIGTERM, on_stop);
  try {
    output::RunWriter writer = options.resume ? output::RunWriter(out_dir, model, checkpoint.step)
                                              : output::RunWriter(out_dir, model, io::read_all(sc.file));
    std::vector<Snapshot> snapshots;
    if (options.resume) snapshots = written_steps(out_dir, model, frames);
    if (vtk) fs::create_directories(fs::path(out_dir) / "vtk");
    auto observer = [&](const continuation::Step& s) {
      writer.add(s);
      if (vtk) output::write_vtk_step(out_dir, model, s.step, s.lambda, s.u, writer.broken(), s.friction.get());
      snapshots.push_back({s.step, s.lambda, s.reaction, s.load_displacement, s.stretch, s.bend, s.slide,
                           s.negative_eigenvalues, s.event, s.broken, frames ? s.u : std::vector<double>{}, s.contact, {}});
      if (s.friction)
        for (const auto& c : s.friction->contacts)
          if (c.slipping) snapshots.back().slipping.push_back({c.i, c.j});
      if (tty)
        std::fprintf(stderr, "\r  step %5d  lambda %-12.6g  iterations %2d  negative eigenvalues %d  %-12s", s.step,
                     s.lambda, s.iterations, s.negative_eigenvalues, continuation::event_name(s.event));
      return !interrupted.load();
    };
    const auto save = [&](const continuation::Checkpoint& c) { writer.checkpoint(c); };
    const auto summary = continuation::trace(model, sc.path, observer, save, options.resume ? &checkpoint : nullptr);
    if (tty) std::fprintf(stderr, "\n");
    writer.finish(summary);
    if (vtk) {  // every step of path.csv whose files exist (a resumed run may have started without)
      std::vector<int> written;
      for (const auto& s : snapshots)
        if (fs::exists(fs::path(out_dir) / "vtk" / fmt::format("grains-{:05d}.vtp", s.step))) written.push_back(s.step);
      output::write_vtk_collections(out_dir, written);
    }
    if (!quiet) std::printf("%s\n", summary.brief().c_str());
    std::fflush(stdout);
    draw_run(out_dir, sc, model, snapshots, frames, tty);  // while the writer's last files go out
    writer.close();
    if (frames && !quiet) std::printf("frames: %zu PNG files in %s\n", snapshots.size(), (fs::path(out_dir) / "frames").c_str());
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

}  // namespace

int run(const std::string& scene_file, const std::string& out_dir, const RunOptions& options) {
  return on_ranks(scene_file, [&] { return run_here(scene_file, out_dir, options); });
}

namespace {

// Peak resident memory of this process so far (Linux VmHWM), in MiB.
double peak_mib() { return linalg::own_peak_mib(false); }

}  // namespace

scene::Scene sheared(int side) {
  scene::Scene sc;
  sc.file = "bench";
  sc.grains.nx = sc.grains.ny = side;
  scene::Constraint bottom, top;
  bottom.select.kind = scene::SelectKind::bottom;
  bottom.ux = bottom.uy = bottom.rotation = 0.0;
  top.select.kind = scene::SelectKind::top;
  top.ux = 0.1 * side;
  top.uy = top.rotation = 0.0;
  sc.constraints = {bottom, top};
  sc.render.frames = false;
  return sc;
}

namespace {

using Clock = std::chrono::steady_clock;
double seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

}  // namespace

double since(Clock::time_point t0) { return seconds(t0, Clock::now()); }

int bench(const BenchOptions& o) {
  if (o.factorizations) {
    // The serving ranks share this machine's cores with rank 0 (which sets its own per solver).
    linalg::use_threads(std::max(1, linalg::available_cores() / linalg::launched_ranks()));
    return on_ranks("", [&] { return bench_factorizations(o); });
  }
  const linalg::Threads threads = linalg::use_threads(o.threads);
  if (o.load) return bench_load(o, threads);
  if (o.jammed) return bench_jammed(o.counts);
  if (o.friction) return bench_friction(o.sides, o.repeats);
  std::vector<int> sides = o.sides.empty() ? std::vector<int>{10, 100, 316} : o.sides;
  const int repeats = std::max(o.repeats, 1);
  if (o.step) {
    // One whole Riks step (tangent, predictor, corrector, inertia) of each membrane.
    std::printf("One Riks equilibrium step of a sheared square membrane (step 0.01)\n");
    std::printf("%9s %10s %10s %10s %12s %12s\n", "grains", "unknowns", "setup s", "step s", "iterations", "peak MiB");
    for (int side : sides) {
      const auto t0 = Clock::now();
      const auto sc = sheared(side);
      const auto model = assembly::build_model(sc);
      const auto t1 = Clock::now();
      scene::PathOptions p;
      p.step = 0.01;
      p.max_steps = 1;
      const auto summary = continuation::trace(model, p, nullptr);
      const auto t2 = Clock::now();
      std::printf("%9zu %10d %10.2f %10.2f %12d %12.0f\n", model.grains.size(), model.free(), seconds(t0, t1),
                  seconds(t1, t2), summary.iterations, peak_mib());
      std::printf("  %s\n", summary.brief().c_str());
      std::fflush(stdout);
    }
    return 0;
  }
  std::printf("Newton iteration of a sheared square membrane (bottom clamped, top moved), median of %d\n", repeats);
  std::printf("%9s %9s %-19s %11s %12s %9s %9s %8s %9s %8s %8s %9s\n", "grains", "unknowns", "solver", "nnz(K)",
              "nnz(L)", "setup s", "assemb s", "factor s", "solve s", "iter s", "fact %", "peak MiB");
  std::vector<double> fit_n, fit_t;
  for (int side : sides) {
    const auto s0 = Clock::now();
    const auto model = assembly::build_model(sheared(side));
    assembly::Assembler as(model);
    const auto s1 = Clock::now();
    for (auto backend : o.backends) {
      if (backend != linalg::Backend::automatic && model.free() > o.max_free_for_variants) continue;
      linalg::SparseSolver solver({backend});
      assembly::Evaluation ev;
      std::vector<double> u(model.dofs(), 0.0), du, rhs;
      // A deformed state: one Newton step at lambda = 0.05, so the timed matrices are not the reference one.
      const auto a0 = Clock::now();
      assembly::apply_prescribed(model, 0.05, u);
      as.evaluate(u, 0.05, true, ev);
      solver.factorize(as.matrix());
      const double analysis = solver.stats().analyze_seconds;
      rhs.assign(ev.residual.size(), 0.0);
      for (std::size_t f = 0; f < rhs.size(); ++f) rhs[f] = -ev.residual[f];
      solver.solve(rhs, du);
      for (int f = 0; f < model.free(); ++f) u[model.free_dofs[f]] += du[f];
      (void)a0;
      std::vector<double> ta, tf, ts, ti;
      for (int r = 0; r < repeats; ++r) {
        const auto t0 = Clock::now();
        as.evaluate(u, 0.05, true, ev);
        const auto t1 = Clock::now();
        solver.factorize(as.matrix());
        const auto t2 = Clock::now();
        for (std::size_t f = 0; f < rhs.size(); ++f) rhs[f] = -ev.residual[f];
        solver.solve(rhs, du);
        const auto t3 = Clock::now();
        ta.push_back(seconds(t0, t1));
        tf.push_back(seconds(t1, t2));
        ts.push_back(seconds(t2, t3));
        ti.push_back(seconds(t0, t3));
      }
      const double a = io::median(ta), f = io::median(tf), sv = io::median(ts), it = io::median(ti);
      std::printf("%9zu %9d %-19s %11zu %12.0f %9.3f %9.4f %8.4f %9.4f %8.4f %7.1f%% %9.0f\n", model.grains.size(),
                  model.free(), linalg::backend_name(backend), as.matrix().values.size(), solver.stats().factor_nonzeros,
                  seconds(s0, s1) + analysis, a, f, sv, it, 100 * f / it, peak_mib());
      if (backend == linalg::Backend::automatic) {  // the default: the one the goals are about
        std::printf("%9s %9s %-19s iteration / factorisation = %.3f, ordering %s\n", "", "", "", it / f,
                    solver.stats().ordering.c_str());
        if (model.grains.size() >= 10000) fit_n.push_back(std::log(double(model.free()))), fit_t.push_back(std::log(it));
      }
      std::fflush(stdout);
    }
  }
  if (fit_n.size() >= 2) {  // least squares of log(seconds) on log(unknowns)
    double mn = 0, mt = 0;
    for (std::size_t k = 0; k < fit_n.size(); ++k) mn += fit_n[k], mt += fit_t[k];
    mn /= fit_n.size(), mt /= fit_n.size();
    double sxy = 0, sxx = 0;
    for (std::size_t k = 0; k < fit_n.size(); ++k) sxy += (fit_n[k] - mn) * (fit_t[k] - mt), sxx += (fit_n[k] - mn) * (fit_n[k] - mn);
    std::printf("fitted: seconds per iteration ~ unknowns^%.2f (the default solver, 10^4 grains and up)\n", sxy / sxx);
  }
  // Contact (issue 11): the same path with contact on and off, alternately, in one run.
  {
    const int side = 100, steps = 5;
    std::vector<double> ratio, on_s, off_s, on_a, off_a;
    int contacts = 0, analyses = 0;
    for (int r = 0; r < repeats; ++r) {
      double t[2];
      for (int k = 0; k < 2; ++k) {
        const int on = k ^ (r % 2);  // alternate which goes first: a busy machine drifts
        auto sc = sheared(side);
        sc.contact.enabled = on;
        const auto model = assembly::build_model(sc);
        scene::PathOptions p;
        p.max_steps = steps;
        const auto t0 = Clock::now();
        const auto summary = continuation::trace(model, p, [&](const continuation::Step& s) {
          if (on) contacts = std::max(contacts, s.contacts);
          return true;
        });
        t[on] = seconds(t0, Clock::now());
        (on ? on_a : off_a).push_back(summary.assemble_seconds);  // detection is part of assembly
        if (on) analyses = summary.analyses;
      }
      on_s.push_back(t[1]), off_s.push_back(t[0]), ratio.push_back(t[1] / t[0]);
    }
    std::printf("contact on / off, %d x %d shear without failure, %d Riks steps, median of %d: %.3f s / %.3f s, "
                "median ratio %.3f; assembly %.3f s / %.3f s (%d active contacts at most, %d symbolic analyses)\n",
                side, side, steps, repeats, io::median(on_s), io::median(off_s), io::median(ratio), io::median(on_a), io::median(off_a),
                contacts, analyses);
    std::fflush(stdout);
  }
  bench_frames(100000, 1280, 720, 5);  // drawing and writing a frame: the other per-step cost
  return 0;
}

}  // namespace lagrain::app

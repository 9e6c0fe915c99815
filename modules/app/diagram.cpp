// `lagrain diagram`: the whole bifurcation diagram of a scene. The primary path, then from every
// simple bifurcation met both halves of the new branch, recursively, each an ordinary run folder
// under DIR; DIR/diagram.csv lists the branches, DIR/points.csv every state with its solution
// measures, and DIR/diagram.png draws them: lambda against a measure that tells the branches apart.
module;
#include <unistd.h>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <charconv>
#include <cstdio>
#include <deque>
#include <exception>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.scene;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.continuation;
import lagrain.output;
import lagrain.render;
import lagrain.io;

namespace fs = std::filesystem;

namespace lagrain::app {

namespace {

// Two bifurcation points are one when their states agree to this, relative to the state's size
// (where a branch meets another, the located point's own departure goes as the square root of
// the location's 1e-7 in lambda).
constexpr double same_point = 1e-4;
// A branch that reaches a known point along a direction within acos(0.5) of one a traced branch
// left it by (or the opposite of one it arrived by) is not traced again.
constexpr double same_direction = 0.5;

struct Point {
  int branch = 0, step = 0;
  double lambda = 0;
  std::vector<double> u, tangent;  // all unknowns; free components of the tangent there
};

struct Branch {
  int id = 0, parent = -1, from_step = 0;
  double from_lambda = 0;
  int direction = 0;  // +1 / -1: the two halves of the new branch; 0 for the primary
  continuation::PathState seed;
  bool primary = false;
};

struct Traced {
  continuation::Summary summary;
  std::vector<Snapshot> steps;
  std::string end;
  int rejoined = -1, rejoined_step = 0;  // the branch it came back to, and that branch's step
};

double distance(const std::vector<double>& a, const std::vector<double>& b) {
  double d = 0;
  for (std::size_t k = 0; k < a.size(); ++k) d += (a[k] - b[k]) * (a[k] - b[k]);
  return std::sqrt(d);
}

double cosine(const std::vector<double>& a, const std::vector<double>& b) {
  double ab = 0, aa = 0, bb = 0;
  for (std::size_t k = 0; k < a.size(); ++k) ab += a[k] * b[k], aa += a[k] * a[k], bb += b[k] * b[k];
  return aa > 0 && bb > 0 ? ab / std::sqrt(aa * bb) : 0;
}

bool near(const assembly::Model& m, const Point& p, const std::vector<double>& u, double lambda) {
  double size = 0;
  for (double v : p.u) size += v * v;
  const double scale = std::max(std::sqrt(size), m.length_scale);
  return distance(p.u, u) <= same_point * scale && std::abs(p.lambda - lambda) <= same_point * std::max(std::abs(p.lambda), 1e-12);
}

// One branch into its run folder: the path state (a branch point) or the reference state; stops
// when a bifurcation it meets is one another branch met (it came back to a known point).
Traced trace_branch(const fs::path& dir, const scene::Scene& sc, const scene::PathOptions& path,
                    const assembly::Model& model, const std::string& scene_text, const Branch& b,
                    std::vector<Point>& known, std::vector<Point>& arrivals, bool frames, bool tty) {
  const io::FolderLock lock(dir);  // each branch an ordinary run folder, locked as `run` locks its own
  output::RunWriter writer(dir, model, scene_text);
  Traced t;
  auto observer = [&](const continuation::Step& s) {
    writer.add(s);
    t.steps.push_back({s.step, s.lambda, s.reaction, s.load_displacement, s.stretch, s.bend, s.slide,
                       s.negative_eigenvalues, s.event, s.broken, s.u});
    if (tty)
      std::fprintf(stderr, "\r  branch %2d  step %5d  lambda %-12.6g  negative eigenvalues %d  %-12s", b.id, s.step,
                   s.lambda, s.negative_eigenvalues, continuation::event_name(s.event));
    if (s.event != continuation::Event::bifurcation) return true;
    for (const auto& p : known)  // of another branch: one branch's close crossings are not a return
      if (p.branch != b.id && near(model, p, s.u, s.lambda)) {
        t.end = fmt::format("rejoined branch {} at its step {}", p.branch, p.step);
        t.rejoined = p.branch, t.rejoined_step = p.step;
        arrivals.push_back({b.id, s.step, s.lambda, s.u, s.tangent});
        return false;
      }
    known.push_back({b.id, s.step, s.lambda, s.u, s.tangent});
    return true;
  };
  const auto save = [&](const continuation::PathState& c) { writer.checkpoint(c); };
  t.summary = continuation::trace(model, path, observer, save, b.primary ? nullptr : &b.seed);
  if (t.rejoined >= 0) {  // the observer stopped it: summary.txt says why, as diagram.csv does
    t.summary.termination = continuation::Termination::rejoined;
    t.summary.message = t.end + " (a bifurcation point another branch met; the diagram goes on from there)";
  }
  if (tty) std::fprintf(stderr, "\n");
  writer.finish(t.summary);
  draw_run(dir, sc, model, t.steps, frames, false);
  writer.close();
  if (t.rejoined < 0) t.end = continuation::termination_name(t.summary.termination);
  return t;
}

// Whether the half of a new branch leaving `seed` has been traced already: a branch arrived at
// that point along it (tangent opposite), or one left it in that direction.
bool covered(const assembly::Model& m, const continuation::PathState& seed, const std::vector<Point>& arrivals,
             const std::vector<Branch>& traced) {
  for (const auto& a : arrivals)
    if (near(m, a, seed.u, seed.lambda) && cosine(a.tangent, seed.tangent) < -same_direction) return true;
  for (const auto& b : traced)
    if (!b.primary && distance(b.seed.u, seed.u) <= same_point * std::max(1.0, m.length_scale) &&
        cosine(b.seed.tangent, seed.tangent) > same_direction)
      return true;
  return false;
}

constexpr std::array<std::array<std::uint8_t, 3>, 8> palette{{{31, 119, 180}, {255, 127, 14}, {44, 160, 44},
                                                              {148, 103, 189}, {140, 86, 75}, {227, 119, 194},
                                                              {23, 190, 207}, {188, 189, 34}}};

// What the diagram plots lambda against (--measure).
struct Measure {
  enum class Kind { amplitude, load_displacement, grain } kind = Kind::amplitude;
  int grain = 0, component = 0;  // Kind::grain: its id, and 0 x, 1 y, 2 rotation
  std::string name;
};

constexpr const char* measures = "amplitude, load_displacement or grain:ID:x|y|rotation";
constexpr std::array<const char*, 3> components{"x", "y", "rotation"};

// --measure NAME against the model: throws InvalidInput naming the value.
Measure parse_measure(const std::string& name, const assembly::Model& m) {
  Measure out{Measure::Kind::amplitude, 0, 0, name};
  if (name == "amplitude") return out;
  out.kind = Measure::Kind::load_displacement;
  if (name == "load_displacement") return out;
  out.kind = Measure::Kind::grain;
  const auto cells = split_cells(name, ':');
  const auto component = cells.size() == 3 ? std::find(components.begin(), components.end(), cells[2]) : components.end();
  const char* last = cells.size() == 3 ? cells[1].data() + cells[1].size() : nullptr;
  if (cells.size() != 3 || cells[0] != "grain" || component == components.end() || cells[1].empty() ||
      std::from_chars(cells[1].data(), last, out.grain).ptr != last)
    throw InvalidInput(fmt::format("--measure: '{}' is not a measure ({})", name, measures));
  if (out.grain < 0 || out.grain >= static_cast<int>(m.grains.size()))
    throw InvalidInput(fmt::format("--measure: '{}': no grain {} (the scene's grains are 0..{})", name, out.grain,
                                   m.grains.size() - 1));
  out.component = static_cast<int>(component - components.begin());
  return out;
}

// The amplitude's direction, weighted: w_f phi_f for the critical mode phi of the diagram's first
// bifurcation, unit in the arc-length metric and signed so that the "+1" half leaves along it
// (then amplitude = sum_f w_f phi_f u_f). Empty when the primary met no simple bifurcation.
std::vector<double> weighted_mode(const assembly::Model& m, const std::vector<Traced>& traced) {
  if (traced.empty() || traced[0].summary.branch_points.empty()) return {};
  const continuation::PathState& bp = traced[0].summary.branch_points.front();
  const std::vector<double> w = continuation::free_weights(m);
  if (bp.mode.size() != w.size() || bp.tangent.size() != w.size()) return {};  // pinning changed the split
  double norm = 0, along = 0;
  for (std::size_t f = 0; f < w.size(); ++f) norm += w[f] * bp.mode[f] * bp.mode[f], along += w[f] * bp.mode[f] * bp.tangent[f];
  if (!(norm > 0)) return {};
  std::vector<double> wm(w.size());
  for (std::size_t f = 0; f < w.size(); ++f) wm[f] = (along < 0 ? -1 : 1) * w[f] * bp.mode[f] / std::sqrt(norm);
  return wm;
}

double amplitude(const assembly::Model& m, const std::vector<double>& wm, const std::vector<double>& u) {
  double a = 0;
  for (std::size_t f = 0; f < wm.size(); ++f) a += wm[f] * u[m.free_dofs[f]];
  return a;
}

double measure_of(const assembly::Model& m, const Measure& measure, const std::vector<double>& wm, const Snapshot& s) {
  switch (measure.kind) {
    case Measure::Kind::amplitude: return amplitude(m, wm, s.u);
    case Measure::Kind::load_displacement: return s.load_displacement;
    default: return s.u[3 * measure.grain + measure.component];
  }
}

// DIR/points.csv: one row per state of every branch; a grain's measure adds its own last column.
std::string points_csv(const assembly::Model& m, const Measure& measure, const std::vector<double>& wm,
                       const std::vector<Traced>& traced) {
  const bool grain = measure.kind == Measure::Kind::grain;
  std::string csv = "branch,step,lambda,load_displacement,amplitude,negative_eigenvalues" + (grain ? "," + measure.name : "") + "\n";
  for (std::size_t b = 0; b < traced.size(); ++b)
    for (const Snapshot& s : traced[b].steps) {
      csv += fmt::format("{},{},{},{},{},{}", b, s.step, output::number(s.lambda), output::number(s.load_displacement),
                         wm.empty() ? "" : output::number(amplitude(m, wm, s.u)), s.negative_eigenvalues);
      csv += grain ? "," + output::number(measure_of(m, measure, wm, s)) + "\n" : "\n";
    }
  return csv;
}

// Where a branch starts and how it ends, for its legend entry (short: the legend must find room).
std::string branch_label(const Branch& b, const Traced& t) {
  const std::string end = t.rejoined >= 0 ? fmt::format("rejoined {} at step {}", t.rejoined, t.rejoined_step) : t.end;
  if (b.primary) return fmt::format("0: primary, {}", end);
  return fmt::format("{}: {} from {} at step {}, {}", b.id, b.direction > 0 ? "+" : "-", b.parent, b.from_step, end);
}

// One panel: every branch at xy, one colour each, stable solid, unstable dashed, critical points
// marked; with a legend (each branch's start and end, the line styles, the marks) or without.
render::Chart panel(const std::vector<Branch>& done, const std::vector<Traced>& traced, const Projection& xy, bool legend) {
  render::Chart c;
  render::Series limits{"limit point", {}, {}, {214, 39, 40}, false, false, true};
  render::Series bifs{"bifurcation", {}, {}, {0, 0, 0}, false, false, true};
  for (std::size_t b = 0; b < traced.size(); ++b) {
    const auto colour = palette[b % palette.size()];
    PathSeries p{{"", {}, {}, colour}, {"", {}, {}, colour, true}, {}, {}};
    add_path(traced[b].steps, xy, p);
    const auto drawn = [](const render::Series& s) { return std::count_if(s.x.begin(), s.x.end(), [](double v) { return std::isfinite(v); }); };
    if (legend)  // its sample drawn as most of it is
      (drawn(p.stable) >= drawn(p.unstable) ? p.stable : p.unstable).name = branch_label(done[b], traced[b]);
    c.series.push_back(p.stable);
    c.series.push_back(p.unstable);
    limits.x.insert(limits.x.end(), p.limits.x.begin(), p.limits.x.end());
    limits.y.insert(limits.y.end(), p.limits.y.begin(), p.limits.y.end());
    bifs.x.insert(bifs.x.end(), p.bifurcations.x.begin(), p.bifurcations.x.end());
    bifs.y.insert(bifs.y.end(), p.bifurcations.y.begin(), p.bifurcations.y.end());
  }
  if (legend)  // legend entries only: the line styles
    for (const bool dashed : {false, true})
      c.series.push_back({dashed ? "unstable" : "stable", {}, {}, {90, 90, 90}, dashed});
  for (auto* s : {&limits, &bifs})
    if (!s->x.empty()) {
      if (!legend) s->name.clear();
      c.series.push_back(*s);
    }
  return c;
}

// diagram.png: lambda against the measure, with the branches' legend; beside it the path chart's
// projection (lambda against f.u, or the reaction against lambda), where folds show, unless the
// measure is that projection already. Without a mode (no bifurcation) the amplitude is no measure:
// the path chart's projection alone.
render::Figure diagram_figure(const scene::Scene& sc, const assembly::Model& m, const std::vector<Branch>& done,
                              const std::vector<Traced>& traced, const Measure& measure, const std::vector<double>& wm) {
  const std::string title = sc.title.empty() ? std::string("bifurcation diagram") : sc.title;
  const PathAxes axes = path_axes(m);
  render::Figure f;
  const bool measured = measure.kind != Measure::Kind::amplitude || !wm.empty();
  if (measured) {
    render::Chart c = panel(done, traced, [&](const Snapshot& s) { return std::array{measure_of(m, measure, wm, s), s.lambda}; }, true);
    c.title = title + ": bifurcation diagram";
    c.ylabel = "lambda";
    c.xlabel = measure.kind == Measure::Kind::amplitude
                   ? fmt::format("amplitude along the critical mode at lambda = {:.4g}",
                                 traced[0].summary.branch_points.front().lambda)
               : measure.kind == Measure::Kind::load_displacement
                   ? "load displacement f.u"
                   : fmt::format("grain {}: {}", measure.grain, measure.component == 2 ? "rotation" : std::string("displacement ") + components[measure.component]);
    f.panels.push_back(c);
  }
  if (!measured || measure.kind != Measure::Kind::load_displacement || axes.moves) {
    render::Chart c = panel(done, traced, axes.xy, !measured);
    c.title = measured ? axes.ylabel + " against " + axes.xlabel : title + ": bifurcation diagram";
    c.xlabel = axes.xlabel;
    c.ylabel = axes.ylabel;
    c.auto_log_x = axes.moves;  // as the path chart
    f.panels.push_back(c);
  }
  if (f.panels.size() == 2) f.shares = {3, 2};
  return f;
}

}  // namespace

int diagram(const std::string& scene_file, const std::string& out_dir, const DiagramOptions& options) {
  // 1. Read and validate everything before touching the output folder.
  scene::Scene sc;
  assembly::Model model;
  std::string scene_text;
  try {
    sc = scene::load_scene(scene_file);
    model = assembly::build_model(sc);
    scene_text = output::read_all(sc.file);
  } catch (const std::exception& e) {
    error_line(e.what());
    return 2;
  }
  Measure measure;
  try {
    measure = parse_measure(options.measure, model);
  } catch (const InvalidInput& e) {
    error_line(e.what());
    return 2;
  }
  if (options.max_branches < 1) {
    error_line(fmt::format("--max-branches: must be at least 1, got {}", options.max_branches));
    return 2;
  }
  if (sc.path.method != scene::Method::riks) {
    error_line(fmt::format("{}: diagram needs [path] method = \"riks\" (only arc length follows branches)", scene_file));
    return 2;
  }
  linalg::use_threads(sc.path.threads);  // as `run` does without --threads
  const bool frames = sc.render.frames && options.frames;
  const bool tty = !options.quiet && isatty(STDERR_FILENO);
  scene::PathOptions path = sc.path;
  path.branch = scene::Branch::stay;  // every branch stays on itself; the diagram takes the new ones
  io::FolderLock lock;
  if (const int status = lock_folder(out_dir, lock)) return status;

  // 2. The primary path, then both halves of every new branch met, breadth first.
  try {
    std::vector<Point> known, arrivals;
    std::vector<Branch> done;
    std::vector<Traced> traced;
    std::deque<Branch> queue{Branch{0, -1, 0, 0, 0, {}, true}};
    std::string csv = "branch,parent,from_step,from_lambda,direction,steps,final_lambda,end,folder\n";
    bool failed = false;
    while (!queue.empty() && static_cast<int>(done.size()) < options.max_branches) {
      Branch b = queue.front();
      queue.pop_front();
      if (!b.primary && covered(model, b.seed, arrivals, done)) continue;
      b.id = static_cast<int>(done.size());
      const std::string folder = fmt::format("branch-{:02d}", b.id);
      Traced t = trace_branch(fs::path(out_dir) / folder, sc, path, model, scene_text, b, known, arrivals, frames, tty);
      const bool ok = t.summary.ok() || t.summary.termination == continuation::Termination::step_limit ||
                      t.summary.termination == continuation::Termination::rejoined;
      failed = failed || !ok;
      csv += fmt::format("{},{},{},{},{},{},{},{},{}\n", b.id, b.parent, b.from_step, output::number(b.from_lambda),
                         b.direction, t.summary.steps, output::number(t.summary.final_lambda), t.end, folder);
      if (!options.quiet)
        std::printf("branch %d (from branch %d, step %d): %s\n", b.id, b.parent, b.from_step, t.summary.brief().c_str());
      for (const auto& bp : t.summary.branch_points)
        for (int direction : {1, -1}) {
          Branch child{0, b.id, 0, bp.lambda, direction, bp, false};
          for (const auto& p : known)
            if (p.branch == b.id && near(model, p, bp.u, bp.lambda)) child.from_step = p.step;
          if (direction < 0) {
            for (double& v : child.seed.tangent) v = -v;
            child.seed.tangent_lambda = -child.seed.tangent_lambda;
            child.seed.lambda_sign = -child.seed.lambda_sign;
          }
          queue.push_back(child);
        }
      done.push_back(b);
      traced.push_back(std::move(t));
    }
    output::write_atomic(fs::path(out_dir) / "diagram.csv", csv);
    const std::vector<double> wm = weighted_mode(model, traced);
    output::write_atomic(fs::path(out_dir) / "points.csv", points_csv(model, measure, wm, traced));
    const render::Figure figure = diagram_figure(sc, model, done, traced, measure, wm);
    render::write_figure(fs::path(out_dir) / "diagram", figure, sc.render.width, sc.render.height);  // .png, .svg, .pdf
    if (options.figure) *options.figure = figure;
    if (frames)  // an animation of each branch beside diagram.png, as the gallery makes them
      for (std::size_t b = 0; b < traced.size(); ++b) {
        const fs::path folder = fs::path(out_dir) / fmt::format("branch-{:02d}", b);
        std::vector<fs::path> pictures;
        for (const Snapshot& s : traced[b].steps) pictures.push_back(folder / "frames" / (output::step_name(s.step) + ".png"));
        if (!pictures.empty()) write_animation(pictures, fs::path(folder).concat("-anim.png"));
      }
    if (!options.quiet)
      std::printf("diagram: %zu branches in %s (diagram.csv, points.csv, diagram.png%s)\n", traced.size(), out_dir.c_str(),
                  frames ? ", branch-NN-anim.png" : "");
    return failed ? 1 : 0;
  } catch (const std::exception& e) {
    error_line(e.what());
    return 1;
  }
}

}  // namespace lagrain::app

// `lagrain diagram`: the whole bifurcation diagram of a scene. The primary path, then from every
// simple bifurcation met both halves of the new branch, recursively, each an ordinary run folder
// under DIR; DIR/diagram.csv lists the branches and DIR/diagram.png draws them on one chart.
module;
#include <unistd.h>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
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
  bool rejoined = false;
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
        arrivals.push_back({b.id, s.step, s.lambda, s.u, s.tangent});
        rejoined = true;
        return false;
      }
    known.push_back({b.id, s.step, s.lambda, s.u, s.tangent});
    return true;
  };
  const auto save = [&](const continuation::PathState& c) { writer.checkpoint(c); };
  t.summary = continuation::trace(model, path, observer, save, b.primary ? nullptr : &b.seed);
  if (rejoined) {  // the observer stopped it: summary.txt says why, as diagram.csv does
    t.summary.termination = continuation::Termination::rejoined;
    t.summary.message = t.end + " (a bifurcation point another branch met; the diagram goes on from there)";
  }
  if (tty) std::fprintf(stderr, "\n");
  writer.finish(t.summary);
  draw_run(dir, sc, model, t.steps, frames, false);
  writer.close();
  if (!rejoined) t.end = continuation::termination_name(t.summary.termination);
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

// All branches on one chart: one colour per branch, stable solid, unstable dashed, critical points marked.
render::Chart diagram_chart(const scene::Scene& sc, const assembly::Model& m, const std::vector<Traced>& branches) {
  const bool moves = std::any_of(m.ubar.begin(), m.ubar.end(), [](double v) { return v != 0.0; });
  render::Chart c;
  c.title = (sc.title.empty() ? std::string("bifurcation diagram") : sc.title) + ": all branches";
  c.xlabel = moves ? "lambda" : "load displacement f.u";
  c.ylabel = moves ? "reaction R" : "lambda";
  render::Series limits{"limit point", {}, {}, {214, 39, 40}, false, false, true};
  render::Series bifs{"bifurcation", {}, {}, {0, 0, 0}, false, false, true};
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (std::size_t b = 0; b < branches.size(); ++b) {
    const auto colour = palette[b % palette.size()];
    render::Series stable{fmt::format("branch {}", b), {}, {}, colour}, unstable{"", {}, {}, colour, true};
    const auto& steps = branches[b].steps;
    for (std::size_t k = 0; k < steps.size(); ++k) {
      const auto& s = steps[k];
      const double x = moves ? s.lambda : s.load_displacement, y = moves ? s.reaction : s.lambda;
      const bool is_stable = s.negative_eigenvalues == 0;
      if (k > 0 && (steps[k - 1].negative_eigenvalues == 0) != is_stable) {  // a segment joins its far end's part
        const auto& p = steps[k - 1];
        (is_stable ? stable : unstable).x.push_back(moves ? p.lambda : p.load_displacement);
        (is_stable ? stable : unstable).y.push_back(moves ? p.reaction : p.lambda);
      }
      (is_stable ? stable : unstable).x.push_back(x), (is_stable ? stable : unstable).y.push_back(y);
      (is_stable ? unstable : stable).x.push_back(nan), (is_stable ? unstable : stable).y.push_back(nan);
      if (s.event == continuation::Event::limit) limits.x.push_back(x), limits.y.push_back(y);
      if (s.event == continuation::Event::bifurcation) bifs.x.push_back(x), bifs.y.push_back(y);
    }
    c.series.push_back(stable);
    c.series.push_back(unstable);
  }
  for (auto* s : {&limits, &bifs})
    if (!s->x.empty()) c.series.push_back(*s);
  return c;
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
    render::write_chart(fs::path(out_dir) / "diagram", diagram_chart(sc, model, traced), sc.render.width,
                        sc.render.height);  // diagram.png, .svg and .pdf
    if (!options.quiet)
      std::printf("diagram: %zu branches in %s (diagram.csv, diagram.png)\n", traced.size(), out_dir.c_str());
    return failed ? 1 : 0;
  } catch (const std::exception& e) {
    error_line(e.what());
    return 1;
  }
}

}  // namespace lagrain::app

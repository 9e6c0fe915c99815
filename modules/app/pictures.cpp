// The pictures of a run: a PNG frame per step and the two charts, drawn after the path so that the
// camera and the colour scale can be fixed over every step (frames then animate without jumping).
module;
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <future>
#include <limits>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.output;
import lagrain.render;
import lagrain.linalg;

namespace fs = std::filesystem;

namespace lagrain::app {

namespace {

const char* field_label(scene::ColorField f) {
  switch (f) {
    case scene::ColorField::stretch: return "stretch energy per grain";
    case scene::ColorField::bend: return "bending energy per grain";
    case scene::ColorField::slide: return "sliding energy per grain";
    case scene::ColorField::rotation: return "rotation (rad)";
    default: return "energy per grain";
  }
}

// Per grain: half of each of its pairs' energy (or of one part of it), or its rotation.
std::vector<double> grain_values(const assembly::Model& m, const std::vector<double>& u, scene::ColorField field,
                                 const std::vector<std::uint8_t>& broken) {
  const std::size_t n = m.grains.size();
  std::vector<double> v(n, 0.0);
  if (field == scene::ColorField::rotation) {
    for (std::size_t k = 0; k < n; ++k) v[k] = u[3 * k + 2];
    return v;
  }
  const output::GrainEnergies e = output::grain_energies(m, u, broken);
  for (std::size_t k = 0; k < n; ++k)
    v[k] = field == scene::ColorField::stretch ? e.stretch[k]
           : field == scene::ColorField::bend  ? e.bend[k]
           : field == scene::ColorField::slide ? e.slide[k]
                                               : e.stretch[k] + e.bend[k] + e.slide[k];
  return v;
}

constexpr std::array<std::uint8_t, 3> blue{31, 119, 180}, orange{255, 127, 14}, green{44, 160, 44},
    red{214, 39, 40}, grey{90, 90, 90};

// The equilibrium path: reaction against lambda under prescribed motion, lambda against the load's
// displacement f.u under pure loads; stable parts solid, unstable dashed, critical points marked.
render::Chart path_chart(const scene::Scene& sc, const assembly::Model& m, const std::vector<Snapshot>& steps) {
  const PathAxes axes = path_axes(m);
  render::Chart c;
  c.title = sc.title.empty() ? "equilibrium path" : sc.title;
  c.xlabel = axes.xlabel;
  c.ylabel = axes.ylabel;
  PathSeries p{{"stable", {}, {}, blue}, {"unstable", {}, {}, orange, true}, {"limit point", {}, {}, red, false, false, true},
               {"bifurcation", {}, {}, green, false, false, true}};
  add_path(steps, axes.xy, p);
  for (auto* series : {&p.stable, &p.unstable, &p.limits, &p.bifurcations})  // a legend names only what is drawn
    if (std::any_of(series->x.begin(), series->x.end(), [](double v) { return std::isfinite(v); }))
      c.series.push_back(*series);
  // Euler's column bifurcates at lambda = 5e-8 of 1: its lambda axis goes logarithmic by itself.
  c.auto_log_x = axes.moves;
  return c;
}

render::Chart energy_chart(const std::vector<Snapshot>& steps) {
  render::Chart c;
  c.title = "energy parts";
  c.xlabel = "lambda";
  c.ylabel = "energy";
  render::Series total{"total", {}, {}, grey}, st{"stretch", {}, {}, blue}, be{"bend", {}, {}, orange},
      sl{"slide", {}, {}, green}, co{"contact", {}, {}, {200, 0, 200}};
  bool touching = false;
  for (const auto& s : steps) {
    for (auto* series : {&total, &st, &be, &sl, &co}) series->x.push_back(s.lambda);
    total.y.push_back(s.stretch + s.bend + s.slide + s.contact);
    st.y.push_back(s.stretch);
    be.y.push_back(s.bend);
    sl.y.push_back(s.slide);
    co.y.push_back(s.contact);
    touching = touching || s.contact > 0;
  }
  c.series = {total, st, be, sl};
  if (touching) c.series.push_back(co);  // only where contact stores energy
  return c;
}

}  // namespace

namespace {

constexpr int kMaxAnimationFrames = 40;
constexpr int kDelayMs = 80;
constexpr std::uintmax_t kAnimationBudget = 1536 * 1024;  // bytes: a README page should stay light

// At most `count` indices of [0, n), evenly spread, first and last included: a fixed choice, so
// the animation is the same every time.
std::vector<std::size_t> spread(std::size_t n, std::size_t count) {
  std::vector<std::size_t> picked;
  if (n <= count) {
    for (std::size_t k = 0; k < n; ++k) picked.push_back(k);
    return picked;
  }
  for (std::size_t k = 0; k < count; ++k) picked.push_back((k * (n - 1) + (count - 1) / 2) / (count - 1));
  return picked;
}

}  // namespace

Animation write_animation(const std::vector<fs::path>& frames, const fs::path& file) {
  // Half size first; membranes that change everywhere every frame get a third, then fewer frames.
  const auto picked = spread(frames.size(), kMaxAnimationFrames);
  std::vector<render::Image> full;
  for (std::size_t k : picked) full.push_back(render::read_png(frames[k]));
  int factor = 2;
  std::size_t count = full.size();
  for (;;) {
    std::vector<render::Image> pictures;
    for (std::size_t k : spread(full.size(), count)) pictures.push_back(render::downscale(full[k], factor));
    render::write_apng(file, pictures, kDelayMs);
    const std::uintmax_t bytes = fs::file_size(file);
    if (bytes <= kAnimationBudget || count <= 2) break;
    if (factor == 2) factor = 3;
    else count = std::max<std::size_t>(2, std::size_t(0.95 * double(count) * double(kAnimationBudget) / double(bytes)));
  }
  return {count, factor};
}

PathAxes path_axes(const assembly::Model& m) {
  if (std::any_of(m.ubar.begin(), m.ubar.end(), [](double v) { return v != 0.0; }))
    return {true, "lambda", "reaction R", [](const Snapshot& s) { return std::array{s.lambda, s.reaction}; }};
  return {false, "load displacement f.u", "lambda", [](const Snapshot& s) { return std::array{s.load_displacement, s.lambda}; }};
}

void add_path(const std::vector<Snapshot>& steps, const Projection& xy, PathSeries& p) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (std::size_t k = 0; k < steps.size(); ++k) {
    const auto& s = steps[k];
    const auto [x, y] = xy(s);
    const bool is_stable = s.negative_eigenvalues == 0;
    auto& to = is_stable ? p.stable : p.unstable;
    auto& other = is_stable ? p.unstable : p.stable;
    // Each segment belongs to the stability of its far end; the other series gets a break.
    if (k > 0 && (steps[k - 1].negative_eigenvalues == 0) != is_stable) {
      const auto [px, py] = xy(steps[k - 1]);
      to.x.push_back(px), to.y.push_back(py);
    }
    to.x.push_back(x), to.y.push_back(y);
    other.x.push_back(nan), other.y.push_back(nan);
    if (s.event == continuation::Event::limit) p.limits.x.push_back(x), p.limits.y.push_back(y);
    if (s.event == continuation::Event::bifurcation) p.bifurcations.x.push_back(x), p.bifurcations.y.push_back(y);
  }
}

void draw_run(const fs::path& dir, const scene::Scene& sc, const assembly::Model& m, const std::vector<Snapshot>& steps,
              bool frames, bool progress) {
  sc.render.validate();  // a scene built in code has not been through the reader
  // The two charts at once (when the run may use two threads): each is milliseconds of drawing and
  // encoding, the last thing a short run does.
  auto energy = std::async(linalg::threads().used > 1 ? std::launch::async : std::launch::deferred, [&] {
    render::write_chart(dir / "energy", energy_chart(steps), sc.render.width, sc.render.height);
  });
  render::write_chart(dir / "path", path_chart(sc, m, steps), sc.render.width, sc.render.height);
  energy.get();
  if (!frames || steps.empty()) return;
  render::Renderer renderer(sc.render.width, sc.render.height);

  // 1. One camera and one colour scale for the whole run.
  render::View view;
  view.xmin = view.ymin = std::numeric_limits<double>::infinity();
  view.xmax = view.ymax = -view.xmin;
  view.vmin = std::numeric_limits<double>::infinity();
  view.vmax = -view.vmin;
  view.label = field_label(sc.render.color);
  std::vector<std::vector<double>> values;
  std::vector<std::uint8_t> broken(m.pairs.size(), 0);
  for (const auto& s : steps) {
    for (int p : s.broken) broken[p] = 1;
    for (std::size_t k = 0; k < m.grains.size(); ++k) {
      const double x = m.grains[k].x + s.u[3 * k], y = m.grains[k].y + s.u[3 * k + 1], r = m.grains[k].radius;
      view.xmin = std::min(view.xmin, x - r);
      view.xmax = std::max(view.xmax, x + r);
      view.ymin = std::min(view.ymin, y - r);
      view.ymax = std::max(view.ymax, y + r);
    }
    values.push_back(grain_values(m, s.u, sc.render.color, broken));
    for (double v : values.back()) {
      view.vmin = std::min(view.vmin, v);
      view.vmax = std::max(view.vmax, v);
    }
  }
  if (sc.render.color != scene::ColorField::rotation) view.vmin = 0;  // energies start from zero
  if (!(view.vmax > view.vmin)) view.vmax = view.vmin + 1;

  // 2. The frames.
  render::Frame f;
  f.radius.resize(m.grains.size());
  for (std::size_t k = 0; k < m.grains.size(); ++k) f.radius[k] = m.grains[k].radius;
  for (const auto& p : m.pairs) f.bonds.push_back({p.i, p.j});
  f.broken.assign(m.pairs.size(), 0);
  assembly::Model live = m;  // intact pairs as the path goes: contact acts where none joins two grains
  for (std::size_t k = 0; k < steps.size(); ++k) {
    const auto& s = steps[k];
    for (int p : s.broken) f.broken[p] = 1, live.intact[p] = 0;  // broken for good from this step on
    f.contacts.clear();
    f.slipping.clear();
    for (const auto& c : assembly::active_contacts(live, s.u)) {
      f.contacts.push_back({c.i, c.j});
      f.slipping.push_back(std::binary_search(s.slipping.begin(), s.slipping.end(), std::array<int, 2>{c.i, c.j}));
    }
    f.x.resize(m.grains.size());
    f.y.resize(m.grains.size());
    f.rotation.resize(m.grains.size());
    for (std::size_t g = 0; g < m.grains.size(); ++g) {
      f.x[g] = m.grains[g].x + s.u[3 * g];
      f.y[g] = m.grains[g].y + s.u[3 * g + 1];
      f.rotation[g] = s.u[3 * g + 2];
    }
    f.value = values[k];
    const std::string event = s.event == continuation::Event::none ? "" : fmt::format("   {}", continuation::event_name(s.event));
    // What changes from frame to frame first: a long title must not push it off the image.
    f.caption = fmt::format("step {}   lambda = {:.6g}{}{}{}{}", s.step, s.lambda,
                            s.negative_eigenvalues > 0 ? "   unstable" : "", event, sc.title.empty() ? "" : "   ", sc.title);
    render::write_png(dir / "frames" / (output::step_name(s.step) + ".png"), renderer.draw(f, view));
    if (progress) std::fprintf(stderr, "\r  frame %zu / %zu", k + 1, steps.size());
  }
  if (progress) std::fprintf(stderr, "\n");
}

}  // namespace lagrain::app

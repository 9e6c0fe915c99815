// lagrain.scene implementation: the toml++ tree checked key by key into a Scene (the checking
// itself: reader.cppm).
module;
#include <fmt/format.h>
#include <toml++/toml.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <iterator>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>
module lagrain.scene;
import lagrain.options;
import :reader;

namespace lagrain::scene {

namespace reader {
[[noreturn]] void fail_at(std::string_view file, std::uint32_t line, std::string_view what) {
  throw SceneError(fmt::format("{}:{}: {}", file, line, what));
}
}  // namespace reader

namespace {

namespace fs = std::filesystem;
using namespace reader;

constexpr Choice<Lattice> lattices[] = {
    {"square", Lattice::square}, {"hexagonal", Lattice::hexagonal}, {"file", Lattice::file},
    {"jammed", Lattice::jammed}};
constexpr Choice<Loose> loose_choices[] = {{"pin", Loose::pin}, {"drop", Loose::drop}, {"refuse", Loose::refuse}};
constexpr Choice<SelectKind> select_kinds[] = {
    {"bottom", SelectKind::bottom}, {"top", SelectKind::top}, {"left", SelectKind::left},
    {"right", SelectKind::right},   {"all", SelectKind::all}, {"ids", SelectKind::ids},
    {"box", SelectKind::box}};
constexpr Choice<Method> methods[] = {
    {"riks", Method::riks}, {"newton", Method::newton}, {"relax", Method::relax}};
constexpr Choice<Branch> branches[] = {{"switch", Branch::switch_branch}, {"stay", Branch::stay}};
constexpr Choice<LinearSolver> linear_solvers[] = {{"direct", LinearSolver::direct}, {"krylov", LinearSolver::krylov}};
constexpr Choice<Factorization> factorizations[] = {{"cholmod", Factorization::cholmod}, {"mumps", Factorization::mumps}};
constexpr Choice<ColorField> colors[] = {
    {"energy", ColorField::energy}, {"stretch", ColorField::stretch}, {"bend", ColorField::bend},
    {"slide", ColorField::slide},   {"rotation", ColorField::rotation}};
constexpr Choice<bool Scatter::*> scatter_fields[] = {
    {"a", &Scatter::a}, {"b", &Scatter::b}, {"c", &Scatter::c}};
constexpr Choice<bool FailureScatter::*> failure_scatter_fields[] = {
    {"stretch", &FailureScatter::stretch}, {"slide", &FailureScatter::slide},
    {"bend", &FailureScatter::bend}, {"energy", &FailureScatter::energy}};
constexpr Choice<bool> stretch_signs[] = {{"tension", false}, {"both", true}};

fs::path resolve_packing(const Value& v, const fs::path& scene_file) {
  if (v.string().empty()) v.fail("must name a packing file, got an empty string");
  const fs::path path = fs::absolute(scene_file.parent_path() / v.string()).lexically_normal();
  std::error_code ec;
  if (!fs::exists(path, ec)) v.fail(fmt::format("no such file '{}'", path.string()));
  if (!fs::is_regular_file(path, ec)) v.fail(fmt::format("'{}' is not a regular file", path.string()));
  return path;
}

GrainsOptions read_grains(const Table& t, const fs::path& scene_file) {
  t.allow({"lattice", "nx", "ny", "radius", "file", "contact_tolerance", "count", "size_ratio", "aspect", "seed",
           "loose"});
  GrainsOptions g;
  t.read("lattice", g.lattice, lattices);
  const bool from_file = g.lattice == Lattice::file, jammed = g.lattice == Lattice::jammed;
  const std::string context = fmt::format("lattice = \"{}\"", name_of(lattices, g.lattice));
  for (std::string_view key : {"nx", "ny"}) t.forbid(key, from_file || jammed, context);
  t.forbid("radius", from_file, context);
  for (std::string_view key : {"count", "size_ratio", "aspect", "seed"}) t.forbid(key, !jammed, context);
  t.forbid("file", !from_file, context);
  if (from_file) g.file = resolve_packing(t.require("file", context), scene_file);
  t.read("nx", g.nx, at_least(1));
  t.read("ny", g.ny, at_least(1));
  // Refused before anything is allocated: counts of 3 per grain are ints, and memory ends long before.
  constexpr double max_lattice = 5e7;
  if (const double n = static_cast<double>(g.nx) * g.ny; n > max_lattice)
    (t.get("nx") ? *t.get("nx") : *t.get("ny"))
        .fail(fmt::format("grains.nx * grains.ny = {} * {} = {:.0f} grains, more than the {:.0f} a lattice may have",
                          g.nx, g.ny, n, max_lattice));
  t.read("radius", g.radius, above(0));
  if (jammed) {
    const Value count = t.require("count", context);
    g.count = static_cast<int>(count.integer(between(2, max_lattice)));
    t.read("size_ratio", g.size_ratio, between(1, 10));
    t.read("aspect", g.aspect, between(0.01, 100));
    t.read("seed", g.seed, at_least(0));
  }
  // The lattice's extent must stay a (modest) double, or centres and their differences overflow.
  const double extent = jammed ? 4 * g.radius * g.size_ratio * std::sqrt(g.count * std::max(g.aspect, 1 / g.aspect))
                               : 2 * g.radius * (std::max(g.nx, g.ny) + 1.0);
  if (!(extent <= 1e150))
    t.get("radius") ? t.get("radius")->fail(jammed ? fmt::format("makes the packing span beyond 1e150 with count = {}", g.count)
                                                   : fmt::format("makes the lattice span beyond 1e150 with nx = {}, ny = {}", g.nx, g.ny))
                    : t.fail("the lattice spans beyond 1e150");
  // A jammed packing's contacts touch to the bisection's 1e-5 (README, Jammed packings): bonded within 1e-4.
  if (jammed) g.contact_tolerance = 1e-4;
  t.read("contact_tolerance", g.contact_tolerance, between(0, 1, false, true));
  t.read("loose", g.loose, loose_choices);
  return g;
}

// The scatter of the interaction constants and that of the failure thresholds: the same keys over
// different fields.
template <class S, std::size_t N>
S read_scatter(const Table& t, const Choice<bool S::*> (&fields_of)[N]) {
  t.allow({"fields", "amplitude", "seed"});
  S s;
  if (auto fields = t.get("fields")) {
    const auto items = fields->elements();
    if (items.empty()) {
      std::vector<std::string> names;
      for (const auto& c : fields_of) names.push_back(fmt::format("\"{}\"", c.name));
      fields->fail(fmt::format("must name at least one of {}", fmt::join(names, ", ")));
    }
    for (const Value& item : items) {
      bool& scattered = s.*item.choice(fields_of);
      if (scattered) item.fail(fmt::format("\"{}\" is listed twice", item.string()));
      scattered = true;
    }
  }
  t.read("amplitude", s.amplitude, between(0, 1, false, true));
  t.read("seed", s.seed, at_least(0));
  return s;
}

InteractionOptions read_interactions(const Table& t) {
  t.allow({"a", "b", "c", "scatter"});
  InteractionOptions o;
  t.read("a", o.a, at_least(0));
  t.read("b", o.b, at_least(0));
  t.read("c", o.c, at_least(0));
  if (auto scatter = t.table("scatter")) o.scatter = read_scatter(*scatter, scatter_fields);
  return o;
}

FailureOptions read_failure(const Table& t) {
  t.allow({"stretch", "stretch_sign", "slide", "bend", "energy", "scatter"});
  FailureOptions f;
  for (auto [key, out] : {std::pair{"stretch", &f.stretch}, std::pair{"slide", &f.slide},
                          std::pair{"bend", &f.bend}, std::pair{"energy", &f.energy}})
    if (auto v = t.get(key)) *out = v->number(above(0));
  t.read("stretch_sign", f.both_signs, stretch_signs);
  if (t.get("stretch_sign") && !f.stretch) t.get("stretch_sign")->fail("needs a stretch threshold");
  if (auto scatter = t.table("scatter")) f.scatter = read_scatter(*scatter, failure_scatter_fields);
  if (!f.any()) t.fail("names no threshold: give at least one of stretch, slide, bend, energy");
  return f;
}

ContactOptions read_contact(const Table& t) {
  t.allow({"enabled", "stiffness"});
  ContactOptions c;
  t.read("enabled", c.enabled);
  if (auto v = t.get("stiffness")) c.stiffness = v->number(above(0));
  return c;
}

std::array<double, 4> read_box(const Value& v) {
  const auto items = v.elements();
  if (items.size() != 4) v.fail(fmt::format("expected 4 numbers [xmin, ymin, xmax, ymax], got {}", items.size()));
  std::array<double, 4> box{};
  for (std::size_t k = 0; k < 4; ++k) box[k] = items[k].number();
  if (box[0] > box[2] || box[1] > box[3])
    v.fail(fmt::format("needs xmin <= xmax and ymin <= ymax, got [{}]", fmt::join(box, ", ")));
  return box;
}

Selection read_selection(const Table& t) {
  const Value select = t.require("select", "");
  Selection s;
  s.kind = select.choice(select_kinds);
  s.line = static_cast<int>(select.line());
  const std::string context = fmt::format("select = \"{}\"", to_string(s.kind));
  t.forbid("ids", s.kind != SelectKind::ids, context);
  t.forbid("box", s.kind != SelectKind::box, context);
  if (s.kind == SelectKind::ids)
    for (const Value& id : t.require("ids", context).elements()) s.ids.push_back(id.integer(at_least(0)));
  if (s.kind == SelectKind::box) s.box = read_box(t.require("box", context));
  return s;
}

Constraint read_constraint(const Table& t) {
  t.allow({"select", "ids", "box", "ux", "uy", "rotation"});
  Constraint c;
  c.select = read_selection(t);
  t.read("ux", c.ux);
  t.read("uy", c.uy);
  t.read("rotation", c.rotation);
  if (!c.ux && !c.uy && !c.rotation) t.fail("must name at least one of ux, uy, rotation");
  return c;
}

Load read_load(const Table& t) {
  t.allow({"select", "ids", "box", "fx", "fy", "moment"});
  Load l;
  l.select = read_selection(t);
  t.read("fx", l.fx);
  t.read("fy", l.fy);
  t.read("moment", l.moment);
  return l;
}

// The options' own validate() decides; its error is reported at the key's line (the table's when
// the key is absent: a default that conflicts with a given value), in its own words.
template <class Options>
void validate_at(const Options& o, const Table& t) {
  try {
    o.validate();
  } catch (const options::OptionError& e) {
    const std::string_view key = std::string_view(e.key()).substr(e.key().find('.') + 1);
    if (auto v = t.get(key)) v->fail(e.problem());
    t.fail(fmt::format("key '{}': {}", e.key(), e.problem()));
  }
}

// Types here, ranges in PathOptions::validate().
PathOptions read_path(const Table& t) {
  t.allow({"method", "lambda_end", "step", "max_steps", "tolerance", "max_iterations", "target_iterations",
           "min_step", "max_step", "branch", "relax_tolerance", "relax_max_iterations", "threads",
           "linear_solver", "krylov_tolerance", "krylov_max_iterations", "factorization"});
  PathOptions p;
  t.read("method", p.method, methods);
  t.read("lambda_end", p.lambda_end);
  t.read("step", p.step);
  t.read("max_steps", p.max_steps, {});
  t.read("tolerance", p.tolerance);
  t.read("max_iterations", p.max_iterations, {});
  // A small max_iterations lowers the default target instead of failing on a key nobody wrote.
  p.target_iterations = std::min(p.target_iterations, std::max(p.max_iterations, 1));
  t.read("target_iterations", p.target_iterations, {});
  t.read("min_step", p.min_step);
  t.read("max_step", p.max_step);
  t.read("branch", p.branch, branches);
  t.read("relax_tolerance", p.relax_tolerance);
  t.read("relax_max_iterations", p.relax_max_iterations, {});
  t.read("threads", p.threads, {});
  t.read("linear_solver", p.linear_solver, linear_solvers);
  t.read("krylov_tolerance", p.krylov_tolerance);
  t.read("krylov_max_iterations", p.krylov_max_iterations, {});
  t.read("factorization", p.factorization, factorizations);
  validate_at(p, t);
  return p;
}

RenderOptions read_render(const Table& t) {
  t.allow({"frames", "color", "width", "height"});
  RenderOptions r;
  t.read("frames", r.frames);
  t.read("color", r.color, colors);
  t.read("width", r.width, {});
  t.read("height", r.height, {});
  validate_at(r, t);
  return r;
}

OutputOptions read_output(const Table& t) {
  t.allow({"vtk"});
  OutputOptions o;
  t.read("vtk", o.vtk);
  return o;
}

}  // namespace

std::string_view to_string(SelectKind kind) { return name_of(select_kinds, kind); }

Scene parse_scene(const std::string& text, const fs::path& file) {
  const std::string name = file.string();
  toml::table root;
  try {
    root = toml::parse(text, name);
  } catch (const toml::parse_error& e) {
    fail_at(name, e.source().begin.line, fmt::format("TOML syntax error: {}", e.description()));
  }
  const Table top(root, "", name);
  top.allow({"title", "grains", "interactions", "failure", "contact", "constraint", "load", "path", "render", "output"});
  Scene scene;
  scene.file = file;
  top.read("title", scene.title);
  if (auto t = top.table("grains")) scene.grains = read_grains(*t, file);
  if (auto t = top.table("interactions")) scene.interactions = read_interactions(*t);
  if (auto t = top.table("failure")) scene.failure = read_failure(*t);
  if (auto t = top.table("contact")) scene.contact = read_contact(*t);
  for (const Table& t : top.tables("constraint")) scene.constraints.push_back(read_constraint(t));
  for (const Table& t : top.tables("load")) scene.loads.push_back(read_load(t));
  if (auto t = top.table("path")) {
    scene.path = read_path(*t);
    // Dynamic relaxation has no cut-back to locate a threshold, so it would step over failures.
    if (scene.path.method == Method::relax && scene.failure.any())
      t->get("method")->fail("\"relax\" does not model [failure]; use \"riks\" or \"newton\"");
  }
  if (auto t = top.table("render")) scene.render = read_render(*t);
  if (auto t = top.table("output")) scene.output = read_output(*t);
  return scene;
}

Scene load_scene(const fs::path& file) {
  const auto cannot_read = [&](std::string_view reason) {
    return SceneError(fmt::format("{}: cannot read scene file ({})", file.string(), reason));
  };
  std::error_code ec;
  // Opening a directory succeeds on Linux; only the read would fail, silently.
  if (fs::is_directory(file, ec)) throw cannot_read("is a directory");
  errno = 0;
  std::ifstream in(file, std::ios::binary);
  if (!in) throw cannot_read(errno ? std::strerror(errno) : "cannot open");
  const std::string text{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  return parse_scene(text, file);
}

}  // namespace lagrain::scene

// lagrain.scene implementation: the toml++ tree checked key by key into a Scene.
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

namespace lagrain::scene {
namespace {

namespace fs = std::filesystem;
constexpr double inf = std::numeric_limits<double>::infinity();

[[noreturn]] void fail_at(std::string_view file, std::uint32_t line, std::string_view what) {
  throw SceneError(fmt::format("{}:{}: {}", file, line, what));
}

// Accepted values of a numeric key; infinite bounds are left out of messages.
struct Range {
  double lo = -inf, hi = inf;
  bool lo_open = false, hi_open = false;

  bool contains(double v) const { return (lo_open ? v > lo : v >= lo) && (hi_open ? v < hi : v <= hi); }
  std::string text() const {
    if (hi == inf) return fmt::format("{} {}", lo_open ? ">" : ">=", lo);
    if (lo == -inf) return fmt::format("{} {}", hi_open ? "<" : "<=", hi);
    return fmt::format("in {}{}, {}{}", lo_open ? '(' : '[', lo, hi, hi_open ? ')' : ']');
  }
};
Range at_least(double lo) { return {lo, inf}; }
Range above(double lo) { return {lo, inf, true}; }
Range between(double lo, double hi, bool lo_open = false, bool hi_open = false) {
  return {lo, hi, lo_open, hi_open};
}

// A scene-file spelling and the enum value it stands for.
template <class E>
struct Choice {
  std::string_view name;
  E value;
};

constexpr Choice<Lattice> lattices[] = {
    {"square", Lattice::square}, {"hexagonal", Lattice::hexagonal}, {"file", Lattice::file}};
constexpr Choice<SelectKind> select_kinds[] = {
    {"bottom", SelectKind::bottom}, {"top", SelectKind::top}, {"left", SelectKind::left},
    {"right", SelectKind::right},   {"all", SelectKind::all}, {"ids", SelectKind::ids},
    {"box", SelectKind::box}};
constexpr Choice<Method> methods[] = {
    {"riks", Method::riks}, {"newton", Method::newton}, {"relax", Method::relax}};
constexpr Choice<Branch> branches[] = {{"switch", Branch::switch_branch}, {"stay", Branch::stay}};
constexpr Choice<ColorField> colors[] = {
    {"energy", ColorField::energy}, {"stretch", ColorField::stretch}, {"bend", ColorField::bend},
    {"slide", ColorField::slide},   {"rotation", ColorField::rotation}};
constexpr Choice<bool Scatter::*> scatter_fields[] = {
    {"a", &Scatter::a}, {"b", &Scatter::b}, {"c", &Scatter::c}};
constexpr Choice<bool FailureScatter::*> failure_scatter_fields[] = {
    {"stretch", &FailureScatter::stretch}, {"slide", &FailureScatter::slide},
    {"bend", &FailureScatter::bend}, {"energy", &FailureScatter::energy}};
constexpr Choice<bool> stretch_signs[] = {{"tension", false}, {"both", true}};

template <class E, std::size_t N>
std::string_view name_of(const Choice<E> (&choices)[N], E value) {
  return std::ranges::find(choices, value, &Choice<E>::value)->name;
}

std::string_view type_name(const toml::node& node) {
  switch (node.type()) {
    case toml::node_type::table: return "a table";
    case toml::node_type::array: return "an array";
    case toml::node_type::string: return "a string";
    case toml::node_type::integer: return "an integer";
    case toml::node_type::floating_point: return "a float";
    case toml::node_type::boolean: return "a boolean";
    case toml::node_type::date: return "a date";
    case toml::node_type::time: return "a time";
    case toml::node_type::date_time: return "a date-time";
    case toml::node_type::none: break;
  }
  return "nothing";
}

std::size_t edit_distance(std::string_view a, std::string_view b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j < row.size(); ++j) row[j] = j;
  for (std::size_t i = 0; i < a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i + 1;
    for (std::size_t j = 0; j < b.size(); ++j)
      row[j + 1] = std::min({row[j + 1] + 1, row[j] + 1, std::exchange(diagonal, row[j + 1]) + (a[i] != b[j])});
  }
  return row.back();
}

class Table;

// One TOML value and its dotted name, so that every check can say "FILE:LINE: key 'NAME': ...".
class Value {
 public:
  Value(const toml::node& node, std::string name, std::string_view file)
      : node_(&node), name_(std::move(name)), file_(file) {}

  std::uint32_t line() const { return node_->source().begin.line; }
  [[noreturn]] void fail(std::string_view what) const {
    fail_at(file_, line(), fmt::format("key '{}': {}", name_, what));
  }

  // Integers are welcome where a float is expected; the reverse would hide a typo.
  double number(Range range = {}) const {
    double v = 0;
    if (const auto* i = node_->as_integer()) v = static_cast<double>(i->get());
    else if (const auto* f = node_->as_floating_point()) v = f->get();
    else wrong_type("a number");
    if (!std::isfinite(v)) fail(fmt::format("must be a finite number, got {}", v));
    if (!range.contains(v)) fail(fmt::format("must be a number {}, got {}", range.text(), v));
    return v;
  }
  std::int64_t integer(Range range) const {
    const std::int64_t i = as<std::int64_t>("an integer");
    if (!range.contains(static_cast<double>(i))) fail(fmt::format("must be an integer {}, got {}", range.text(), i));
    return i;
  }
  bool boolean() const { return as<bool>("a boolean"); }
  std::string string() const { return as<std::string>("a string"); }
  template <class E, std::size_t N>
  E choice(const Choice<E> (&choices)[N]) const {
    const std::string s = string();
    if (const auto* c = std::ranges::find(choices, s, &Choice<E>::name); c != std::end(choices)) return c->value;
    std::string valid;
    for (const auto& c : choices) valid += fmt::format("{}\"{}\"", valid.empty() ? "" : ", ", c.name);
    fail(fmt::format("must be one of {}, got \"{}\"", valid, s));
  }
  // Array items, named "KEY[1]", "KEY[2]", ...
  std::vector<Value> elements() const {
    const auto* array = node_->as_array();
    if (!array) wrong_type("an array");
    std::vector<Value> items;
    for (std::size_t k = 0; k < array->size(); ++k)
      items.emplace_back((*array)[k], fmt::format("{}[{}]", name_, k + 1), file_);
    return items;
  }
  Table table() const;

 private:
  [[noreturn]] void wrong_type(std::string_view expected) const {
    fail(fmt::format("expected {}, got {}", expected, type_name(*node_)));
  }
  template <class T>
  const T& as(std::string_view expected) const {
    const auto* v = node_->as<T>();
    if (!v) wrong_type(expected);
    return v->get();
  }
  const toml::node* node_;
  std::string name_;
  std::string_view file_;
};

// A TOML table under validation: its keys are checked against a list, then read one by one.
class Table {
 public:
  Table(const toml::table& table, std::string name, std::string_view file)
      : table_(&table), name_(std::move(name)), file_(file) {}

  std::string qualified(std::string_view key) const {
    return name_.empty() ? std::string(key) : fmt::format("{}.{}", name_, key);
  }
  [[noreturn]] void fail(std::string_view what) const {
    fail_at(file_, table_->source().begin.line, fmt::format("{}: {}", name_, what));
  }

  // Reports the unknown key that comes first in the file, since tables iterate in key order.
  void allow(std::initializer_list<std::string_view> valid) const {
    const toml::key* unknown = nullptr;
    for (auto&& [key, node] : *table_)
      if (std::ranges::find(valid, key.str()) == valid.end() &&
          (!unknown || key.source().begin.line < unknown->source().begin.line))
        unknown = &key;
    if (!unknown) return;
    const std::string_view k = unknown->str();
    const auto distance = [&](std::string_view v) { return edit_distance(k, v); };
    const std::string_view nearest = std::ranges::min(valid, {}, distance);
    const std::size_t d = distance(nearest);
    const std::string hint = d <= 2 && d < k.size() ? fmt::format("did you mean '{}'?", nearest)
                                                    : fmt::format("valid keys: {}", fmt::join(valid, ", "));
    fail_at(file_, unknown->source().begin.line, fmt::format("unknown key '{}' ({})", qualified(k), hint));
  }

  std::optional<Value> get(std::string_view key) const {
    const toml::node* node = table_->get(key);
    if (!node) return std::nullopt;
    return Value(*node, qualified(key), file_);
  }
  // `context` says why the key is needed, e.g. `lattice = "file"`; empty when always needed.
  Value require(std::string_view key, std::string_view context) const {
    if (auto v = get(key)) return *v;
    fail_at(file_, table_->source().begin.line,
            fmt::format("key '{}': required{}{}", qualified(key), context.empty() ? "" : " with ", context));
  }
  void forbid(std::string_view key, bool forbidden, std::string_view context) const {
    if (auto v = get(key); v && forbidden) v->fail(fmt::format("has no meaning with {}", context));
  }
  std::optional<Table> table(std::string_view key) const {
    if (auto v = get(key)) return v->table();
    return std::nullopt;
  }
  // The tables of `[[key]]`, named "key[1]", "key[2]", ...
  std::vector<Table> tables(std::string_view key) const {
    std::vector<Table> result;
    if (auto v = get(key))
      for (const Value& item : v->elements()) result.push_back(item.table());
    return result;
  }

  // Typed readers: `out` keeps its default when the key is absent.
  void read(std::string_view key, double& out, Range range = {}) const {
    if (auto v = get(key)) out = v->number(range);
  }
  void read(std::string_view key, std::optional<double>& out) const {
    if (auto v = get(key)) out = v->number();
  }
  template <std::integral T>
  void read(std::string_view key, T& out, Range range) const {
    if (auto v = get(key)) {
      const std::int64_t i = v->integer(range);
      if (std::cmp_greater(i, std::numeric_limits<T>::max()))
        v->fail(fmt::format("must be an integer <= {}, got {}", std::numeric_limits<T>::max(), i));
      out = static_cast<T>(i);
    }
  }
  void read(std::string_view key, bool& out) const {
    if (auto v = get(key)) out = v->boolean();
  }
  void read(std::string_view key, std::string& out) const {
    if (auto v = get(key)) out = v->string();
  }
  template <class E, std::size_t N>
  void read(std::string_view key, E& out, const Choice<E> (&choices)[N]) const {
    if (auto v = get(key)) out = v->choice(choices);
  }

 private:
  const toml::table* table_;
  std::string name_;
  std::string_view file_;
};

Table Value::table() const {
  const auto* t = node_->as_table();
  if (!t) wrong_type("a table");
  return Table(*t, name_, file_);
}

fs::path resolve_packing(const Value& v, const fs::path& scene_file) {
  if (v.string().empty()) v.fail("must name a packing file, got an empty string");
  const fs::path path = fs::absolute(scene_file.parent_path() / v.string()).lexically_normal();
  std::error_code ec;
  if (!fs::exists(path, ec)) v.fail(fmt::format("no such file '{}'", path.string()));
  if (!fs::is_regular_file(path, ec)) v.fail(fmt::format("'{}' is not a regular file", path.string()));
  return path;
}

GrainsOptions read_grains(const Table& t, const fs::path& scene_file) {
  t.allow({"lattice", "nx", "ny", "radius", "file", "contact_tolerance"});
  GrainsOptions g;
  t.read("lattice", g.lattice, lattices);
  const bool from_file = g.lattice == Lattice::file;
  const std::string context = fmt::format("lattice = \"{}\"", name_of(lattices, g.lattice));
  for (std::string_view key : {"nx", "ny", "radius"}) t.forbid(key, from_file, context);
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
  // The lattice's extent must stay a (modest) double, or centres and their differences overflow.
  if (!(2 * g.radius * (std::max(g.nx, g.ny) + 1.0) <= 1e150))
    t.get("radius") ? t.get("radius")->fail(fmt::format("makes the lattice span beyond 1e150 with nx = {}, ny = {}", g.nx, g.ny))
                    : t.fail("the lattice spans beyond 1e150");
  t.read("contact_tolerance", g.contact_tolerance, between(0, 1, false, true));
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

PathOptions read_path(const Table& t) {
  t.allow({"method", "lambda_end", "step", "max_steps", "tolerance", "max_iterations", "target_iterations",
           "min_step", "max_step", "branch", "relax_tolerance", "relax_max_iterations", "threads"});
  PathOptions p;
  t.read("method", p.method, methods);
  t.read("lambda_end", p.lambda_end);
  if (p.lambda_end == 0) t.get("lambda_end")->fail("must be a non-zero number, got 0");
  t.read("step", p.step, above(0));
  t.read("max_steps", p.max_steps, at_least(1));
  t.read("tolerance", p.tolerance, between(0, 1, true, true));
  t.read("max_iterations", p.max_iterations, at_least(1));
  // A small max_iterations lowers the default target instead of failing on a key nobody wrote.
  p.target_iterations = std::min(p.target_iterations, p.max_iterations);
  t.read("target_iterations", p.target_iterations, between(1, p.max_iterations));
  t.read("min_step", p.min_step, between(0, 1, true, false));
  t.read("max_step", p.max_step, at_least(1));
  t.read("branch", p.branch, branches);
  t.read("relax_tolerance", p.relax_tolerance, between(0, 1, true, true));
  t.read("relax_max_iterations", p.relax_max_iterations, at_least(1));
  t.read("threads", p.threads, at_least(0));
  return p;
}

RenderOptions read_render(const Table& t) {
  t.allow({"frames", "color", "width", "height"});
  RenderOptions r;
  t.read("frames", r.frames);
  t.read("color", r.color, colors);
  t.read("width", r.width, between(16, 16384));
  t.read("height", r.height, between(16, 16384));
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
  top.allow({"title", "grains", "interactions", "failure", "constraint", "load", "path", "render", "output"});
  Scene scene;
  scene.file = file;
  top.read("title", scene.title);
  if (auto t = top.table("grains")) scene.grains = read_grains(*t, file);
  if (auto t = top.table("interactions")) scene.interactions = read_interactions(*t);
  if (auto t = top.table("failure")) scene.failure = read_failure(*t);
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

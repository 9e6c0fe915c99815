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
constexpr Choice<Unstable> unstables[] = {{"follow", Unstable::follow}, {"snap", Unstable::snap}};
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

// A default as a scene writes it: shortest round trip, exponents without padding ("1e-6").
std::string text(double v) {
  std::string s = fmt::format("{}", v);
  for (const auto& [padded, plain] : {std::pair{"e-0", "e-"}, std::pair{"e+0", "e"}, std::pair{"e+", "e"}})
    if (const auto at = s.find(padded); at != std::string::npos) s.replace(at, std::strlen(padded), plain);
  return s;
}
std::string text(int v) { return std::to_string(v); }
std::string text(bool v) { return v ? "true" : "false"; }
std::string text(std::uint64_t v) { return std::to_string(v); }
template <class E, std::size_t N>
std::string text(const Choice<E> (&choices)[N], E value) { return fmt::format("\"{}\"", name_of(choices, value)); }
template <class E, std::size_t N>
std::string one_of(const Choice<E> (&choices)[N]) { return "one of " + quoted_names(choices); }

// The keys table: one line per key, its default taken from the code's own default options.
std::vector<Key> make_keys() {
  const GrainsOptions g;
  const InteractionOptions i;
  const Scatter sc;
  const PathOptions p;
  const RenderOptions r;
  const OutputOptions o;
  const ContactOptions c;
  constexpr std::string_view none = "none";
  const std::string selection = one_of(select_kinds) +
      ": \"bottom\"/\"top\"/\"left\"/\"right\" the grains whose reference centre lies within half its radius of "
      "the extreme y/x, \"ids\" and \"box\" by the key of that name";
  std::vector<Key> keys = {
      {"", "title", "string", "\"\"", "free text: the title of the frames and charts", "any"},
      {"", "grains", "table", "", "the packing: where the grains are and how large", ""},
      {"", "interactions", "table", "", "the constants of every pair (eq. 4)", ""},
      {"", "failure", "table", "off", "interactions that break for good when a measure reaches its threshold",
       "at least one threshold"},
      {"", "contact", "table", "on", "unilateral contact (frictionless unless [contact] friction) of grains no intact interaction joins", ""},
      {"", "constraint", "array of tables", "none", "prescribed components, each value * lambda", ""},
      {"", "load", "array of tables", "none", "external forces and moments, each value * lambda", ""},
      {"", "path", "table", "", "how the equilibrium path is traced", ""},
      {"", "render", "table", "", "the frames and charts of the run", ""},
      {"", "output", "table", "", "extra files of the run folder", ""},

      {"[grains]", "lattice", "string", text(lattices, g.lattice),
       "\"square\": x = 2 r i, y = 2 r j; \"hexagonal\": x = 2 r i + (j odd ? r : 0), y = sqrt(3) r j; id j * nx + i; "
       "\"file\": a packing file; \"jammed\": a bidisperse packing made at its jamming point between walls "
       "(docs/guide.md, Jammed packings)", one_of(lattices)},
      {"[grains]", "nx", "integer", text(g.nx), "grains per row (not with \"file\", \"jammed\")", ">= 1, nx * ny <= 5e7"},
      {"[grains]", "ny", "integer", text(g.ny), "rows (not with \"file\", \"jammed\")", ">= 1"},
      {"[grains]", "radius", "float", text(g.radius),
       "radius of every grain (not with \"file\"); \"jammed\": of the small grains", above(0).text()},
      {"[grains]", "file", "string", std::string(none),
       "lattice = \"file\" only: CSV x,y,radius (an optional header line, # comments), ids in row order",
       "an existing file, relative to the scene"},
      {"[grains]", "contact_tolerance", "float", text(g.contact_tolerance),
       "relative gap still counted as an interaction: reference centres closer than (r_i + r_j)(1 + tolerance); "
       "1e-4 with \"jammed\"", between(0, 1, false, true).text()},
      {"[grains]", "count", "integer", std::string(none), "\"jammed\" only (required): the number of grains", "2 to 5e7"},
      {"[grains]", "size_ratio", "float", text(g.size_ratio),
       "\"jammed\" only: radius of the large grains / radius; every odd id is large (half the grains)",
       between(1, 10).text()},
      {"[grains]", "aspect", "float", text(g.aspect), "\"jammed\" only: width / height of the walls' box",
       between(0.01, 100).text()},
      {"[grains]", "seed", "integer", text(g.seed), "\"jammed\" only: of the random initial centres", ">= 0"},
      {"[grains]", "loose", "string", text(loose_choices, g.loose),
       "grains no interaction joins and pieces nothing prescribes: \"pin\" keeps them, pinned until a contact "
       "holds them (docs/model.md, Zero modes); \"drop\" removes them; \"refuse\" is an error",
       one_of(loose_choices)},

      {"[interactions]", "a", "float", text(i.a), "stretching stiffness", at_least(0).text()},
      {"[interactions]", "b", "float", text(i.b), "bending stiffness", at_least(0).text()},
      {"[interactions]", "c", "float", text(i.c), "sliding stiffness", at_least(0).text()},
      {"[interactions]", "scatter", "table", "off", "per-pair heterogeneity of the constants", ""},

      {"[interactions.scatter]", "fields", "array of strings", std::string(none), "the constants scattered",
       "a non-empty subset of " + quoted_names(scatter_fields)},
      {"[interactions.scatter]", "amplitude", "float", text(sc.amplitude),
       "each scattered value times a factor uniform in [1 - amplitude, 1 + amplitude]", between(0, 1, false, true).text()},
      {"[interactions.scatter]", "seed", "integer", text(int(sc.seed)),
       "64-bit Mersenne twister; three factors per pair (a, b, c in order) whatever the fields", at_least(0).text()},

      {"[failure]", "stretch", "float", "off", "break when dl >= stretch (tension)", above(0).text()},
      {"[failure]", "stretch_sign", "string", text(stretch_signs, false),
       "\"both\": abs(dl) >= stretch, compression breaks too; needs stretch", one_of(stretch_signs)},
      {"[failure]", "slide", "float", "off", "break when abs(dg) >= slide", above(0).text()},
      {"[failure]", "bend", "float", "off", "break when abs(db) >= bend", above(0).text()},
      {"[failure]", "energy", "float", "off", "break when the pair's energy >= energy", above(0).text()},
      {"[failure]", "scatter", "table", "off", "per-pair scatter of the thresholds", ""},

      {"[failure.scatter]", "fields", "array of strings", std::string(none), "the thresholds scattered",
       "a non-empty subset of " + quoted_names(failure_scatter_fields)},
      {"[failure.scatter]", "amplitude", "float", text(sc.amplitude),
       "each scattered threshold times a factor uniform in [1 - amplitude, 1 + amplitude]", between(0, 1, false, true).text()},
      {"[failure.scatter]", "seed", "integer", text(int(sc.seed)), "four factors per pair, from a generator of its own",
       at_least(0).text()},

      {"[contact]", "enabled", "boolean", text(c.enabled), "false: grains that are not bonded pass through each other",
       "true, false"},
      {"[contact]", "stiffness", "float", "[interactions] a",
       "k of E_c = (k/2) max(0, r_i + r_j - abs(g_j - g_i) - 1e-12 (r_i + r_j))^2", above(0).text()},
      {"[contact]", "friction", "float", text(c.friction),
       "Coulomb coefficient mu: the tangential force at a contact sticks below mu f_n and slips at it (0: frictionless)",
       at_least(0).text()},
      {"[contact]", "tangential_stiffness", "float", "[contact] stiffness",
       "k_t of the tangential spring a sticking contact is (force per unit slip)", above(0).text()},
  };
  // [[constraint]] and [[load]] select their grains alike.
  for (const char* section : {"[[constraint]]", "[[load]]"}) {
    keys.push_back({section, "select", "string", "required", "which grains", selection});
    keys.push_back({section, "ids", "array of integers", std::string(none), "with select = \"ids\": grain ids",
                    "ids of the scene's grains"});
    keys.push_back({section, "box", "array of 4 floats", std::string(none),
                    "with select = \"box\": [xmin, ymin, xmax, ymax], reference centres inside, bounds included",
                    "xmin <= xmax, ymin <= ymax"});
  }
  const std::vector<Key> rest = {
      {"[[constraint]]", "ux", "float", "free", "prescribed x displacement ubar (times lambda)",
       "any; at least one of ux, uy, rotation; the same value where two constraints meet"},
      {"[[constraint]]", "uy", "float", "free", "prescribed y displacement ubar (times lambda)", "any"},
      {"[[constraint]]", "rotation", "float", "free", "prescribed rotation ubar, radians (times lambda)", "any"},
      {"[[load]]", "fx", "float", "0", "force along x per unit lambda on each selected grain", "any; not on a prescribed component"},
      {"[[load]]", "fy", "float", "0", "force along y per unit lambda on each selected grain", "any; not on a prescribed component"},
      {"[[load]]", "moment", "float", "0", "moment per unit lambda on each selected grain", "any; not on a prescribed component"},

      {"[path]", "method", "string", text(methods, p.method),
       "\"riks\": arc length; \"newton\": plain load control; \"relax\": dynamic relaxation (FIRE) at lambda = k * step",
       one_of(methods) + "; relax not with [failure]"},
      {"[path]", "lambda_end", "float", text(p.lambda_end), "stop when lambda reaches it (negative: the load backwards)",
       "non-zero"},
      {"[path]", "step", "float", text(p.step), "initial arc length (newton and relax: the lambda increment)", above(0).text()},
      {"[path]", "max_steps", "integer", text(p.max_steps), "converged steps at most", at_least(1).text()},
      {"[path]", "tolerance", "float", text(p.tolerance), "relative residual of an equilibrium (docs/model.md)",
       between(0, 1, true, true).text()},
      {"[path]", "max_iterations", "integer", text(p.max_iterations), "corrector iterations per step before a cut-back",
       at_least(1).text()},
      {"[path]", "target_iterations", "integer", text(p.target_iterations) + " (at most max_iterations)",
       "iterations per step the step control aims at", "in [1, max_iterations]"},
      {"[path]", "min_step", "float", text(p.min_step), "relative to step: cut-backs below it stop the run",
       between(0, 1, true, false).text()},
      {"[path]", "max_step", "float", text(p.max_step), "relative to step: the arc length grows at most to this (1: evenly spaced)",
       at_least(1).text()},
      {"[path]", "branch", "string", text(branches, p.branch),
       "at a simple bifurcation: \"switch\" to the new branch or \"stay\" on the current one (riks)", one_of(branches)},
      {"[path]", "unstable", "string", "\"snap\" with [failure], else \"follow\"",
       "where a state loses stability (riks): \"follow\" the unstable branch, or \"snap\" at fixed lambda to the stable "
       "state below, as under displacement control (docs/model.md, Snaps)", one_of(unstables)},
      {"[path]", "relax_tolerance", "float", text(p.relax_tolerance),
       "relax: relative residual at which FIRE stops at each lambda", between(0, 1, true, true).text()},
      {"[path]", "relax_max_iterations", "integer", text(p.relax_max_iterations),
       "relax: FIRE iterations per lambda before the run stops", at_least(1).text()},
      {"[path]", "threads", "integer", text(p.threads), "threads of every parallel part; 0: the cores available; run --threads wins",
       at_least(0).text()},
      {"[path]", "linear_solver", "string", text(linear_solvers, p.linear_solver),
       "\"krylov\": GMRES on the factorisation of the last converged state; \"direct\": a factorisation per iteration",
       one_of(linear_solvers)},
      {"[path]", "krylov_tolerance", "float", text(p.krylov_tolerance),
       "krylov: a solve stops at abs(K du + r) <= min(krylov_tolerance, relative residual) abs(r)",
       between(0, 1, true, true).text()},
      {"[path]", "krylov_max_iterations", "integer", text(p.krylov_max_iterations),
       "krylov: GMRES iterations per solve before the corrector refactorises", at_least(1).text()},
      {"[path]", "factorization", "string", "\"cholmod\" (\"mumps\" under mpirun -n N, N > 1)",
       "who factorises K_ff: this process (CHOLMOD) or MUMPS on every MPI rank", one_of(factorizations)},

      {"[render]", "frames", "boolean", text(r.frames), "one PNG per converged step (run --no-frames: none)", "true, false"},
      {"[render]", "color", "string", text(colors, r.color), "what colours the grains: energy density, its parts, or rotation",
       one_of(colors)},
      {"[render]", "width", "integer", text(r.width), "frame width in pixels (also of path.* and energy.*)", "in [16, 16384]"},
      {"[render]", "height", "integer", text(r.height), "frame height in pixels", "in [16, 16384]"},

      {"[output]", "vtk", "boolean", text(o.vtk), "also write DIR/vtk/ for ParaView (run --vtk: whatever the scene says)",
       "true, false"},
  };
  keys.insert(keys.end(), rest.begin(), rest.end());
  return keys;
}

// The names the reader allows in one section of the keys table.
std::vector<std::string_view> keys_in(std::string_view section) {
  std::vector<std::string_view> names;
  for (const Key& k : scene_keys())
    if (k.section == section) names.push_back(k.name);
  return names;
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
  t.allow(keys_in("[grains]"));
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
  // A jammed packing's contacts touch to the bisection's 1e-5 (docs/guide.md, Jammed packings): bonded within 1e-4.
  if (jammed) g.contact_tolerance = 1e-4;
  t.read("contact_tolerance", g.contact_tolerance, between(0, 1, false, true));
  t.read("loose", g.loose, loose_choices);
  return g;
}

// The scatter of the interaction constants and that of the failure thresholds: the same keys over
// different fields.
template <class S, std::size_t N>
S read_scatter(const Table& t, std::string_view section, const Choice<bool S::*> (&fields_of)[N]) {
  t.allow(keys_in(section));
  S s;
  if (auto fields = t.get("fields")) {
    const auto items = fields->elements();
    if (items.empty()) fields->fail(fmt::format("must name at least one of {}", quoted_names(fields_of)));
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
  t.allow(keys_in("[interactions]"));
  InteractionOptions o;
  t.read("a", o.a, at_least(0));
  t.read("b", o.b, at_least(0));
  t.read("c", o.c, at_least(0));
  if (auto scatter = t.table("scatter")) o.scatter = read_scatter(*scatter, "[interactions.scatter]", scatter_fields);
  return o;
}

FailureOptions read_failure(const Table& t) {
  t.allow(keys_in("[failure]"));
  FailureOptions f;
  for (auto [key, out] : {std::pair{"stretch", &f.stretch}, std::pair{"slide", &f.slide},
                          std::pair{"bend", &f.bend}, std::pair{"energy", &f.energy}})
    if (auto v = t.get(key)) *out = v->number(above(0));
  t.read("stretch_sign", f.both_signs, stretch_signs);
  if (t.get("stretch_sign") && !f.stretch) t.get("stretch_sign")->fail("needs a stretch threshold");
  if (auto scatter = t.table("scatter")) f.scatter = read_scatter(*scatter, "[failure.scatter]", failure_scatter_fields);
  if (!f.any()) t.fail("names no threshold: give at least one of stretch, slide, bend, energy");
  return f;
}

ContactOptions read_contact(const Table& t) {
  t.allow(keys_in("[contact]"));
  ContactOptions c;
  t.read("enabled", c.enabled);
  if (auto v = t.get("stiffness")) c.stiffness = v->number(above(0));
  if (auto v = t.get("friction")) c.friction = v->number(at_least(0));
  if (auto v = t.get("tangential_stiffness")) c.tangential_stiffness = v->number(above(0));
  if (c.friction > 0 && !c.enabled) t.get("friction")->fail("needs contact: [contact] enabled = false has no contacts");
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
  t.allow(keys_in("[[constraint]]"));
  Constraint c;
  c.select = read_selection(t);
  t.read("ux", c.ux);
  t.read("uy", c.uy);
  t.read("rotation", c.rotation);
  if (!c.ux && !c.uy && !c.rotation) t.fail("must name at least one of ux, uy, rotation");
  return c;
}

Load read_load(const Table& t) {
  t.allow(keys_in("[[load]]"));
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
  t.allow(keys_in("[path]"));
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
  t.read("unstable", p.unstable, unstables);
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
  t.allow(keys_in("[render]"));
  RenderOptions r;
  t.read("frames", r.frames);
  t.read("color", r.color, colors);
  t.read("width", r.width, {});
  t.read("height", r.height, {});
  validate_at(r, t);
  return r;
}

OutputOptions read_output(const Table& t) {
  t.allow(keys_in("[output]"));
  OutputOptions o;
  t.read("vtk", o.vtk);
  return o;
}

}  // namespace

std::string_view to_string(SelectKind kind) { return name_of(select_kinds, kind); }

const std::vector<Key>& scene_keys() {
  static const std::vector<Key> keys = make_keys();
  return keys;
}

Scene parse_scene(const std::string& text, const fs::path& file) {
  const std::string name = file.string();
  toml::table root;
  try {
    root = toml::parse(text, name);
  } catch (const toml::parse_error& e) {
    fail_at(name, e.source().begin.line, fmt::format("TOML syntax error: {}", e.description()));
  }
  const Table top(root, "", name);
  top.allow(keys_in(""));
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

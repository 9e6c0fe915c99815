#include <catch2/catch.hpp>
#include <toml++/toml.h>

#include <algorithm>

#include <array>
#include <filesystem>
#include <fstream>
#include <optional>
#include <random>
#include <string>
#include <utility>
#include <vector>
import lagrain.scene;
import lagrain.geometry;
import lagrain.testing;

using namespace lagrain::scene;
namespace fs = std::filesystem;
using Catch::Contains;

namespace {

Scene parse(const std::string& text) { return parse_scene(text, "test.toml"); }

// The message of the SceneError that `text` must raise.
std::string error_of(const std::string& text) {
  try {
    parse(text);
  } catch (const SceneError& e) {
    return e.what();
  }
  FAIL("no SceneError for:\n" << text);
  return {};
}

// Each scene must fail with exactly its message.
void check_errors(const std::vector<std::pair<std::string, std::string>>& cases) {
  for (const auto& [text, message] : cases) {
    INFO(text);
    CHECK(error_of(text) == message);
  }
}

using lagrain::testing::TempDir;

// "valid keys: ..." of a section, from the keys table the reader allows.
std::string valid(const std::string& section) {
  std::string names;
  for (const Key& k : scene_keys())
    if (k.section == section) names += (names.empty() ? "" : ", ") + k.name;
  return "valid keys: " + names;
}

const std::string example_scene = R"(title = "In-plane shear of a square-packed membrane"
[grains]
lattice = "square"
nx = 20
ny = 10
radius = 0.5
[interactions]
a = 1.0
b = 0.1
c = 0.5
)" + lagrain::testing::clamped_bottom + R"([[constraint]]
select = "top"
ux = 1.0
[path]
method = "riks"
lambda_end = 1.0
step = 0.05
max_steps = 400
tolerance = 1e-10
[render]
frames = true
color = "energy"
width = 1280
height = 720
)";

}  // namespace

TEST_CASE("ExampleSceneParsesToItsValues") {
  const Scene s = parse(example_scene);
  CHECK(s.file == "test.toml");
  CHECK(s.title == "In-plane shear of a square-packed membrane");
  CHECK(s.grains.lattice == Lattice::square);
  CHECK(s.grains.nx == 20);
  CHECK(s.grains.ny == 10);
  CHECK(s.grains.radius == 0.5);
  CHECK(s.grains.contact_tolerance == 1e-6);
  CHECK(s.interactions.a == 1.0);
  CHECK(s.interactions.b == 0.1);
  CHECK(s.interactions.c == 0.5);
  CHECK_FALSE((s.interactions.scatter.a || s.interactions.scatter.b || s.interactions.scatter.c));
  REQUIRE(s.constraints.size() == 2);
  CHECK(s.constraints[0].select.kind == SelectKind::bottom);
  CHECK(s.constraints[0].select.line == 12);
  CHECK(s.constraints[0].ux == 0.0);
  CHECK(s.constraints[0].uy == 0.0);
  CHECK(s.constraints[0].rotation == 0.0);
  CHECK(s.constraints[1].select.kind == SelectKind::top);
  CHECK(s.constraints[1].select.line == 17);
  CHECK(s.constraints[1].ux == 1.0);
  CHECK_FALSE(s.constraints[1].uy);
  CHECK_FALSE(s.constraints[1].rotation);
  CHECK(s.loads.empty());
  CHECK(s.path.method == Method::riks);
  CHECK(s.path.lambda_end == 1.0);
  CHECK(s.path.step == 0.05);
  CHECK(s.path.max_steps == 400);
  CHECK(s.path.tolerance == 1e-10);
  CHECK(s.render.frames);
  CHECK(s.render.color == ColorField::energy);
  CHECK(s.render.width == 1280);
  CHECK(s.render.height == 720);
}

TEST_CASE("MinimalSceneGetsEveryDefault") {
  const Scene s = parse("[grains]\nnx=3");
  CHECK(s.title.empty());
  CHECK(s.grains.lattice == Lattice::square);
  CHECK(s.grains.nx == 3);
  CHECK(s.grains.ny == 1);
  CHECK(s.grains.radius == 0.5);
  CHECK(s.grains.file.empty());
  CHECK(s.grains.contact_tolerance == 1e-6);
  CHECK(s.interactions.a == 1.0);
  CHECK(s.interactions.b == 0.1);
  CHECK(s.interactions.c == 0.5);
  CHECK_FALSE((s.interactions.scatter.a || s.interactions.scatter.b || s.interactions.scatter.c));
  CHECK(s.interactions.scatter.amplitude == 0.0);
  CHECK(s.interactions.scatter.seed == 1);
  CHECK(s.constraints.empty());
  CHECK(s.loads.empty());
  CHECK(s.path.method == Method::riks);
  CHECK(s.path.lambda_end == 1.0);
  CHECK(s.path.step == 0.05);
  CHECK(s.path.max_steps == 400);
  CHECK(s.path.tolerance == 1e-10);
  CHECK(s.path.max_iterations == 25);
  CHECK(s.path.target_iterations == 5);
  CHECK(s.path.min_step == 1e-9);
  CHECK(s.path.max_step == 10.0);
  CHECK(s.path.branch == Branch::switch_branch);
  CHECK(s.path.relax_tolerance == 1e-6);
  CHECK(s.path.relax_max_iterations == 1000000);
  CHECK(s.render.frames);
  CHECK(s.render.color == ColorField::energy);
  CHECK(s.render.width == 1280);
  CHECK(s.render.height == 720);
}

TEST_CASE("OptionalTablesParse") {
  const Scene s = parse(R"([interactions.scatter]
fields = ["c", "a"]
amplitude = 0.2
seed = 7
[[load]]
select = "ids"
ids = [42, 3]
fy = -1
[[load]]
select = "box"
box = [0, 1, 2.5, 3]
moment = 0.5
[path]
method = "newton"
max_iterations = 3
branch = "stay"
)");
  CHECK((s.interactions.scatter.a && !s.interactions.scatter.b && s.interactions.scatter.c));
  CHECK(s.interactions.scatter.amplitude == 0.2);
  CHECK(s.interactions.scatter.seed == 7);
  REQUIRE(s.loads.size() == 2);
  CHECK(s.loads[0].select.ids == std::vector<long>{42, 3});
  CHECK(s.loads[0].fy == -1.0);
  CHECK(s.loads[0].select.line == 6);
  CHECK(s.loads[1].select.box == std::array<double, 4>{0, 1, 2.5, 3});
  CHECK(s.loads[1].moment == 0.5);
  CHECK(s.path.method == Method::newton);
  CHECK(s.path.branch == Branch::stay);
  CHECK(s.path.target_iterations == 3);  // the default target follows a smaller max_iterations
}

TEST_CASE("RelaxKeysParse") {
  const Scene s = parse("[path]\nmethod = 'relax'\nrelax_tolerance = 1e-8\nrelax_max_iterations = 5000\nstep = 0.1");
  CHECK(s.path.method == Method::relax);
  CHECK(s.path.relax_tolerance == 1e-8);
  CHECK(s.path.relax_max_iterations == 5000);
  CHECK(s.path.step == 0.1);
  check_errors({
      {"[path]\nrelax_tolerance = 'tight'", "test.toml:2: key 'path.relax_tolerance': expected a number, got a string"},
      {"[path]\nrelax_max_iterations = 1e4", "test.toml:2: key 'path.relax_max_iterations': expected an integer, got a float"},
      {"[path]\nrelax_tolerence = 1e-6",
       "test.toml:2: unknown key 'path.relax_tolerence' (did you mean 'relax_tolerance'? " + valid("[path]") + ")"},
      {"[failure]\nstretch = 0.1\n[path]\nmethod = 'relax'",
       "test.toml:4: key 'path.method': \"relax\" does not model [failure]; use \"riks\" or \"newton\""},
  });
}

TEST_CASE("ThreadsKeyParses") {
  CHECK(parse("").path.threads == 0);  // the cores available
  CHECK(parse("[path]\nthreads = 3").path.threads == 3);
  check_errors({
      {"[path]\nthreads = -1", "test.toml:2: key 'path.threads': must be an integer >= 0, got -1"},
      {"[path]\nthreads = 'all'", "test.toml:2: key 'path.threads': expected an integer, got a string"},
  });
}

TEST_CASE("SyntaxErrorNamesLine") {
  CHECK_THAT(error_of("[grains]\nnx = = 3\n"), Catch::StartsWith("test.toml:2: TOML syntax error: "));
}

TEST_CASE("UnknownKeySuggestsNearestAndListsTheKeysOfItsTable") {
  check_errors({
      {"[grains]\nradious = 0.5", "test.toml:2: unknown key 'grains.radious' (did you mean 'radius'? " + valid("[grains]") + ")"},
      {"[[constraint]]\nselect = 'all'\nuxx = 1",
       "test.toml:3: unknown key 'constraint[1].uxx' (did you mean 'ux'? " + valid("[[constraint]]") + ")"},
      {"[interactions.scatter]\nseeed = 3",
       "test.toml:2: unknown key 'interactions.scatter.seeed' (did you mean 'seed'? " + valid("[interactions.scatter]") + ")"},
      {"titel = 'x'", "test.toml:1: unknown key 'titel' (did you mean 'title'? " + valid("") + ")"},
      {"[grains]\nny = 2\nzeta = 1\nalpha = 1", "test.toml:3: unknown key 'grains.zeta' (" + valid("[grains]") + ")"},
  });
  CHECK_THAT(valid("[grains]"), Catch::StartsWith("valid keys: lattice, nx, ny, radius, file, contact_tolerance"));
}

TEST_CASE("UnknownKeyFarFromAnyListsValidKeys") {
  CHECK(error_of("[render]\nresolution = 3") ==
        "test.toml:2: unknown key 'render.resolution' (valid keys: frames, color, width, height)");
}

TEST_CASE("TheKeysTableIsWhatTheReaderAllowsAndHoldsEveryGalleryKey") {
  // Every key of every gallery scene, as (section, key), is a line of the table.
  std::vector<std::string> used;
  const auto walk = [&](const auto& self, const toml::table& t, const std::string& section) -> void {
    for (auto&& [key, node] : t) {
      used.push_back(section + " " + std::string(key.str()));
      if (const auto* sub = node.as_table()) self(self, *sub, "[" + (section.empty() ? "" : section.substr(1, section.size() - 2) + ".") + std::string(key.str()) + "]");
      if (const auto* array = node.as_array(); array && array->is_array_of_tables())
        for (const auto& item : *array) self(self, *item.as_table(), "[[" + std::string(key.str()) + "]]");
    }
  };
  int scenes = 0;
  for (const auto& e : fs::directory_iterator(fs::path(LAGRAIN_SOURCE_DIR) / "gallery"))
    if (e.path().extension() == ".toml") walk(walk, toml::parse_file(e.path().string()), ""), ++scenes;
  REQUIRE(scenes >= 9);
  for (const auto& u : used) {
    INFO(u);
    CHECK(std::ranges::any_of(scene_keys(), [&](const Key& k) { return k.section + " " + k.name == u; }));
  }
  // Each line complete, each (section, key) once.
  for (const Key& k : scene_keys()) {
    INFO(k.section << " " << k.name);
    CHECK(!k.type.empty());
    CHECK(!k.meaning.empty());
    CHECK(std::ranges::count_if(scene_keys(), [&](const Key& o) { return o.section == k.section && o.name == k.name; }) == 1);
  }
}

TEST_CASE("WrongTypeNamesExpectedAndGot") {
  check_errors({
      {"[path]\nstep = 'big'", "test.toml:2: key 'path.step': expected a number, got a string"},
      {"title = 3", "test.toml:1: key 'title': expected a string, got an integer"},
      {"[render]\nframes = 1", "test.toml:2: key 'render.frames': expected a boolean, got an integer"},
      {"grains = 3", "test.toml:1: key 'grains': expected a table, got an integer"},
      {"[[load]]\nselect = 'ids'\nids = 4", "test.toml:3: key 'load[1].ids': expected an array, got an integer"},
  });
}

TEST_CASE("IntegerAcceptedWhereFloatExpected") { CHECK(parse("[grains]\nradius = 2").grains.radius == 2.0); }

TEST_CASE("FloatRefusedWhereIntegerExpected") {
  CHECK(error_of("[grains]\nnx = 3.0") == "test.toml:2: key 'grains.nx': expected an integer, got a float");
}

TEST_CASE("NonFiniteNumbersRefused") {
  check_errors({
      {"[grains]\nradius = nan", "test.toml:2: key 'grains.radius': must be a finite number, got nan"},
      {"[interactions]\na = inf", "test.toml:2: key 'interactions.a': must be a finite number, got inf"},
      {"[[constraint]]\nselect = 'top'\nux = -inf", "test.toml:3: key 'constraint[1].ux': must be a finite number, got -inf"},
  });
}

TEST_CASE("RangeRulesNameKeyAndRange") {
  check_errors({
      {"[grains]\nnx = -3", "test.toml:2: key 'grains.nx': must be an integer >= 1, got -3"},
      {"[grains]\nny = 0", "test.toml:2: key 'grains.ny': must be an integer >= 1, got 0"},
      {"[grains]\nradius = 0", "test.toml:2: key 'grains.radius': must be a number > 0, got 0"},
      {"[grains]\ncontact_tolerance = 1", "test.toml:2: key 'grains.contact_tolerance': must be a number in [0, 1), got 1"},
      {"[interactions]\nc = -0.5", "test.toml:2: key 'interactions.c': must be a number >= 0, got -0.5"},
      {"[interactions.scatter]\namplitude = 1.5", "test.toml:2: key 'interactions.scatter.amplitude': must be a number in [0, 1), got 1.5"},
      {"[interactions.scatter]\nseed = -1", "test.toml:2: key 'interactions.scatter.seed': must be an integer >= 0, got -1"},
      {"[interactions.scatter]\nfields = []", "test.toml:2: key 'interactions.scatter.fields': must name at least one of \"a\", \"b\", \"c\""},
      {"[interactions.scatter]\nfields = ['c', 'c']", "test.toml:2: key 'interactions.scatter.fields[2]': \"c\" is listed twice"},
      {"[path]\nlambda_end = 0", "test.toml:2: key 'path.lambda_end': must be a non-zero number, got 0"},
      {"[path]\nstep = 0", "test.toml:2: key 'path.step': must be a number > 0, got 0"},
      {"[path]\nmax_steps = 0", "test.toml:2: key 'path.max_steps': must be an integer >= 1, got 0"},
      {"[path]\ntolerance = 1", "test.toml:2: key 'path.tolerance': must be a number in (0, 1), got 1"},
      {"[path]\nmax_iterations = 0", "test.toml:2: key 'path.max_iterations': must be an integer >= 1, got 0"},
      {"[path]\ntarget_iterations = 30", "test.toml:2: key 'path.target_iterations': must be an integer in [1, 25], got 30"},
      {"[path]\nmin_step = 0", "test.toml:2: key 'path.min_step': must be a number in (0, 1], got 0"},
      {"[path]\nmax_step = 0.5", "test.toml:2: key 'path.max_step': must be a number >= 1, got 0.5"},
      {"[path]\nrelax_tolerance = 0", "test.toml:2: key 'path.relax_tolerance': must be a number in (0, 1), got 0"},
      {"[path]\nrelax_tolerance = 1", "test.toml:2: key 'path.relax_tolerance': must be a number in (0, 1), got 1"},
      {"[path]\nrelax_max_iterations = 0", "test.toml:2: key 'path.relax_max_iterations': must be an integer >= 1, got 0"},
      {"[render]\nwidth = 8", "test.toml:2: key 'render.width': must be an integer in [16, 16384], got 8"},
      {"[render]\nheight = 20000", "test.toml:2: key 'render.height': must be an integer in [16, 16384], got 20000"},
      {"[grains]\nnx = 3000000000", "test.toml:2: key 'grains.nx': must be an integer <= 2147483647, got 3000000000"},
  });
}

TEST_CASE("UnknownChoiceListsValidOnes") {
  check_errors({
      {"[path]\nmethod = 'arc'", "test.toml:2: key 'path.method': must be one of \"riks\", \"newton\", \"relax\", got \"arc\""},
      {"[path]\nbranch = 'jump'", "test.toml:2: key 'path.branch': must be one of \"switch\", \"stay\", got \"jump\""},
      {"[grains]\nlattice = 'cubic'", "test.toml:2: key 'grains.lattice': must be one of \"square\", \"hexagonal\", \"file\", \"jammed\", got \"cubic\""},
      {"[render]\ncolor = 'red'", "test.toml:2: key 'render.color': must be one of \"energy\", \"stretch\", \"bend\", \"slide\", \"rotation\", got \"red\""},
      {"[interactions.scatter]\nfields = ['d']", "test.toml:2: key 'interactions.scatter.fields[1]': must be one of \"a\", \"b\", \"c\", got \"d\""},
      {"[[load]]\nselect = 'middle'", "test.toml:2: key 'load[1].select': must be one of \"bottom\", \"top\", \"left\", \"right\", \"all\", \"ids\", \"box\", got \"middle\""},
  });
}

TEST_CASE("SelectionRules") {
  check_errors({
      {"[[constraint]]\nux = 0", "test.toml:1: key 'constraint[1].select': required"},
      {"[[load]]\nselect = 'ids'\nfx = 1", "test.toml:1: key 'load[1].ids': required with select = \"ids\""},
      {"[[load]]\nselect = 'ids'\nids = [1, 2.0]", "test.toml:3: key 'load[1].ids[2]': expected an integer, got a float"},
      {"[[load]]\nselect = 'ids'\nids = [-1]", "test.toml:3: key 'load[1].ids[1]': must be an integer >= 0, got -1"},
      {"[[load]]\nselect = 'top'\nids = [1]", "test.toml:3: key 'load[1].ids': has no meaning with select = \"top\""},
      {"[[load]]\nselect = 'ids'\nids = [1]\nbox = [0, 0, 1, 1]", "test.toml:4: key 'load[1].box': has no meaning with select = \"ids\""},
      {"[[load]]\nselect = 'box'\nbox = [0, 0, 1]", "test.toml:3: key 'load[1].box': expected 4 numbers [xmin, ymin, xmax, ymax], got 3"},
      {"[[load]]\nselect = 'box'\nbox = [2, 0, 1, 1]", "test.toml:3: key 'load[1].box': needs xmin <= xmax and ymin <= ymax, got [2, 0, 1, 1]"},
      {"[[constraint]]\nselect = 'all'\nux = 0\n[[constraint]]\nselect = 'top'", "test.toml:4: constraint[2]: must name at least one of ux, uy, rotation"},
  });
}

TEST_CASE("LoadSceneReportsUnreadableFile") {
  const TempDir dir;
  CHECK_THROWS_WITH(load_scene(dir.path / "absent.toml"),
                    (dir.path / "absent.toml").string() + ": cannot read scene file (No such file or directory)");
  CHECK_THROWS_WITH(load_scene(dir.path), dir.path.string() + ": cannot read scene file (is a directory)");
}

TEST_CASE("FileLatticeResolvesPackingBesideScene") {
  const TempDir dir;
  const fs::path packing = dir.write("packing.csv", "x,y,radius\n0,0,0.5\n");
  const Scene s = load_scene(dir.write("scene.toml", "[grains]\nlattice = 'file'\nfile = 'packing.csv'\n"));
  CHECK(s.grains.lattice == Lattice::file);
  CHECK(s.grains.file == packing);
  CHECK(s.grains.file.is_absolute());
}

TEST_CASE("FileLatticeRules") {
  const TempDir dir;
  dir.write("packing.csv", "0,0,0.5\n");
  fs::create_directory(dir.path / "folder");
  const auto error_in_dir = [&](const std::string& text) {
    const fs::path scene = dir.write("scene.toml", text);
    try {
      load_scene(scene);
    } catch (const SceneError& e) {
      return std::string(e.what()).substr(scene.string().size());
    }
    return std::string("no error");
  };
  const std::string file = "[grains]\nlattice = 'file'\n";
  CHECK(error_in_dir(file) == ":1: key 'grains.file': required with lattice = \"file\"");
  CHECK(error_in_dir(file + "file = 'packing.csv'\nnx = 3") == ":4: key 'grains.nx': has no meaning with lattice = \"file\"");
  CHECK(error_in_dir(file + "radius = 1\nfile = 'packing.csv'") == ":3: key 'grains.radius': has no meaning with lattice = \"file\"");
  CHECK(error_in_dir("[grains]\nfile = 'packing.csv'") == ":2: key 'grains.file': has no meaning with lattice = \"square\"");
  CHECK(error_in_dir(file + "file = 'nope.csv'") ==
        ":3: key 'grains.file': no such file '" + (dir.path / "nope.csv").string() + "'");
  CHECK(error_in_dir(file + "file = 'folder'") ==
        ":3: key 'grains.file': '" + (dir.path / "folder").string() + "' is not a regular file");
}

TEST_CASE("PackingFileRowsBecomeGrains") {
  const TempDir dir;
  lagrain::scene::GrainsOptions options;
  options.lattice = Lattice::file;
  options.file = dir.write("p.csv", "# a comment\nx, y, radius\n\n0,0,0.5\n1.5, -2, 0.25\r\n");
  const auto grains = lagrain::geometry::build_grains(options);
  REQUIRE(grains.size() == 2);
  CHECK((grains[1].x == 1.5 && grains[1].y == -2 && grains[1].radius == 0.25));
}

TEST_CASE("PackingFileBadRowNamesTheRow") {
  const TempDir dir;
  lagrain::scene::GrainsOptions options;
  options.lattice = Lattice::file;
  const auto error_for = [&](const std::string& csv) {
    options.file = dir.write("p.csv", csv);
    try {
      lagrain::geometry::build_grains(options);
    } catch (const SceneError& e) {
      return std::string(e.what()).substr(options.file.string().size());
    }
    return std::string("no error");
  };
  CHECK(error_for("x,y,radius\n0,0,1\n# fine\n1,2\n") == ":4: expected three numbers x,y,radius, got '1,2'");
  CHECK(error_for("0,0,1\n1,zwei,1\n") == ":2: expected three numbers x,y,radius, got '1,zwei,1'");
  CHECK(error_for("0,0,1\n1,2,-1\n") == ":2: radius must be > 0, got '1,2,-1'");
  CHECK(error_for("x,y,r\n0,0,1\n") == ":1: expected the header 'x,y,radius', got 'x,y,r'");
  CHECK(error_for("# only a comment\n\n") == ": the packing file has no grain");
}

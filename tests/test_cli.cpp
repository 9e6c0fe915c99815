// The real binary, as a user runs it. Bad input of every class: exit status 2, one line on stderr
// naming the culprit, and an existing output folder left byte for byte as it was (how fast a
// refusal is belongs to benchmarks, not to a test on a shared machine). A solve stopped early: exit 1, the converged steps kept. Runs are bitwise repeatable.
#include <catch2/catch.hpp>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>
import lagrain.testing;

namespace fs = std::filesystem;
using Catch::Contains;

namespace {

using lagrain::testing::read;
using lagrain::testing::Run;
using lagrain::testing::run_binary;
using lagrain::testing::snapshot;
using TempDir = lagrain::testing::TempDir;

// A scene the binary runs to the end in a fraction of a second; the bad ones are edits of it.
const std::string good_scene = R"(title = "a small shear"
[grains]
nx = 4
ny = 3
)" + lagrain::testing::clamped_bottom + R"([[constraint]]
select = "top"
ux = 0.5
uy = 0.0
rotation = 0.0
[path]
step = 0.25
)";

std::string edit(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  REQUIRE(at != std::string::npos);
  return text.replace(at, from.size(), to);
}

struct Bad {
  std::string scene;                               // written as scene.toml, unless empty
  std::map<std::string, std::string> files = {};   // more files beside it
  std::vector<std::string> names;                  // what the one line must name
  std::string args = "run scene.toml --out out --no-frames";
};

// The checks every refused input must pass.
void expect_refused(const Bad& bad) {
  const TempDir dir;
  if (!bad.scene.empty()) dir.write("scene.toml", bad.scene);
  for (const auto& [name, text] : bad.files) dir.write(name, text);
  dir.write("out/marker.txt", "an earlier run's file\n");
  dir.write("out/path.csv", "step,lambda\n0,0\n1,0.5\n");
  const auto before = snapshot(dir.path / "out");

  const Run r = run_binary(dir, bad.args);
  INFO("stderr: " << r.err);
  CHECK(r.status == 2);
  CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
  CHECK(r.err.back() == '\n');
  for (const auto& name : bad.names) CHECK_THAT(r.err, Contains(name));
  CHECK(r.out.empty());
  CHECK(snapshot(dir.path / "out") == before);
}

}  // namespace

TEST_CASE("TheGoodSceneReachesTheEnd") {
  // The bad scenes below are one edit away from this one, so their refusals are the edit's.
  const TempDir dir;
  dir.write("scene.toml", good_scene);
  const Run r = run_binary(dir, "run scene.toml --out out --no-frames");
  INFO("stderr: " << r.err);
  CHECK(r.status == 0);
  CHECK(r.err.empty());
  CHECK(fs::exists(dir.path / "out" / "summary.txt"));
}

TEST_CASE("RefusedTomlSyntaxError") {
  expect_refused({.scene = edit(good_scene, "[path]", "[path"), .names = {"scene.toml:15:", "TOML syntax error"}});
}

TEST_CASE("RefusedUnknownKeyWithSuggestion") {
  expect_refused({.scene = edit(good_scene, "ny = 3", "nyy = 3"),
                  .names = {"scene.toml:4:", "unknown key 'grains.nyy'", "did you mean 'ny'?"}});
}

TEST_CASE("RefusedWrongType") {
  expect_refused({.scene = edit(good_scene, "nx = 4", "nx = \"four\""),
                  .names = {"scene.toml:3:", "key 'grains.nx'", "expected an integer, got a string"}});
}

TEST_CASE("RefusedNegativeRadius") {
  expect_refused({.scene = edit(good_scene, "ny = 3", "ny = 3\nradius = -0.5"),
                  .names = {"scene.toml:5:", "key 'grains.radius'", "got -0.5"}});
}

TEST_CASE("RefusedNegativeStiffness") {
  expect_refused({.scene = good_scene + "[interactions]\nc = -2\n",
                  .names = {"scene.toml:18:", "key 'interactions.c'", "got -2"}});
}

TEST_CASE("RefusedNan") {
  expect_refused({.scene = edit(good_scene, "step = 0.25", "step = nan"),
                  .names = {"scene.toml:16:", "key 'path.step'", "finite", "nan"}});
}

TEST_CASE("RefusedNegativeStep") {
  expect_refused({.scene = edit(good_scene, "step = 0.25", "step = -0.25"),
                  .names = {"scene.toml:16:", "key 'path.step'", "got -0.25"}});
}

TEST_CASE("RefusedMissingPackingFile") {
  expect_refused({.scene = edit(good_scene, "nx = 4\nny = 3", "lattice = \"file\"\nfile = \"absent.csv\""),
                  .names = {"scene.toml:4:", "key 'grains.file'", "absent.csv"}});
}

TEST_CASE("RefusedPackingFileWithABadRow") {
  expect_refused({.scene = edit(good_scene, "nx = 4\nny = 3", "lattice = \"file\"\nfile = \"packing.csv\""),
                  .files = {{"packing.csv", "x,y,radius\n0,0,0.5\n1,0,half\n2,0,0.5\n"}},
                  .names = {"packing.csv:3:", "'1,0,half'"}});
}

TEST_CASE("RefusedSelectionThatSelectsNothing") {
  expect_refused({.scene = edit(good_scene, "select = \"top\"", "select = \"box\"\nbox = [50, 50, 60, 60]"),
                  .names = {"scene.toml:11:", "selection 'box' selects no grain"}});
}

TEST_CASE("RefusedIdThatDoesNotExist") {
  expect_refused({.scene = edit(good_scene, "select = \"top\"", "select = \"ids\"\nids = [3, 99]"),
                  .names = {"scene.toml:11:", "grain 99 does not exist", "12 grains"}});
}

TEST_CASE("RefusedUnknownMethod") {
  expect_refused({.scene = good_scene + "method = \"bfgs\"\n",
                  .names = {"scene.toml:17:", "key 'path.method'", "\"bfgs\"", "\"riks\""}});
}

TEST_CASE("RefusedUnknownColourField") {
  expect_refused({.scene = good_scene + "[render]\ncolor = \"pressure\"\n",
                  .names = {"scene.toml:18:", "key 'render.color'", "\"pressure\"", "\"energy\""}});
}

TEST_CASE("RefusedTooLargeLattice") {
  expect_refused({.scene = edit(good_scene, "nx = 4\nny = 3", "nx = 100000\nny = 100000"),
                  .names = {"scene.toml:3:", "grains.nx * grains.ny", "10000000000 grains"}});
}

TEST_CASE("RefusedLooseGrain") {
  expect_refused({.scene = edit(good_scene, "nx = 4\nny = 3", "lattice = \"file\"\nfile = \"packing.csv\"\nloose = \"refuse\""),
                  .files = {{"packing.csv", "x,y,radius\n0,0,0.5\n1,0,0.5\n0,1,0.5\n1,1,0.5\n8,0.5,0.5\n"}},
                  .names = {"scene.toml: grain 4 has no interaction", "it is loose"}});
}

TEST_CASE("RefusedUnconstrainedRigidMotion") {
  expect_refused({.scene = edit(edit(good_scene, "uy = 0.0\nrotation = 0.0\n[[constraint]]\nselect = \"top\"",
                                     "[[constraint]]\nselect = \"top\""),
                                "uy = 0.0\nrotation = 0.0\n[path]", "[path]"),
                  .names = {"scene.toml: the assembly (12 grains, all interacting) is not held",
                            "can translate along y"}});
}

TEST_CASE("RefusedNothingDrivesThePath") {
  expect_refused({.scene = edit(good_scene, "ux = 0.5", "ux = 0.0"), .names = {"scene.toml:", "nothing drives the path"}});
}

TEST_CASE("RefusedMissingSceneFile") {
  expect_refused({.scene = "", .names = {"absent.toml", "cannot read scene file"},
                  .args = "run absent.toml --out out --no-frames"});
}

TEST_CASE("RefusedBadCommandLineKeepsTheFolder") {
  const TempDir dir;
  dir.write("scene.toml", good_scene);
  dir.write("out/marker.txt", "an earlier run's file\n");
  const auto before = snapshot(dir.path / "out");
  const Run r = run_binary(dir, "run scene.toml --no-frames");
  CHECK(r.status == 2);
  CHECK_THAT(r.err, Contains("--out is required"));
  CHECK(snapshot(dir.path / "out") == before);
}

TEST_CASE("RefusedBadCommandLineInOneLine") {
  // CLI11's exit() adds "Run with --help for more information." (tools/lagrain.cpp).
  expect_refused({.scene = good_scene, .names = {"--out"}, .args = "run scene.toml --no-frames"});
}

TEST_CASE("DiagramRefusesAnUnknownMeasureInOneLineNamingIt") {
  expect_refused({.scene = good_scene, .names = {"--measure", "'pressure'", "amplitude, load_displacement or grain:ID:x|y|rotation"},
                  .args = "diagram scene.toml --out out --no-frames --measure pressure"});
  expect_refused({.scene = good_scene, .names = {"--measure", "'grain:12:y'", "no grain 12", "0..11"},
                  .args = "diagram scene.toml --out out --no-frames --measure grain:12:y"});
}

TEST_CASE("RefusedValueWithANewlineInOneLine") {
  // The scene module quotes a bad string value as it is, newline included (modules/scene/scene.cpp).
  expect_refused({.scene = good_scene + "method = \"ri\\nks\"\n", .names = {"key 'path.method'"}});
}

TEST_CASE("RefusedEmptyPackingFileName") {
  // fs::absolute("") throws std::filesystem::filesystem_error past app::run: abort, status 134
  // (resolve_packing, modules/scene/scene.cpp).
  expect_refused({.scene = edit(good_scene, "nx = 4\nny = 3", "lattice = \"file\"\nfile = \"\""),
                  .names = {"key 'grains.file'"}});
}

TEST_CASE("RefusedLatticeBeyondTheRangeOfDoubles") {
  // radius = 1e308 gives infinite centres; find_pairs casts NaN to int (UB; std::length_error, abort,
  // in a release build: modules/geometry/geometry.cpp:106).
  expect_refused({.scene = edit(good_scene, "ny = 3", "ny = 3\nradius = 1e308"), .names = {"key 'grains.radius'"}});
}

TEST_CASE("RefusedSceneCreatesNoOutputFolder") {
  const TempDir dir;
  dir.write("scene.toml", edit(good_scene, "ux = 0.5", "ux = 0.0"));
  CHECK(run_binary(dir, "run scene.toml --out fresh/run --no-frames").status == 2);
  CHECK(!fs::exists(dir.path / "fresh"));
}

TEST_CASE("SolveStoppedEarlyKeepsTheConvergedSteps") {
  const TempDir dir;
  dir.write("scene.toml", edit(good_scene, "step = 0.25", "step = 0.05\nmax_steps = 2"));
  const Run r = run_binary(dir, "run scene.toml --out out --no-frames");
  INFO("stderr: " << r.err);
  CHECK(r.status == 1);
  CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
  CHECK_THAT(r.err, Contains("max_steps = 2 reached at lambda = "));
  std::istringstream path(read(dir.path / "out" / "path.csv"));
  std::string line;
  std::getline(path, line);
  CHECK(line ==
        "step,lambda,energy,stretch,bend,slide,reaction,iterations,residual,negative_eigenvalues,event,load_displacement,contacts,contact,dissipated");
  int rows = 0;
  double previous_lambda = -1;
  while (std::getline(path, line)) {
    INFO("path.csv row: " << line);
    std::vector<std::string> fields;
    std::istringstream row(line);
    for (std::string f; std::getline(row, f, ',');) fields.push_back(f);
    REQUIRE(fields.size() == 15);
    CHECK(std::stoi(fields[0]) == rows);
    const double lambda = std::stod(fields[1]);
    CHECK(lambda > previous_lambda);
    previous_lambda = lambda;
    for (int k = 2; k <= 8; ++k) CHECK_NOTHROW(std::stod(fields[k]));
    CHECK(fs::exists(dir.path / "out" / "states" / ("step-0000" + std::to_string(rows) + ".csv")));
    ++rows;
  }
  CHECK(rows == 3);
  CHECK(previous_lambda < 1.0);
}

TEST_CASE("RunsAreBitwiseIndependentOfTheThreadCount") {
  const TempDir dir;
  dir.write("scene.toml", R"(
[grains]
lattice = "hexagonal"
nx = 16
ny = 10
[interactions.scatter]
fields = ["a", "b", "c"]
amplitude = 0.3
seed = 5
)" + lagrain::testing::clamped_bottom + R"([[constraint]]
select = "top"
ux = 1.5
uy = -0.2
rotation = 0.0
[path]
step = 0.1
max_steps = 12
)");
  std::vector<std::map<std::string, std::string>> results;
  // The thread count from the environment and from --threads (which wins over it).
  const std::vector<std::pair<std::string, std::string>> variants = {
      {"", "OMP_NUM_THREADS=1"}, {"", "OMP_NUM_THREADS=1"}, {"", "OMP_NUM_THREADS=2"}, {"", "OMP_NUM_THREADS=2"},
      {" --threads 1", ""}, {" --threads 2", ""}, {" --threads 2", "OMP_NUM_THREADS=1"}};
  for (const auto& [option, env] : variants) {
    const std::string out = std::string("out") + std::to_string(results.size());
    const Run r = run_binary(dir, "run scene.toml --out " + out + " --no-frames" + option, env);
    INFO(env << option << " stderr: " << r.err);
    REQUIRE(r.status <= 1);  // reaching lambda_end or not, the steps done must agree
    CHECK(r.err.find("OMP:") == std::string::npos);  // no runtime warning on stderr
    if (option == " --threads 2")  // given 2, used 2 (or the cores there are, if fewer)
      CHECK_THAT(read(dir.path / out / "summary.txt"), Catch::Contains("threads (given / used)      2 / "));
    std::map<std::string, std::string> files;
    files["path.csv"] = read(dir.path / out / "path.csv");
    for (const char* sub : {"states", "model"})
      for (const auto& e : fs::directory_iterator(dir.path / out / sub))
        files[std::string(sub) + "/" + e.path().filename().string()] = read(e.path());
    results.push_back(std::move(files));
  }
  REQUIRE(results[0].size() > 6);  // several states, not only the reference one
  for (std::size_t k = 1; k < results.size(); ++k) {
    INFO("run " << k << " against run 0");
    CHECK(results[k] == results[0]);
  }
}

TEST_CASE("ThreadsOptionOutOfRangeIsRefused") {
  const TempDir dir;
  dir.write("scene.toml", "[[constraint]]\nselect = 'left'\nux = 0.0\nuy = 0.0\nrotation = 0.0\n"
                          "[[constraint]]\nselect = 'right'\nux = 0.1\n");
  const Run r = run_binary(dir, "run scene.toml --out out --threads 0");
  CHECK(r.status == 2);
  CHECK(r.err == "lagrain: --threads: Value 0 not in range 1 to 4096 (see lagrain --help)\n");
  CHECK_FALSE(fs::exists(dir.path / "out"));
}

TEST_CASE("TheInstalledProgramSaysItsVersionAndRunsFromAnotherFolder") {
  const TempDir dir;
  const fs::path prefix = dir.path / "prefix";
  const std::string install = "'" LAGRAIN_CMAKE "' --install '" LAGRAIN_BUILD_DIR "' --prefix '" + prefix.string() +
                              "' >'" + (dir.path / "io" / "install.txt").string() + "' 2>&1";
  REQUIRE(std::system(install.c_str()) == 0);
  const fs::path program = prefix / "bin" / "lagrain";
  REQUIRE(fs::exists(program));
  // From a folder that is neither the source nor the build tree, with the scene given by its full path.
  const fs::path elsewhere = dir.path / "elsewhere";
  fs::create_directories(elsewhere);
  const auto in_elsewhere = [&](const std::string& args) {
    const std::string command = "cd '" + elsewhere.string() + "' && '" + program.string() + "' " + args +
                                " >../io/stdout.txt 2>../io/stderr.txt </dev/null";
    const int raw = std::system(command.c_str());
    return Run{WIFEXITED(raw) ? WEXITSTATUS(raw) : -1, read(dir.path / "io" / "stdout.txt"), read(dir.path / "io" / "stderr.txt")};
  };
  const Run version = in_elsewhere("--version");
  INFO(version.err);
  CHECK(version.status == 0);
  CHECK(version.out.rfind("lagrain " LAGRAIN_PROJECT_VERSION, 0) == 0);
  if (fs::exists(fs::path(LAGRAIN_SOURCE_DIR) / ".git")) CHECK_THAT(version.out, Contains("(commit "));
  const Run run = in_elsewhere("run '" LAGRAIN_SOURCE_DIR "/gallery/shear-square.toml' --out out");
  INFO(run.err);
  CHECK(run.status == 0);
  CHECK(fs::exists(elsewhere / "out" / "frames" / "step-00020.png"));  // rendered, with its font
}

// Frames of whole runs and the gallery built from them: one PNG per step showing the deformed
// assembly, byte-identical from run to run, and gallery pictures that are those files.
#include <catch2/catch.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <sstream>
#include <string>
#include <vector>
#include <fmt/format.h>
import lagrain.io;
import lagrain.output;
import lagrain.render;
import lagrain.app;
import lagrain.testing;

namespace fs = std::filesystem;
using namespace lagrain;

namespace {

using Rgb = std::array<std::uint8_t, 3>;

constexpr double kPi = 3.141592653589793;

// A chain of 5 grains, grain 0 clamped, grain 4 turned by pi: a half ring, every rotation in [0, pi].
const std::string kHalfRing = R"(title = "half ring"
[grains]
nx = 5
ny = 1
[[constraint]]
select = "ids"
ids = [0]
ux = 0.0
uy = 0.0
rotation = 0.0
[[constraint]]
select = "ids"
ids = [4]
rotation = 3.141592653589793
[path]
step = 0.25
max_step = 1
[render]
color = "rotation"
width = 320
height = 200
)";

// A small sheared hexagonal block with scattered pairs: many grains, bonds and colours per frame.
const std::string kShearedBlock = R"([grains]
lattice = "hexagonal"
nx = 6
ny = 4
[interactions.scatter]
fields = ["a", "b", "c"]
amplitude = 0.5
seed = 7
)" + lagrain::testing::clamped_bottom + R"([[constraint]]
select = "top"
ux = 1.5
uy = 0.0
rotation = 0.0
[path]
step = 0.2
max_step = 1
[render]
width = 320
height = 200
)";

fs::path fresh_dir(const std::string& name) {
  const fs::path dir = testing::scratch("frames") / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

fs::path write_file(const fs::path& file, const std::string& text) {
  std::ofstream(file) << text;
  return file;
}

std::string bytes(const fs::path& file) { return io::read_all(file); }  // throws (fails) when missing

// The `step` column of path.csv.
std::vector<int> path_steps(const fs::path& run) {
  std::vector<int> steps;
  for (const auto& row : output::read_path(run / "path.csv")) steps.push_back(row.step);
  return steps;
}

struct Grain {
  double x, y, rotation;
};

std::vector<Grain> read_state(const fs::path& file) {
  const auto s = output::read_state(file);
  std::vector<Grain> g;
  for (std::size_t k = 0; k < s.x.size(); ++k) g.push_back({s.x[k], s.y[k], s.rotation[k]});
  return g;
}

Rgb pixel_at(const render::Image& image, std::array<double, 2> p) {
  const std::size_t i = (std::size_t(p[1]) * image.width + std::size_t(p[0])) * 3;
  return {image.rgb[i], image.rgb[i + 1], image.rgb[i + 2]};
}

int max_channel_difference(Rgb a, Rgb b) {
  int d = 0;
  for (int c = 0; c < 3; ++c) d = std::max(d, std::abs(int(a[c]) - int(b[c])));
  return d;
}

// The names of the files in dir, sorted.
std::vector<std::string> names(const fs::path& dir) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir)) out.push_back(e.path().filename().string());
  std::sort(out.begin(), out.end());
  return out;
}

// num_frames of an APNG's acTL chunk (0 if there is none).
std::uint32_t apng_frames(const std::string& png) {
  const auto at = png.find("acTL");
  if (at == std::string::npos || at + 8 > png.size()) return 0;
  std::uint32_t n = 0;
  for (int k = 0; k < 4; ++k) n = (n << 8) | std::uint8_t(png[at + 4 + k]);
  return n;
}

}  // namespace

TEST_CASE("ARunWritesOneFrameOfTheDeformedAssemblyPerStep") {
  unsetenv("DISPLAY");  // OSMesa renders offscreen: no display may be needed
  const fs::path dir = fresh_dir("half-ring");
  const fs::path run = dir / "run";
  REQUIRE(app::run(write_file(dir / "scene.toml", kHalfRing).string(), run.string(), {.quiet = true}) == 0);
  const auto steps = path_steps(run);
  REQUIRE(steps.size() >= 5);

  // Exactly one frame per path.csv row, named after its step.
  std::vector<std::string> expected;
  for (int s : steps) expected.push_back(output::step_name(s) + ".png");
  std::sort(expected.begin(), expected.end());
  REQUIRE(names(run / "frames") == expected);

  // The camera the run used: every grain of every step in view (radius 0.5); colours over [0, pi].
  std::vector<std::vector<Grain>> states;
  render::View view;
  view.xmin = view.ymin = std::numeric_limits<double>::infinity();
  view.xmax = view.ymax = -view.xmin;
  for (int s : steps) {
    states.push_back(read_state(run / "states" / (output::step_name(s) + ".csv")));
    for (const auto& g : states.back()) {
      view.xmin = std::min(view.xmin, g.x - 0.5);
      view.xmax = std::max(view.xmax, g.x + 0.5);
      view.ymin = std::min(view.ymin, g.y - 0.5);
      view.ymax = std::max(view.ymax, g.y + 0.5);
    }
  }
  REQUIRE(states.back()[4].rotation == Approx(kPi));
  render::Renderer renderer(320, 200);  // only for world_to_pixel: the layout of a 320 x 200 frame

  for (std::size_t k = 0; k < steps.size(); ++k) {
    INFO("step " << steps[k]);
    const auto image = render::read_png(run / "frames" / expected[k]);
    REQUIRE(image.width == 320);
    REQUIRE(image.height == 200);
    REQUIRE(image.rgb.size() == std::size_t(320) * 200 * 3);
    const auto white = std::size_t(std::count(image.rgb.begin(), image.rgb.end(), std::uint8_t(255)));
    REQUIRE(white < image.rgb.size() * 95 / 100);  // something is drawn
    // Grain 0, clamped at the origin and never turned: the bottom of the colour scale, left of its
    // centre (its rotation mark points right, along its bond).
    CHECK(max_channel_difference(pixel_at(image, renderer.world_to_pixel(view, -0.25, 0.0)), render::colormap(0.0)) <= 3);
    // Grain 4 where this step put it, coloured by its rotation; sampled beside the chain, off its
    // bond and its rotation mark (both along the chain's direction, which turns with it).
    const Grain& g = states[k][4];
    const auto p = renderer.world_to_pixel(view, g.x - 0.25 * std::sin(g.rotation), g.y + 0.25 * std::cos(g.rotation));
    CHECK(max_channel_difference(pixel_at(image, p), render::colormap(g.rotation / kPi)) <= 3);
  }
  // The assembly deforms: the last frame differs from the first where grain 4 went.
  CHECK(bytes(run / "frames" / expected.front()) != bytes(run / "frames" / expected.back()));
}

TEST_CASE("TheSameSceneRunTwiceGivesByteIdenticalFramesPathAndStates") {
  unsetenv("DISPLAY");
  const fs::path dir = fresh_dir("twice");
  const fs::path scene = write_file(dir / "scene.toml", kShearedBlock);
  REQUIRE(app::run(scene.string(), (dir / "a").string(), {.quiet = true}) == 0);
  REQUIRE(app::run(scene.string(), (dir / "b").string(), {.quiet = true}) == 0);
  REQUIRE(bytes(dir / "a" / "path.csv") == bytes(dir / "b" / "path.csv"));
  for (const char* sub : {"frames", "states", "model"}) {
    const auto files = names(dir / "a" / sub);
    REQUIRE(files == names(dir / "b" / sub));
    REQUIRE(files.size() >= 3);
    for (const auto& f : files) {
      INFO(sub << "/" << f);
      CHECK(bytes(dir / "a" / sub / f) == bytes(dir / "b" / sub / f));
    }
  }
  // Every chart in each of its formats (the PDF's dates are fixed, the SVG's ids count from 1).
  for (const char* chart : {"path", "energy"})
    for (const char* format : {".png", ".svg", ".pdf"}) {
      const std::string file = std::string(chart) + format;
      INFO(file);
      REQUIRE(fs::exists(dir / "a" / file));
      CHECK(bytes(dir / "a" / file) == bytes(dir / "b" / file));
    }
}

TEST_CASE("TheGalleryCollectsEachScenesPicturesAndIsDeterministic") {
  unsetenv("DISPLAY");
  const fs::path dir = fresh_dir("gallery");
  const fs::path scenes = dir / "scenes", work = dir / "work";
  fs::create_directories(scenes);
  write_file(scenes / "half-ring.toml", kHalfRing);
  write_file(scenes / "block.toml", kShearedBlock);
  write_file(scenes / "notes.txt", "not a scene");
  REQUIRE(app::gallery(scenes.string(), work.string()) == 0);

  const fs::path images = scenes / "images";
  REQUIRE(names(images) == std::vector<std::string>{"block-anim.png", "block-path.pdf", "block-path.png", "block-path.svg",
                                                    "block.png", "half-ring-anim.png", "half-ring-path.pdf",
                                                    "half-ring-path.png", "half-ring-path.svg", "half-ring.png"});
  for (const std::string name : {"block", "half-ring"}) {
    INFO(name);
    const fs::path run = work / name;
    const auto steps = path_steps(run);
    // The still is the last frame, the chart the run's path.png, byte for byte.
    CHECK(bytes(images / (name + ".png")) == bytes(run / "frames" / (output::step_name(steps.back()) + ".png")));
    for (const char* format : {".png", ".svg", ".pdf"})
      CHECK(bytes(images / (name + "-path" + format)) == bytes(run / (std::string("path") + format)));
    // The animation: every step (fewer than 40 here), at half size, first frame readable by any PNG reader.
    const std::string anim = bytes(images / (name + "-anim.png"));
    CHECK(apng_frames(anim) == steps.size());
    const auto still = render::read_png(images / (name + "-anim.png"));
    CHECK(still.width == 160);
    CHECK(still.height == 100);
  }

  // Run again: the same bytes.
  std::vector<std::string> first, again;
  for (const auto& f : names(images)) first.push_back(bytes(images / f));
  REQUIRE(app::gallery(scenes.string(), work.string()) == 0);
  for (const auto& f : names(images)) again.push_back(bytes(images / f));
  CHECK(again == first);
}

TEST_CASE("TheGalleryDrawsTheWholeDiagramOfTheScenesItsListNames") {
  unsetenv("DISPLAY");
  const fs::path dir = fresh_dir("gallery-diagram");
  const fs::path scenes = dir / "scenes", work = dir / "work";
  fs::create_directories(scenes);
  // A short Euler column: the straight path and its buckled branches, a few frames each.
  write_file(scenes / "column.toml", R"(title = "column"
[grains]
nx = 1
ny = 11
[interactions]
a = 1e5
b = 1.0
c = 1e5
)" + lagrain::testing::clamped_bottom + R"([[constraint]]
select = "top"
uy = -3.0
[path]
lambda_end = 0.05
step = 0.01
[render]
width = 320
height = 200
)");
  write_file(scenes / "diagrams.txt", "# the scenes whose diagram is drawn\n  column  # a comment\n\n");
  REQUIRE(app::gallery(scenes.string(), work.string()) == 0);
  const fs::path images = scenes / "images", out = work / "column-diagram";
  for (const char* format : {".png", ".svg", ".pdf"})
    CHECK(bytes(images / (std::string("column-diagram") + format)) == bytes(out / (std::string("diagram") + format)));
  // Each branch's animation, made by `diagram` beside diagram.png: every step of the branch, half size.
  int branches = 0;
  for (; fs::exists(out / fmt::format("branch-{:02d}", branches)); ++branches) {
    const std::string anim = bytes(images / fmt::format("column-diagram-branch-{:02d}-anim.png", branches));
    CHECK(anim == bytes(out / fmt::format("branch-{:02d}-anim.png", branches)));
    CHECK(apng_frames(anim) == path_steps(out / fmt::format("branch-{:02d}", branches)).size());
    CHECK(render::read_png(out / fmt::format("branch-{:02d}-anim.png", branches)).width == 160);
  }
  CHECK(branches >= 3);  // the straight path and both halves of its first branch at least

  write_file(scenes / "diagrams.txt", "column\nabsent\n");  // a name without its scene fails the gallery
  CHECK(app::gallery(scenes.string(), work.string()) == 1);
}

TEST_CASE("TheGalleryFailsIfAnySceneFailsOrThereIsNone") {
  unsetenv("DISPLAY");
  const fs::path dir = fresh_dir("gallery-failing");
  write_file(dir / "a-invalid.toml", std::string(kHalfRing) + "[path]\n");  // [path] twice: invalid TOML
  write_file(dir / "b-half-ring.toml", kHalfRing);
  CHECK(app::gallery(dir.string(), (dir / "work").string()) == 1);
  CHECK(fs::exists(dir / "images" / "b-half-ring-anim.png"));  // the others still run
  CHECK(!fs::exists(dir / "images" / "a-invalid.png"));
  CHECK(app::gallery(fresh_dir("gallery-empty").string(), (dir / "work").string()) == 2);
}

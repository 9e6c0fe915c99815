// Options are validated in one place, their own validate(): a bad value gives the same named error
// from a scene file, from a direct call of the algorithm, and from the struct itself.
#include <catch2/catch.hpp>
#include <functional>
#include <limits>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.linalg;
import lagrain.testing;

using namespace lagrain;
using Catch::Contains;

namespace {

struct BadPath {
  std::string key, toml;                           // the key under [path] and its bad value
  std::function<void(scene::PathOptions&)> set;    // the same value set in code
  std::string problem;                             // what the error says of it
};

// The scene's message for a [path] or [render] table holding `line`.
std::string scene_error(const std::string& table, const std::string& line) {
  try {
    scene::parse_scene("[grains]\nnx = 3\n[" + table + "]\n" + line + "\n", "bad.toml");
  } catch (const scene::SceneError& e) {
    return e.what();
  }
  FAIL("the scene was accepted: " << line);
  return {};
}

}  // namespace

TEST_CASE("BadPathOptionsGiveTheSameNamedErrorFromTraceAsFromAScene") {
  const auto model = assembly::build_model(testing::stretch_block(3, 1, 0.1));
  const std::vector<BadPath> cases = {
      {"step", "-1", [](auto& o) { o.step = -1; }, "must be a number > 0, got -1"},
      {"lambda_end", "0", [](auto& o) { o.lambda_end = 0; }, "must be a non-zero number, got 0"},
      {"tolerance", "2", [](auto& o) { o.tolerance = 2; }, "must be a number in (0, 1), got 2"},
      {"max_steps", "0", [](auto& o) { o.max_steps = 0; }, "must be an integer >= 1, got 0"},
      {"max_iterations", "0", [](auto& o) { o.max_iterations = 0; }, "must be an integer >= 1, got 0"},
      {"target_iterations", "30", [](auto& o) { o.target_iterations = 30; }, "must be an integer in [1, 25], got 30"},
      {"min_step", "0", [](auto& o) { o.min_step = 0; }, "must be a number in (0, 1], got 0"},
      {"max_step", "0.5", [](auto& o) { o.max_step = 0.5; }, "must be a number >= 1, got 0.5"},
      {"relax_tolerance", "1", [](auto& o) { o.relax_tolerance = 1; }, "must be a number in (0, 1), got 1"},
      {"relax_max_iterations", "0", [](auto& o) { o.relax_max_iterations = 0; }, "must be an integer >= 1, got 0"},
  };
  for (const BadPath& bad : cases) {
    INFO("path." << bad.key << " = " << bad.toml);
    const std::string from_scene = scene_error("path", bad.key + " = " + bad.toml);
    CHECK_THAT(from_scene, Contains("bad.toml:4: key 'path." + bad.key + "': " + bad.problem));
    scene::PathOptions o;
    bad.set(o);
    for (const auto method : {scene::Method::riks, scene::Method::newton, scene::Method::relax}) {
      o.method = method;
      bool called = false;
      try {
        continuation::trace(model, o, [&](const continuation::Step&) { return called = true; });
        FAIL("trace accepted the options");
      } catch (const options::OptionError& e) {
        CHECK(e.key() == "path." + bad.key);
        CHECK(e.problem() == bad.problem);
        CHECK(std::string(e.what()) == "path." + bad.key + ": " + bad.problem);
      }
      CHECK_FALSE(called);  // refused before the first step
    }
  }
  // Not finite: refused by the struct (TOML itself has no spelling the scene would accept).
  scene::PathOptions o;
  o.step = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH(o.validate(), "path.step: must be a finite number, got nan");
  CHECK_NOTHROW(scene::PathOptions{}.validate());  // the defaults are valid
}

TEST_CASE("BadRenderAndSolverOptionsAreRefusedByTheirOwnValidate") {
  CHECK_THAT(scene_error("render", "width = 8"), Contains("bad.toml:4: key 'render.width': must be an integer in [16, 16384], got 8"));
  scene::RenderOptions r;
  r.width = 8;
  CHECK_THROWS_WITH(r.validate(), "render.width: must be an integer in [16, 16384], got 8");
  CHECK_NOTHROW(scene::RenderOptions{}.validate());

  linalg::SolverOptions s;
  s.zero_pivot = 0;
  CHECK_THROWS_WITH(s.validate(), "solver.zero_pivot: must be a number in (0, 1), got 0");
  CHECK_THROWS_AS(linalg::SparseSolver(s), options::OptionError);  // the solver goes through it too
  CHECK_NOTHROW(linalg::SolverOptions{}.validate());
}

// Mechanical nonsense refused before solving: loose grains, clusters free to move rigidly, solves
// larger than memory, lattices too large to allocate. Scenes built in code (packings in temp files).
#include <catch2/catch.hpp>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <optional>
#include <random>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.geometry;
import lagrain.assembly;
import lagrain.testing;

using namespace lagrain;
using scene::SelectKind;
using Catch::Contains;
namespace fs = std::filesystem;

namespace {

// A fresh folder under the system temp dir, removed with its content at scope exit.
using lagrain::testing::TempDir;

// A scene on the grains of a packing file, "x,y,radius" rows given as text.
scene::Scene packing(const TempDir& dir, const std::string& rows) {
  scene::Scene s;
  s.file = "in-code.toml";
  s.grains.lattice = scene::Lattice::file;
  s.grains.file = dir.write("packing.csv", "x,y,radius\n" + rows);
  s.grains.loose = scene::Loose::refuse;  // the refusals below (the default pins loose grains: test_zero_modes)
  s.render.frames = false;
  return s;
}

scene::Constraint on_ids(std::vector<long> ids, std::optional<double> ux, std::optional<double> uy,
                         std::optional<double> rotation) {
  return testing::constrain(SelectKind::ids, std::move(ids), ux, uy, rotation);
}

// The one-line message build_model refuses `s` with, or "accepted".
std::string refusal(const scene::Scene& s) {
  try {
    assembly::build_model(s);
  } catch (const scene::SceneError& e) {
    const std::string what = e.what();
    CHECK(what.find('\n') == std::string::npos);
    CHECK(what.rfind(s.file.string() + ": ", 0) == 0);
    return what;
  }
  return "accepted";
}

// Two 3 x 2 blocks of touching grains (radius 0.5), the second 10 to the right: ids 0-5 and 6-11.
std::string two_blocks() {
  std::string rows;
  for (double x0 : {0.0, 10.0})
    for (int j = 0; j < 2; ++j)
      for (int i = 0; i < 3; ++i) rows += std::to_string(x0 + i) + "," + std::to_string(1.0 * j) + ",0.5\n";
  return rows;
}

}  // namespace

TEST_CASE("FreeFloatingBlockCanTranslateAndTurn") {
  auto s = testing::lattice(4, 3);
  scene::Load pull;
  pull.select.kind = SelectKind::right;
  pull.fx = 1.0;
  s.loads.push_back(pull);
  CHECK(refusal(s) == "in-code.toml: the assembly (12 grains, all interacting) is not held against rigid motion: it "
                      "can translate along x, translate along y and turn (its constraints need x and y of some "
                      "grains, and a rotation or translations of two grains that stop the turn)");
}

TEST_CASE("BlockHeldOnlyInXCanTranslateAlongY") {
  auto s = testing::lattice(4, 3);
  s.constraints.push_back(testing::constrain(SelectKind::left, {}, 0.1, std::nullopt, std::nullopt));
  const std::string why = refusal(s);
  CHECK_THAT(why, Contains("can translate along y ("));  // x on grains of different y stops the turn
  CHECK_THAT(why, !Contains("along x") && !Contains("turn about"));
}

TEST_CASE("BlockPinnedAtOneGrainWithoutRotationCanTurn") {
  auto s = testing::lattice(4, 3);
  s.constraints.push_back(on_ids({5}, 0.1, 0.0, std::nullopt));  // grain 5 sits at (1, 1)
  const std::string why = refusal(s);
  CHECK_THAT(why, Contains("it can turn about (1, 1) ("));
  CHECK_THAT(why, !Contains("translate"));
}

TEST_CASE("XOnOneGrainAndYOnAnotherTurnsAboutTheirCrossing") {
  auto s = testing::lattice(4, 3);
  s.constraints.push_back(on_ids({4}, 0.1, std::nullopt, std::nullopt));  // (0, 1)
  s.constraints.push_back(on_ids({3}, std::nullopt, 0.0, std::nullopt));  // (3, 0)
  CHECK_THAT(refusal(s), Contains("it can turn about (3, 1) ("));
}

TEST_CASE("BlockHeldAtTwoGrainsIsHeld") {
  auto s = testing::lattice(4, 3);
  SECTION("x and y on one grain, y on another of different x") {
    s.constraints.push_back(on_ids({0}, 0.1, 0.0, std::nullopt));
    s.constraints.push_back(on_ids({3}, std::nullopt, 0.0, std::nullopt));
  }
  SECTION("x on two grains of different y, y on one") {
    s.constraints.push_back(on_ids({0}, 0.1, 0.0, std::nullopt));
    s.constraints.push_back(on_ids({8}, 0.1, std::nullopt, std::nullopt));
  }
  SECTION("x and y on one grain, its rotation too") { s.constraints.push_back(on_ids({6}, 0.1, 0.0, 0.0)); }
  SECTION("a row held in x and y, no rotation") {
    s.constraints.push_back(testing::constrain(SelectKind::bottom, {}, 0.1, 0.0, std::nullopt));
  }
  CHECK(refusal(s) == "accepted");
}

TEST_CASE("ChainClampedAtGrainZeroIsHeld") {
  auto s = testing::lattice(13, 1);
  s.constraints.push_back(on_ids({0}, 0.0, 0.0, 0.0));
  s.constraints.push_back(on_ids({12}, std::nullopt, std::nullopt, 1.0));
  CHECK(refusal(s) == "accepted");
}

TEST_CASE("LeverArmBelowTheToleranceDoesNotStopTheTurn") {
  const TempDir dir;
  // x on two grains whose y differ by 1e-12 of the chain's length: numerically one line.
  auto s = packing(dir, "0,0,0.5\n1,0,0.5\n2,0.000000000001,0.5\n");
  s.constraints.push_back(on_ids({0, 2}, 0.1, std::nullopt, std::nullopt));
  s.constraints.push_back(on_ids({0}, std::nullopt, 0.0, std::nullopt));
  CHECK_THAT(refusal(s), Contains("it can turn about (0, 0) ("));
  s.grains.file = dir.write("packing.csv", "x,y,radius\n0,0,0.5\n1,0,0.5\n2,0.001,0.5\n");
  CHECK(refusal(s) == "accepted");
}

TEST_CASE("IsolatedGrainIsLoose") {
  const TempDir dir;
  auto s = packing(dir, "0,0,0.5\n1,0,0.5\n2,0,0.5\n7,3,0.5\n");
  s.constraints.push_back(on_ids({0}, 0.0, 0.0, 0.0));
  s.constraints.push_back(on_ids({3}, 0.2, 0.0, std::nullopt));
  CHECK(refusal(s) == "in-code.toml: grain 3 has no interaction and its x, y, rotation are not all prescribed (free: "
                      "rotation): it is loose; give it a neighbour or prescribe ux, uy and rotation");
  s.constraints.push_back(on_ids({3}, std::nullopt, std::nullopt, 0.0));  // fully prescribed: not loose
  CHECK(refusal(s) == "accepted");
}

TEST_CASE("ManyLooseGrainsListFiveAndCount") {
  const TempDir dir;
  std::string rows = "0,0,0.5\n1,0,0.5\n";
  for (int k = 0; k < 8; ++k) rows += std::to_string(10 + 3 * k) + ",5,0.5\n";
  auto s = packing(dir, rows);
  s.constraints.push_back(on_ids({0}, 0.1, 0.0, 0.0));
  CHECK_THAT(refusal(s), Contains(": grains 2, 3, 4, 5, 6 and 3 more have no interaction and their x, y, rotation "
                                  "are not all prescribed (free: x, y, rotation): they are loose"));
}

TEST_CASE("TwoClustersOneFreeNamesTheFreeOne") {
  const TempDir dir;
  auto s = packing(dir, two_blocks());
  s.constraints.push_back(on_ids({0, 1, 2}, 0.0, 0.0, 0.0));  // the first block's bottom row
  s.constraints.push_back(on_ids({9}, 0.1, std::nullopt, std::nullopt));
  CHECK(refusal(s) == "in-code.toml: the cluster of 6 interacting grains 6, 7, 8, 9, 10 and 1 more is not held "
                      "against rigid motion: it can translate along y and turn (its constraints need x and y of "
                      "some grains, and a rotation or translations of two grains that stop the turn)");
  s.constraints.push_back(on_ids({6, 7}, std::nullopt, 0.0, std::nullopt));
  CHECK(refusal(s) == "accepted");
}

TEST_CASE("EveryFreeClusterIsCounted") {
  const TempDir dir;
  auto s = packing(dir, two_blocks());
  s.constraints.push_back(on_ids({0}, 0.1, std::nullopt, std::nullopt));
  CHECK_THAT(refusal(s), Contains(": the cluster of 6 interacting grains 0, 1, 2, 3, 4 and 1 more is not held against "
                                  "rigid motion: it can translate along y and turn; 1 more of the 2 clusters are "
                                  "not held either ("));
}

TEST_CASE("SolveLargerThanMemoryIsRefused") {
  // Counts of a square lattice of 2500 x 2500 grains, clamped at the bottom: about 35 GiB to solve.
  const double memory = static_cast<double>(sysconf(_SC_PHYS_PAGES)) * static_cast<double>(sysconf(_SC_PAGE_SIZE));
  if (memory > 40.0 * (1 << 30)) {
    WARN("this machine has more than 40 GiB: 35 GiB is no refusal here");
    return;
  }
  assembly::Model m;
  const int n = 2500 * 2500;
  m.grains.resize(n);
  m.free_dofs.resize(3 * n - 3 * 2500);
  CHECK_THROWS_WITH(assembly::check_support(m, "big.toml"),
                    Catch::Matches("big\\.toml: 6250000 grains \\(18742500 free unknowns\\) need about [0-9.]+ GiB "
                                   "to solve, more than 0\\.8 x the [0-9.]+ GiB of this machine: reduce "
                                   "grains\\.nx/grains\\.ny \\(or the packing file\\)"));
}

TEST_CASE("HugeLatticeRefusedBeforeAllocating") {
  CHECK_THROWS_WITH(scene::parse_scene("[grains]\nnx = 100000\nny = 100000\n", "s.toml"),
                    "s.toml:2: key 'grains.nx': grains.nx * grains.ny = 100000 * 100000 = 10000000000 grains, more "
                    "than the 50000000 a lattice may have");
  CHECK_THROWS_WITH(scene::parse_scene("[grains]\nny = 2147483647\n", "s.toml"),
                    Contains("key 'grains.ny': grains.nx * grains.ny = 10 * 2147483647 = 21474836470 grains"));
  CHECK_NOTHROW(scene::parse_scene("[grains]\nnx = 5000\nny = 10000\n", "s.toml"));  // exactly the limit
}

TEST_CASE("LooseDropRemovesTheLoosePiecesRenumbersTheRestAndKeepsTheirConstraints") {
  // A chain 0-1-2-4 (grain 4 at x = 3) and a lone grain 3: dropped, grain 4 becomes grain 3 and keeps
  // its prescribed x; with "pin" it stays, pinned; with "refuse" the scene is refused naming it.
  const TempDir dir;
  auto s = packing(dir, "0,0,0.5\n1,0,0.5\n2,0,0.5\n7,3,0.5\n3,0,0.5\n");
  s.constraints.push_back(on_ids({0}, 0.0, 0.0, 0.0));
  s.constraints.push_back(on_ids({4}, 0.1, 0.0, 0.0));
  CHECK_THAT(refusal(s), Contains("grain 3 has no interaction"));
  s.grains.loose = scene::Loose::drop;
  const auto m = assembly::build_model(s);
  REQUIRE(m.grains.size() == 4);
  CHECK(m.dropped == std::vector<int>{3});
  CHECK(m.grains[3].x == 3.0);
  CHECK(m.pairs.size() == 3);
  CHECK(m.pairs.back().i == 2);
  CHECK(m.pairs.back().j == 3);
  const auto x = std::find(m.prescribed_dofs.begin(), m.prescribed_dofs.end(), 3 * 3);
  REQUIRE(x != m.prescribed_dofs.end());
  CHECK(m.ubar[x - m.prescribed_dofs.begin()] == 0.1);
  CHECK(m.free() == 6);  // grains 1 and 2
  s.grains.loose = scene::Loose::pin;
  CHECK(assembly::build_model(s).grains.size() == 5);
}

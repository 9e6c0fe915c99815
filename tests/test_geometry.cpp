#include <catch2/catch.hpp>

#include <cmath>
#include <random>
#include <string>
#include <utility>
#include <vector>
import lagrain.scene;
import lagrain.geometry;

using namespace lagrain::geometry;
using lagrain::scene::SceneError;
using lagrain::scene::SelectKind;
using lagrain::scene::Selection;

namespace {

std::vector<Grain> lattice(lagrain::scene::Lattice kind, int nx, int ny) {
  lagrain::scene::GrainsOptions options;
  options.lattice = kind;
  options.nx = nx;
  options.ny = ny;
  return build_grains(options);
}

std::vector<std::pair<int, int>> as_pairs(const std::vector<Pair>& pairs) {
  std::vector<std::pair<int, int>> result;
  for (const Pair& p : pairs) result.emplace_back(p.i, p.j);
  return result;
}

// The O(n^2) oracle the cell grid must agree with.
std::vector<std::pair<int, int>> all_pairs(const std::vector<Grain>& g, double tolerance) {
  std::vector<std::pair<int, int>> result;
  for (int i = 0; i < static_cast<int>(g.size()); ++i)
    for (int j = i + 1; j < static_cast<int>(g.size()); ++j)
      if (std::hypot(g[j].x - g[i].x, g[j].y - g[i].y) <= (g[i].radius + g[j].radius) * (1 + tolerance))
        result.emplace_back(i, j);
  return result;
}

std::vector<Grain> random_packing(unsigned seed, int n, double side) {
  std::mt19937 random(seed);
  std::uniform_real_distribution<double> position(0, side), radius(0.2, 1.0);
  std::vector<Grain> grains;
  for (int k = 0; k < n; ++k) grains.push_back({position(random), position(random), radius(random)});
  return grains;
}

std::vector<int> select_kind(const std::vector<Grain>& grains, SelectKind kind) {
  Selection s;
  s.kind = kind;
  return select(grains, s, "s.toml");
}

}  // namespace

TEST_CASE("SquareLatticeSpacesGrainsByDiameter") {
  const auto g = lattice(lagrain::scene::Lattice::square, 3, 2);
  REQUIRE(g.size() == 6);
  CHECK((g[4].x == 1.0 && g[4].y == 1.0 && g[4].radius == 0.5));  // id 4 = row 1, column 1
  CHECK((g[2].x == 2.0 && g[2].y == 0.0));
}

TEST_CASE("HexagonalLatticeShiftsOddRows") {
  const auto g = lattice(lagrain::scene::Lattice::hexagonal, 4, 3);
  REQUIRE(g.size() == 12);
  CHECK(g[4].x == 0.5);
  CHECK(g[4].y == Approx(std::sqrt(3.0) * 0.5));
  CHECK(g[8].x == 0.0);
}

TEST_CASE("SquareThreeByTwoHasSevenPairs") {
  const auto pairs = as_pairs(find_pairs(lattice(lagrain::scene::Lattice::square, 3, 2), 1e-6));
  CHECK(pairs == std::vector<std::pair<int, int>>{{0, 1}, {0, 3}, {1, 2}, {1, 4}, {2, 5}, {3, 4}, {4, 5}});
}

TEST_CASE("HexagonalFourByThreeHasTwentyThreePairs") {
  // 3 rows x 3 in-row pairs + 2 row gaps x 7 (each of 4 shifted grains touches 2 below, the last only 1).
  const auto pairs = find_pairs(lattice(lagrain::scene::Lattice::hexagonal, 4, 3), 1e-6);
  CHECK(pairs.size() == 23);
}

TEST_CASE("CellGridPairsEqualBruteForce") {
  for (unsigned seed : {1u, 2u, 3u}) {
    for (double tolerance : {0.0, 0.1}) {
      INFO("seed " << seed << ", tolerance " << tolerance);
      const auto dense = random_packing(seed, 400, 20);
      CHECK(as_pairs(find_pairs(dense, tolerance)) == all_pairs(dense, tolerance));
      // A few far outliers make the grid sparse, which widens its cells.
      auto sparse = random_packing(seed, 200, 10);
      sparse.push_back({1e4, -1e4, 0.5});
      sparse.push_back({-3e3, 5e3, 0.7});
      CHECK(as_pairs(find_pairs(sparse, tolerance)) == all_pairs(sparse, tolerance));
    }
  }
}

TEST_CASE("PairsOnTwoThreadsAreTheOneThreadList") {
  // At kParallelPairs grains and up the ids are searched in two halves at once and joined: the
  // serial list, which CellGridPairsEqualBruteForce checks against every pair.
  auto g = random_packing(7, kParallelPairs + 2001, 450);
  for (double tolerance : {0.0, 0.05}) {
    const auto one = find_pairs(g, tolerance, 1), two = find_pairs(g, tolerance, 2);
    CHECK(one.size() > g.size());
    CHECK(as_pairs(two) == as_pairs(one));
  }
  // Coincident centres in the second half alone, then in both: the error the serial pass meets first.
  const int n = static_cast<int>(g.size());
  g[n - 1] = {g[n - 40].x, g[n - 40].y, 0.3};
  const std::string second = "grains " + std::to_string(n - 40) + " and " + std::to_string(n - 1) + " have coincident centres";
  CHECK_THROWS_WITH(find_pairs(g, 0, 1), Catch::StartsWith(second));
  CHECK_THROWS_WITH(find_pairs(g, 0, 2), Catch::StartsWith(second));
  g[5] = {g[3].x, g[3].y, 0.3};
  CHECK_THROWS_WITH(find_pairs(g, 0, 1), Catch::StartsWith("grains 3 and 5 have coincident centres"));
  CHECK_THROWS_WITH(find_pairs(g, 0, 2), Catch::StartsWith("grains 3 and 5 have coincident centres"));
}

TEST_CASE("CoincidentCentresThrow") {
  const std::vector<Grain> g{{0, 0, 1}, {5, 5, 1}, {0, 0, 0.5}};
  CHECK_THROWS_WITH(find_pairs(g, 0), "grains 0 and 2 have coincident centres (0, 0)");
}

TEST_CASE("EdgeSelectionsOnSquareLattice") {
  const auto g = lattice(lagrain::scene::Lattice::square, 4, 3);
  CHECK(select_kind(g, SelectKind::bottom) == std::vector<int>{0, 1, 2, 3});
  CHECK(select_kind(g, SelectKind::top) == std::vector<int>{8, 9, 10, 11});
  CHECK(select_kind(g, SelectKind::left) == std::vector<int>{0, 4, 8});
  CHECK(select_kind(g, SelectKind::right) == std::vector<int>{3, 7, 11});
  CHECK(select_kind(g, SelectKind::all).size() == 12);
}

TEST_CASE("EdgeUsesEachGrainsOwnRadius") {
  // Both grains sit 0.4 above the lowest centre: only the one whose half radius covers it is on the edge.
  const std::vector<Grain> g{{0, 0, 0.5}, {2, 0.4, 1.0}, {4, 0.4, 0.5}};
  CHECK(select_kind(g, SelectKind::bottom) == std::vector<int>{0, 1});
}

TEST_CASE("IdsSelectionSortedWithoutDuplicates") {
  Selection s;
  s.kind = SelectKind::ids;
  s.ids = {5, 2, 5};
  CHECK(select(lattice(lagrain::scene::Lattice::square, 4, 3), s, "s.toml") == std::vector<int>{2, 5});
}

TEST_CASE("BoxSelectionIncludesItsBounds") {
  Selection s;
  s.kind = SelectKind::box;
  s.box = {1.0, 1.0, 2.0, 1.5};
  CHECK(select(lattice(lagrain::scene::Lattice::square, 4, 3), s, "s.toml") == std::vector<int>{5, 6});
}

TEST_CASE("EmptySelectionNamesKindAndLine") {
  Selection s;
  s.kind = SelectKind::box;
  s.box = {10, 10, 11, 11};
  s.line = 7;
  CHECK_THROWS_WITH(select(lattice(lagrain::scene::Lattice::square, 4, 3), s, "s.toml"),
                    "s.toml:7: selection 'box' selects no grain");
}

TEST_CASE("MissingIdNamesGrainAndAssemblySize") {
  Selection s;
  s.kind = SelectKind::ids;
  s.ids = {3, 57};
  s.line = 9;
  CHECK_THROWS_WITH(select(lattice(lagrain::scene::Lattice::square, 10, 5), s, "s.toml"),
                    "s.toml:9: key 'ids': grain 57 does not exist (the assembly has 50 grains, ids 0..49)");
}

// lattice = "jammed": the packing the program makes, read back from model/grains.csv as a user would
// and measured here — count, the two radii in halves, overlaps, packing fraction, contacts per grain
// that is not a rattler, aspect — and the same bytes for a seed, other bytes for another.
#include <catch2/catch.hpp>
#include <algorithm>
#include <array>
#include <filesystem>
#include <cmath>
#include <numbers>
#include <string>
#include <vector>
import lagrain.io;
import lagrain.testing;

using namespace lagrain;

namespace {

struct Disc {
  double x, y, r;
};

std::string scene(int count, double aspect, int seed) {
  return "[grains]\nlattice = \"jammed\"\ncount = " + std::to_string(count) + "\nradius = 0.5\naspect = " +
         std::to_string(aspect) + "\nseed = " + std::to_string(seed) + "\n" + testing::clamped_bottom +
         "[[constraint]]\nselect = \"top\"\nux = 0.5\nuy = 0.0\nrotation = 0.0\n[path]\nmethod = \"newton\"\n"
         "step = 0.001\nlambda_end = 0.001\n[render]\nframes = false\n";
}

std::vector<Disc> grains_of(const std::filesystem::path& out) {
  const auto csv = io::read_csv(out / "model" / "grains.csv");
  std::vector<Disc> d;
  for (const auto& row : csv.rows) d.push_back({std::stod(row[1]), std::stod(row[2]), std::stod(row[3])});
  return d;
}

}  // namespace

TEST_CASE("AJammedPackingHasItsCountTwoRadiiInHalvesNoOverlapAndTheContactsOfJamming") {
  const testing::TempDir dir;
  const double aspect = 1.5;
  REQUIRE(testing::run_binary(dir, "run " + dir.write("a.toml", scene(400, aspect, 5)).string() + " --out a").status == 0);
  const auto g = grains_of(dir.path / "a");
  REQUIRE(g.size() == 400);
  int large = 0;
  for (std::size_t k = 0; k < g.size(); ++k) {
    CHECK(g[k].r == (k % 2 ? 0.5 * 1.4 : 0.5));
    large += g[k].r > 0.5;
  }
  CHECK(large == 200);
  // The walls are the packing's extent; the area inside them, the fraction covered, its aspect.
  double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY, covered = 0;
  for (const auto& d : g) {
    x0 = std::min(x0, d.x - d.r), x1 = std::max(x1, d.x + d.r), y0 = std::min(y0, d.y - d.r), y1 = std::max(y1, d.y + d.r);
    covered += std::numbers::pi * d.r * d.r;
  }
  const double fraction = covered / ((x1 - x0) * (y1 - y0));
  CHECK(fraction >= 0.80);
  CHECK(fraction <= 0.87);
  CHECK((x1 - x0) / (y1 - y0) == Approx(aspect).epsilon(0.1));
  // Overlaps (all pairs) and contacts: pairs within the bonding tolerance 1e-4, walls within it too.
  std::vector<std::array<int, 2>> touching;
  double worst = -INFINITY;
  for (std::size_t i = 0; i < g.size(); ++i)
    for (std::size_t j = i + 1; j < g.size(); ++j) {
      const double sum = g[i].r + g[j].r, d = std::hypot(g[j].x - g[i].x, g[j].y - g[i].y);
      worst = std::max(worst, (sum - d) / sum);
      if (d <= sum * (1 + 1e-4)) touching.push_back({static_cast<int>(i), static_cast<int>(j)});
    }
  CHECK(worst <= 1e-9);
  std::vector<int> walls(g.size(), 0);
  for (std::size_t k = 0; k < g.size(); ++k) {
    const double t = 2e-4 * g[k].r;
    walls[k] = (g[k].x - g[k].r - x0 <= t) + (x1 - g[k].x - g[k].r <= t) + (g[k].y - g[k].r - y0 <= t) +
               (y1 - g[k].y - g[k].r <= t);
  }
  // Rattlers: fewer than three contacts (walls count), removed until none is left.
  std::vector<char> rattler(g.size(), 0);
  for (bool removed = true; removed;) {
    removed = false;
    std::vector<int> z(walls);
    for (const auto& [i, j] : touching)
      if (!rattler[i] && !rattler[j]) ++z[i], ++z[j];
    for (std::size_t k = 0; k < g.size(); ++k)
      if (!rattler[k] && z[k] < 3) rattler[k] = 1, removed = true;
  }
  int contacts = 0, held = 0;
  for (const auto& [i, j] : touching) contacts += !rattler[i] && !rattler[j];
  for (char r : rattler) held += !r;
  const double rattlers = 1.0 - static_cast<double>(held) / g.size();
  INFO("fraction " << fraction << ", contacts per grain " << 2.0 * contacts / held << ", rattlers " << rattlers);
  CHECK(2.0 * contacts / held >= 3.5);
  CHECK(rattlers <= 0.15);
  CHECK(rattlers > 0);  // a jammed packing has some: the run above pinned them and solved its step
}

TEST_CASE("AJammedPackingIsTheSameBytesForItsSeedAndOthersForAnother") {
  const testing::TempDir dir;
  for (const auto& [name, seed] : {std::pair{"a", 7}, {"b", 7}, {"c", 8}})
    REQUIRE(testing::run_binary(dir, "run " + dir.write(std::string(name) + ".toml", scene(150, 1.0, seed)).string() +
                                         " --out " + name).status == 0);
  const auto a = testing::read(dir.path / "a" / "model" / "grains.csv");
  CHECK(a.size() > 1000);
  CHECK(a == testing::read(dir.path / "b" / "model" / "grains.csv"));
  CHECK(a != testing::read(dir.path / "c" / "model" / "grains.csv"));
}

// VTK output read back by VTK itself (python3-vtk9's XMLPolyDataReader, through tests/check_vtk.py):
// positions and radii equal the run's CSV files, one line per interaction, broken flags those of
// model/broken.csv, one line per contact of path.csv's `contacts` (overlaps recomputed from the
// states), both collections list every step of path.csv.
#include <algorithm>
#include <catch2/catch.hpp>

#include <sys/wait.h>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
import lagrain.scene;
import lagrain.testing;

namespace fs = std::filesystem;

namespace {

int shell(const std::string& command) {
  const int raw = std::system(command.c_str());
  return WIFEXITED(raw) ? WEXITSTATUS(raw) : 128;
}

std::string check_vtk(const fs::path& run, const fs::path& log) {
  const int status = shell("/usr/bin/python3 '" LAGRAIN_SOURCE_DIR "/tests/check_vtk.py' '" + run.string() + "' > '" +
                           log.string() + "' 2>&1");
  std::ifstream in(log);
  return std::to_string(status) + ": " + std::string(std::istreambuf_iterator<char>(in), {});
}

}  // namespace

TEST_CASE("VtkFilesOfTheShearBandReadBackThroughVtk", "[vtk]") {
  const lagrain::testing::TempDir dir;
  const fs::path run = dir.path / "run", log = dir.path / "log.txt";
  REQUIRE(shell("'" LAGRAIN_BINARY "' run '" LAGRAIN_SOURCE_DIR "/gallery/shear-band.toml' --out '" + run.string() +
                "' --vtk --no-frames > '" + log.string() + "' 2>&1") == 0);
  REQUIRE(fs::exists(run / "vtk" / "grains.pvd"));
  const std::string result = check_vtk(run, log);
  INFO(result);
  CHECK(result.rfind("0: ok: ", 0) == 0);
  CHECK(result.find(" broken") != std::string::npos);
  CHECK(result.find(" 0 broken") == std::string::npos);  // the band: the flags are exercised
  CHECK(result.find(" 0 contact cells") == std::string::npos);  // and contact cells

  // Stopped with Ctrl-C after 60 rows and resumed: the same VTK files, byte for byte.
  const fs::path stopped = dir.path / "stopped";
  const std::string run_args = "'" LAGRAIN_BINARY "' run '" LAGRAIN_SOURCE_DIR "/gallery/shear-band.toml' --out '" +
                               stopped.string() + "' --vtk --no-frames";
  const int interrupted = shell("(" + run_args + " & p=$!; while kill -0 $p 2>/dev/null && [ $(cat '" + stopped.string() +
                                "/path.csv' 2>/dev/null | wc -l) -lt 60 ]; do sleep 0.01; done; kill -INT $p; wait $p) "
                                "> /dev/null 2>&1");
  CHECK(interrupted == 1);  // stopped early, steps kept
  REQUIRE(shell(run_args + " --resume > /dev/null 2>&1") == 0);
  std::size_t files = 0;
  for (const auto& e : fs::directory_iterator(run / "vtk")) {
    INFO(e.path().filename());
    std::ifstream a(e.path(), std::ios::binary), b(stopped / "vtk" / e.path().filename(), std::ios::binary);
    CHECK(std::string(std::istreambuf_iterator<char>(a), {}) == std::string(std::istreambuf_iterator<char>(b), {}));
    ++files;
  }
  CHECK(files == std::size_t(std::distance(fs::directory_iterator(stopped / "vtk"), {})));

  // The check can fail: a broken.csv with one failure less no longer matches the files.
  const fs::path broken = run / "model" / "broken.csv";
  std::ifstream in(broken);
  std::string text{std::istreambuf_iterator<char>(in), {}}, without_last = text;
  without_last.erase(without_last.rfind('\n', without_last.size() - 2) + 1);
  std::ofstream(broken, std::ios::trunc) << without_last;
  const std::string tampered = check_vtk(run, log);
  INFO(tampered);
  CHECK(tampered.rfind("1: check_vtk: ", 0) == 0);
  CHECK(tampered.find("model/broken.csv says 0") != std::string::npos);

  // Nor does a path.csv whose last row counts one contact more than its contact cells.
  std::ofstream(broken, std::ios::trunc) << text;
  const fs::path path_csv = run / "path.csv";
  std::ifstream pin(path_csv);
  std::string rows{std::istreambuf_iterator<char>(pin), {}};
  const std::size_t last = rows.rfind('\n', rows.size() - 2) + 1, comma = rows.rfind(',', rows.rfind(',') - 1);
  const std::size_t before = rows.rfind(',', comma - 1) + 1;  // contacts: the last column but two
  REQUIRE(before > last);
  rows.replace(before, comma - before, std::to_string(std::stoi(rows.substr(before, comma - before)) + 1));
  std::ofstream(path_csv, std::ios::trunc) << rows;
  const std::string miscounted = check_vtk(run, log);
  INFO(miscounted);
  CHECK(miscounted.rfind("1: check_vtk: ", 0) == 0);
  CHECK(miscounted.find("contacts (path.csv)") != std::string::npos);
}

TEST_CASE("VtkContactCellsOfAFrictionalBandCarryForcesWithinCoulombsBoundThroughVtk", "[vtk]") {
  const lagrain::testing::TempDir dir;
  const fs::path scene = dir.write("band.toml", lagrain::testing::jammed_band + "[contact]\nfriction = 0.5\n");
  const fs::path run = dir.path / "run", log = dir.path / "log.txt";
  REQUIRE(shell("'" LAGRAIN_BINARY "' run '" + scene.string() + "' --out '" + run.string() + "' --vtk --no-frames > '" +
                log.string() + "' 2>&1") == 0);
  const std::string result = check_vtk(run, log);
  INFO(result);
  CHECK(result.rfind("0: ok: ", 0) == 0);
  // Against a smaller coefficient, forces that are within 0.5 f_n are past the bound: found.
  std::ofstream(run / "scene.toml", std::ios::trunc) << lagrain::testing::jammed_band << "[contact]\nfriction = 0.1\n";
  const std::string tampered = check_vtk(run, log);
  INFO(tampered);
  CHECK(tampered.rfind("1: check_vtk: ", 0) == 0);
}

TEST_CASE("OutputVtkKeyTurnsVtkOnAndIsValidated", "[vtk]") {
  const lagrain::testing::TempDir dir;
  const std::string base = "[grains]\nnx = 3\n[[constraint]]\nselect = \"left\"\nux = 0.0\nuy = 0.0\nrotation = 0.0\n"
                           "[[constraint]]\nselect = \"right\"\nux = 0.1\n";
  CHECK(lagrain::scene::parse_scene(base, "a.toml").output.vtk == false);
  CHECK(lagrain::scene::parse_scene(base + "[output]\nvtk = true\n", "a.toml").output.vtk == true);
  CHECK_THROWS_WITH(lagrain::scene::parse_scene(base + "[output]\nvtk = 1\n", "a.toml"), Catch::Contains("vtk"));
  CHECK_THROWS_WITH(lagrain::scene::parse_scene(base + "[output]\nvkt = true\n", "a.toml"), Catch::Contains("vkt"));
  const fs::path scene = dir.write("s.toml", base + "[output]\nvtk = true\n[path]\nstep = 0.5\n[render]\nframes = false\n");
  REQUIRE(shell("'" LAGRAIN_BINARY "' run '" + scene.string() + "' --out '" + (dir.path / "run").string() +
                "' > /dev/null 2>&1") == 0);
  const std::string result = check_vtk(dir.path / "run", dir.path / "log.txt");
  INFO(result);
  CHECK(result.rfind("0: ok: ", 0) == 0);
}

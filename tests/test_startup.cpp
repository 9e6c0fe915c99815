// tools/lagrain's fast path, on a copy of the wrapper in a fake tree whose tools/setup only records
// that it ran: the program runs without setup while the stamp is newer than everything, and setup
// runs first when a source, a new file, CMakeLists.txt or tools/ is newer, or when there is no stamp
// or no program (a fresh clone).
#include <catch2/catch.hpp>
#include <sys/wait.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
import lagrain.testing;

namespace fs = std::filesystem;

namespace {

struct Tree {
  lagrain::testing::TempDir dir;
  fs::path root = dir.path / "clone";
  Tree() {
    fs::create_directories(root / "tools");
    fs::copy_file(fs::path(LAGRAIN_SOURCE_DIR) / "tools" / "lagrain", root / "tools" / "lagrain");
    script("tools/setup", "touch \"$(dirname \"$0\")/../setup-ran\"; mkdir -p \"$(dirname \"$0\")/../build\"\n"
                          "printf '#!/bin/sh\\necho program \"$@\"\\n' > \"$(dirname \"$0\")/../build/lagrain\"\n"
                          "chmod +x \"$(dirname \"$0\")/../build/lagrain\"; touch \"$(dirname \"$0\")/../build/.setup-stamp\"\n");
    dir.write("clone/CMakeLists.txt", "");
    dir.write("clone/modules/a/a.cppm", "");
    dir.write("clone/tests/t.cpp", "");
  }
  void script(const std::string& name, const std::string& body) const {
    dir.write("clone/" + name, "#!/bin/sh\n" + body);
    fs::permissions(root / name, fs::perms::owner_all);
  }
  // Every file of the tree (not the stamp) `seconds` old, the stamp now.
  void age(int seconds) const {
    const auto past = fs::file_time_type::clock::now() - std::chrono::seconds(seconds);
    for (const auto& e : fs::recursive_directory_iterator(root)) fs::last_write_time(e.path(), past);
    fs::last_write_time(root, past);
    fs::last_write_time(root / "build" / ".setup-stamp", fs::file_time_type::clock::now());
  }
  // Runs tools/lagrain --help; true if setup ran.
  bool run_setup() const {
    fs::remove(root / "setup-ran");
    const std::string cmd = "'" + (root / "tools" / "lagrain").string() + "' --help > '" + (root / "out.txt").string() + "'";
    const int raw = std::system(cmd.c_str());
    REQUIRE(WIFEXITED(raw));
    REQUIRE(WEXITSTATUS(raw) == 0);
    std::ifstream out(root / "out.txt");
    std::string line;
    std::getline(out, line);
    CHECK(line == "program --help");
    return fs::exists(root / "setup-ran");
  }
};

}  // namespace

TEST_CASE("Start-up: tools/lagrain skips setup only while nothing is newer than its stamp", "[startup]") {
  Tree t;
  CHECK(t.run_setup());  // a fresh clone: no program, no stamp
  t.age(100);
  CHECK_FALSE(t.run_setup());
  CHECK_FALSE(t.run_setup());

  const auto now = fs::file_time_type::clock::now();
  SECTION("a source edited") { fs::last_write_time(t.root / "modules" / "a" / "a.cppm", now + std::chrono::seconds(1)); }
  SECTION("a file added") { t.dir.write("clone/modules/b.cppm", ""), fs::last_write_time(t.root / "modules", now + std::chrono::seconds(1)); }
  SECTION("CMakeLists.txt") { fs::last_write_time(t.root / "CMakeLists.txt", now + std::chrono::seconds(1)); }
  SECTION("tools/setup") { fs::last_write_time(t.root / "tools" / "setup", now + std::chrono::seconds(1)); }
  SECTION("a test") { fs::last_write_time(t.root / "tests" / "t.cpp", now + std::chrono::seconds(1)); }
  SECTION("no stamp") { fs::remove(t.root / "build" / ".setup-stamp"); }
  SECTION("no program") { fs::remove(t.root / "build" / "lagrain"); }
  CHECK(t.run_setup());
  t.age(100);
  CHECK_FALSE(t.run_setup());
}

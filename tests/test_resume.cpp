// A run killed at any moment leaves whole files, and --resume writes what the uninterrupted run
// writes, byte for byte.
#include <catch2/catch.hpp>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>
#include <fcntl.h>
#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>
import lagrain.app;
import lagrain.io;
import lagrain.testing;

using namespace lagrain;

namespace fs = std::filesystem;
extern char** environ;

namespace {

using testing::read;

int lines(const fs::path& f) {
  std::ifstream in(f);
  int n = 0;
  for (std::string l; std::getline(in, l);) ++n;
  return n;
}

pid_t spawn(const std::vector<std::string>& args) {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", O_WRONLY, 0);
  pid_t pid = -1;
  REQUIRE(posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ) == 0);
  posix_spawn_file_actions_destroy(&actions);
  return pid;
}

// Starts a run, waits until path.csv has `rows` rows, sends `sig`; returns the exit status.
int interrupt_run(const fs::path& scene, const fs::path& out, int rows, int sig) {
  const pid_t pid = spawn({LAGRAIN_BINARY, "run", scene.string(), "--out", out.string()});
  const auto start = std::chrono::steady_clock::now();
  int status = 0;
  for (;;) {
    if (waitpid(pid, &status, WNOHANG) == pid) FAIL("the run ended before it could be interrupted");
    if (lines(out / "path.csv") > rows) break;
    REQUIRE(std::chrono::steady_clock::now() - start < std::chrono::seconds(120));
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  kill(pid, sig);
  waitpid(pid, &status, 0);
  return status;
}

// Every file the run left under its own name is whole: every state has a row per grain, path.csv
// rows have all their columns. A kill between a write and its rename may leave FILE.tmp beside
// the whole FILE; the resumed run removes it (require_no_temporaries).
void require_whole(const fs::path& out) {
  const int grains = lines(out / "model" / "grains.csv") - 1;
  for (const auto& e : fs::directory_iterator(out / "states"))
    if (e.path().extension() != ".tmp") REQUIRE(lines(e.path()) == grains + 1);  // a .tmp may be cut anywhere
  REQUIRE(io::read_csv(out / "path.csv").header.size() == 14);  // the reader refuses a row of other length
}

void require_no_temporaries(const fs::path& out) {
  for (const auto& e : fs::recursive_directory_iterator(out))
    if (e.is_regular_file()) REQUIRE(e.path().extension() != ".tmp");
}

void require_same_run(const fs::path& a, const fs::path& b) {
  REQUIRE(read(a / "path.csv") == read(b / "path.csv"));
  REQUIRE(read(a / "model" / "broken.csv") == read(b / "model" / "broken.csv"));
  std::size_t states = 0;
  for (const auto& e : fs::directory_iterator(a / "states")) {
    INFO(e.path().filename());
    REQUIRE(read(e.path()) == read(b / "states" / e.path().filename()));
    ++states;
  }
  REQUIRE(states == static_cast<std::size_t>(std::distance(fs::directory_iterator(b / "states"), {})));
}

}  // namespace

TEST_CASE("AKilledRunResumedWritesWhatTheUninterruptedRunWrites") {
  const fs::path dir = testing::scratch("resume");
  fs::remove_all(dir);
  fs::create_directories(dir);
  const fs::path scene = dir / "scene.toml";
  std::ofstream(scene) << testing::jammed_band;  // long enough to catch mid-path, with failures
  REQUIRE(app::run(scene.string(), (dir / "whole").string(), {.quiet = true}) == 0);
  const int total = lines(dir / "whole" / "path.csv") - 1;
  REQUIRE(total > 100);
  REQUIRE(lines(dir / "whole" / "model" / "broken.csv") > 2);  // failures happen along the way

  for (int at : {total / 5, total / 2}) {
    const fs::path out = dir / ("killed-" + std::to_string(at));
    const int status = interrupt_run(scene, out, at, SIGKILL);
    REQUIRE(WIFSIGNALED(status));
    require_whole(out);
    REQUIRE(app::run(scene.string(), out.string(), {.quiet = true, .resume = true}) == 0);
    require_same_run(dir / "whole", out);
    require_no_temporaries(out);
  }
}

TEST_CASE("CtrlCStopsAfterTheCurrentStepAndTheRunCanBeResumed") {
  const fs::path dir = testing::scratch("resume-int");
  fs::remove_all(dir);
  fs::create_directories(dir);
  const fs::path scene = dir / "scene.toml";
  std::ofstream(scene) << testing::jammed_band;
  REQUIRE(app::run(scene.string(), (dir / "whole").string(), {.quiet = true}) == 0);
  const int status = interrupt_run(scene, dir / "stopped", 40, SIGINT);
  REQUIRE(WIFEXITED(status));
  REQUIRE(WEXITSTATUS(status) == 1);  // stopped early, said why, kept everything
  require_whole(dir / "stopped");
  REQUIRE(fs::exists(dir / "stopped" / "summary.txt"));
  REQUIRE(read(dir / "stopped" / "summary.txt").find("stopped") != std::string::npos);
  REQUIRE(app::run(scene.string(), (dir / "stopped").string(), {.quiet = true, .resume = true}) == 0);
  require_same_run(dir / "whole", dir / "stopped");
  require_no_temporaries(dir / "stopped");
}

TEST_CASE("ResumeRefusesAFolderOfAnotherScene") {
  const fs::path dir = testing::scratch("resume-other");
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::ofstream(dir / "a.toml") << "[grains]\nnx = 4\n[[constraint]]\nselect = 'left'\nux = 0\nuy = 0\nrotation = 0\n"
                                   "[[constraint]]\nselect = 'right'\nux = 0.1\n[render]\nframes = false\n";
  std::ofstream(dir / "b.toml") << "[grains]\nnx = 5\n[[constraint]]\nselect = 'left'\nux = 0\nuy = 0\nrotation = 0\n"
                                   "[[constraint]]\nselect = 'right'\nux = 0.1\n[render]\nframes = false\n";
  REQUIRE(app::run((dir / "a.toml").string(), (dir / "out").string(), {.quiet = true}) == 0);
  const std::string before = read(dir / "out" / "path.csv");
  REQUIRE(app::run((dir / "b.toml").string(), (dir / "out").string(), {.quiet = true, .resume = true}) == 2);
  REQUIRE(read(dir / "out" / "path.csv") == before);
  REQUIRE(app::run((dir / "a.toml").string(), (dir / "nothing").string(), {.quiet = true, .resume = true}) == 2);
}

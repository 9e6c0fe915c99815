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
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>
#include <fmt/format.h>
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

// Starts the program with `args`; its standard error goes to `err` (default: nowhere).
pid_t spawn(const std::vector<std::string>& args, const std::string& err = "/dev/null") {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&actions, 2, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  pid_t pid = -1;
  REQUIRE(posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ) == 0);
  posix_spawn_file_actions_destroy(&actions);
  return pid;
}

// Starts a run, waits until path.csv has `rows` rows, does `act` to it (its pid); returns the exit status.
template <class Act>
int act_on_run(const fs::path& scene, const fs::path& out, int rows, const Act& act, const std::string& err = "/dev/null") {
  const pid_t pid = spawn({LAGRAIN_BINARY, "run", scene.string(), "--out", out.string()}, err);
  const auto start = std::chrono::steady_clock::now();
  int status = 0;
  for (;;) {
    if (waitpid(pid, &status, WNOHANG) == pid) FAIL("the run ended before it could be interrupted");
    if (lines(out / "path.csv") > rows) break;
    REQUIRE(std::chrono::steady_clock::now() - start < std::chrono::seconds(120));
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  act(pid);
  waitpid(pid, &status, 0);
  return status;
}

// Starts a run, waits until path.csv has `rows` rows, sends `sig`; returns the exit status.
int interrupt_run(const fs::path& scene, const fs::path& out, int rows, int sig) {
  return act_on_run(scene, out, rows, [sig](pid_t pid) { kill(pid, sig); });
}

// Every file the run left under its own name is whole: every state has a row per grain, path.csv
// rows have all their columns. A kill between a write and its rename may leave FILE.tmp beside
// the whole FILE; the resumed run removes it (require_no_temporaries).
// Returns how many states there are (in `states`, a folder of out).
int require_whole(const fs::path& out, const std::string& states = "states") {
  const int grains = lines(out / "model" / "grains.csv") - 1;
  int whole = 0;
  for (const auto& e : fs::directory_iterator(out / states)) {
    const std::string name = e.path().filename().string();
    if (e.path().extension() == ".tmp") continue;  // a .tmp may be cut anywhere
    if (name.rfind("step-", 0) == 0) {
      REQUIRE(lines(e.path()) == grains + 1);
      ++whole;
    } else {  // contacts-NNNNN.csv, pinned-NNNNN.csv: whole rows (the reader counts each row's cells)
      REQUIRE(io::read_csv(e.path()).header.size() >= 3);
    }
  }
  REQUIRE(io::read_csv(out / "path.csv").header.size() == 15);  // the reader refuses a row of other length
  return whole;
}

void require_no_temporaries(const fs::path& out) {
  for (const auto& e : fs::recursive_directory_iterator(out))
    if (e.is_regular_file()) REQUIRE(e.path().extension() != ".tmp");
}

void require_same_run(const fs::path& a, const fs::path& b) {
  REQUIRE(read(a / "path.csv") == read(b / "path.csv"));
  REQUIRE(read(a / "model" / "broken.csv") == read(b / "model" / "broken.csv"));
  REQUIRE(read(a / "descents.csv") == read(b / "descents.csv"));
  std::size_t states = 0;
  for (const auto& e : fs::directory_iterator(a / "states")) {
    INFO(e.path().filename());
    REQUIRE(read(e.path()) == read(b / "states" / e.path().filename()));
    ++states;
  }
  REQUIRE(states == static_cast<std::size_t>(std::distance(fs::directory_iterator(b / "states"), {})));
}

// A scratch folder `name` with scene.toml (the jammed band: long enough to catch mid-path, with
// failures) and its uninterrupted run in whole/.
fs::path jammed_band_run(const std::string& name, const std::string& extra = "") {
  const fs::path dir = testing::scratch(name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::ofstream(dir / "scene.toml") << testing::jammed_band + extra;
  REQUIRE(app::run((dir / "scene.toml").string(), (dir / "whole").string(), {.quiet = true}) == 0);
  return dir;
}

}  // namespace

TEST_CASE("AKilledRunResumedWritesWhatTheUninterruptedRunWrites") {
  const fs::path dir = jammed_band_run("resume"), scene = dir / "scene.toml";
  const int total = lines(dir / "whole" / "path.csv") - 1;
  REQUIRE(total > 100);
  REQUIRE(lines(dir / "whole" / "model" / "broken.csv") > 2);  // failures happen along the way

  for (int at : {total / 5, total / 2}) {
    const fs::path out = dir / ("killed-" + std::to_string(at));
    const int status = interrupt_run(scene, out, at, SIGKILL);
    REQUIRE(WIFSIGNALED(status));
    require_whole(out);
    // At once: the kernel dropped the killed run's lock on the folder with the process.
    REQUIRE(app::run(scene.string(), out.string(), {.quiet = true, .resume = true}) == 0);
    require_same_run(dir / "whole", out);
    require_no_temporaries(out);
  }
}

TEST_CASE("AKilledFrictionalRunResumedWritesWhatTheUninterruptedRunWrites") {
  // Friction's history (each contact's tangential force and where it was reached) is path state.
  const fs::path dir = jammed_band_run("resume-mu", "[contact]\nfriction = 0.5\n"), scene = dir / "scene.toml";
  const int total = lines(dir / "whole" / "path.csv") - 1;
  REQUIRE(total > 100);
  const fs::path out = dir / "killed";
  REQUIRE(WIFSIGNALED(interrupt_run(scene, out, total / 2, SIGKILL)));
  require_whole(out);
  REQUIRE(app::run(scene.string(), out.string(), {.quiet = true, .resume = true}) == 0);
  require_same_run(dir / "whole", out);
}

TEST_CASE("AKilledFrictionalJammedPackingResumedThroughItsDescentsWritesWhatTheUninterruptedRunWrites") {
  // gallery/shear-jammed-friction.toml to lambda = 0.2: failures and steps by descent, whose every
  // kept step is an increment of the friction law, before and after the kill.
  std::string text = read(LAGRAIN_SOURCE_DIR "/gallery/shear-jammed-friction.toml");
  const std::size_t path = text.find("[path]\n");
  REQUIRE(path != std::string::npos);
  text.insert(path + 7, "lambda_end = 0.2\n");
  const fs::path dir = testing::scratch("resume-jammed-mu"), scene = dir / "scene.toml";
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::ofstream(scene) << text;
  REQUIRE(app::run(scene.string(), (dir / "whole").string(), {.quiet = true}) == 0);
  const int total = lines(dir / "whole" / "path.csv") - 1;
  REQUIRE(lines(dir / "whole" / "descents.csv") > 4);
  const fs::path out = dir / "killed";
  REQUIRE(WIFSIGNALED(interrupt_run(scene, out, total / 2, SIGKILL)));
  require_whole(out);
  REQUIRE(lines(out / "descents.csv") > 1);  // some descents before the kill, more after it
  REQUIRE(app::run(scene.string(), out.string(), {.quiet = true, .resume = true}) == 0);
  require_same_run(dir / "whole", out);
}

TEST_CASE("CtrlCOrSigtermStopsAfterTheCurrentStepAndTheRunCanBeResumed") {
  const fs::path dir = jammed_band_run("resume-int"), scene = dir / "scene.toml";
  for (const int sig : {SIGINT, SIGTERM}) {
    INFO("signal " << sig);
    const fs::path out = dir / (sig == SIGINT ? "stopped-int" : "stopped-term");
    const int status = interrupt_run(scene, out, 40, sig);
    REQUIRE(WIFEXITED(status));
    REQUIRE(WEXITSTATUS(status) == 1);  // stopped early, said why, kept everything
    require_whole(out);
    REQUIRE(read(out / "summary.txt").find("stopped at lambda = ") != std::string::npos);
    REQUIRE(fs::exists(out / "path.png"));  // the charts are drawn as after a whole run
    REQUIRE(app::run(scene.string(), out.string(), {.quiet = true, .resume = true}) == 0);
    require_same_run(dir / "whole", out);
    require_no_temporaries(out);
  }
}

TEST_CASE("ASecondRunOrResumeIntoAFolderInUseIsRefusedAndTheFirstCompletesWhole") {
  const fs::path dir = jammed_band_run("resume-busy"), scene = dir / "scene.toml";
  const fs::path out = dir / "first", err = dir / "second.txt";
  const int status = act_on_run(scene, out, 20, [&](pid_t first) {
    // Held still, the first run is certainly alive and holding its folder while the others try.
    REQUIRE(kill(first, SIGSTOP) == 0);
    int stopped = 0;
    REQUIRE(waitpid(first, &stopped, WUNTRACED) == first);  // stopped, every thread: its files stay as they are
    REQUIRE(WIFSTOPPED(stopped));
    const auto before = testing::snapshot(out);
    for (const bool resume : {false, true}) {
      INFO("resume " << resume);
      std::vector<std::string> args{LAGRAIN_BINARY, "run", scene.string(), "--out", out.string()};
      if (resume) args.push_back("--resume");
      int second = 0;
      waitpid(spawn(args, err.string()), &second, 0);
      REQUIRE(WIFEXITED(second));
      CHECK(WEXITSTATUS(second) == 2);
      const std::string message = read(err);
      INFO(message);
      CHECK(std::count(message.begin(), message.end(), '\n') == 1);
      CHECK(message.find(out.string() + " is in use by process " + std::to_string(first)) != std::string::npos);
      CHECK(testing::snapshot(out) == before);  // nothing of the first run's touched
    }
    REQUIRE(kill(first, SIGCONT) == 0);
  });
  REQUIRE(WIFEXITED(status));
  REQUIRE(WEXITSTATUS(status) == 0);
  require_same_run(dir / "whole", out);  // every row and state whole, as if alone
}

TEST_CASE("EveryCommandRefusesAFolderAnotherHoldsWithExit2AndTouchesNothing") {
  const testing::TempDir dir;
  const auto scene = dir.write("s.toml", "[grains]\nnx = 4\n[[constraint]]\nselect = 'left'\nux = 0\nuy = 0\nrotation = 0\n"
                                         "[[constraint]]\nselect = 'right'\nux = 0.1\n[render]\nframes = false\n");
  const auto target = dir.write("t.csv", "lambda,reaction\n0.5,1\n1,2\n");
  const fs::path out = dir.path / "out";
  REQUIRE(app::run(scene.string(), out.string(), {.quiet = true}) == 0);
  const io::FolderLock held(out);  // another open lock, as another process's would be
  const auto before = testing::snapshot(out);
  CHECK(app::run(scene.string(), out.string(), {.quiet = true}) == 2);
  CHECK(app::run(scene.string(), out.string(), {.quiet = true, .resume = true}) == 2);
  CHECK(app::diagram(scene.string(), out.string(), {.frames = false, .quiet = true}) == 2);
  CHECK(app::sweep({.template_file = scene.string(), .sets = {"interactions.a=1,2"}, .out_dir = out.string(),
                    .program = LAGRAIN_BINARY, .quiet = true}) == 2);
  CHECK(app::fit({.scene_file = scene.string(), .target_file = target.string(), .out_dir = out.string(), .quiet = true}) == 2);
  CHECK(testing::snapshot(out) == before);
  REQUIRE_THROWS_AS(io::FolderLock(out), io::FolderBusy);
}

TEST_CASE("AWriteThatFailsMidRunStopsWithItsErrorKeepsWhatWasWrittenAndTheMendedFolderResumes") {
  // The run folder's files are written on a thread of their own: a write that fails there must
  // still stop the run with one line naming the file and a non-zero exit, leave every file written
  // before it whole, and let --resume finish the run as if nothing had happened once the folder is
  // mended. The failure: states/ becomes a plain file while the run goes on (root may write
  // anywhere, so permissions would not do).
  const fs::path dir = jammed_band_run("resume-write"), scene = dir / "scene.toml";
  const fs::path out = dir / "failed", err = dir / "stderr.txt";
  const int status = act_on_run(scene, out, 40, [&](pid_t) {
    fs::rename(out / "states", out / "states-kept");
    std::ofstream(out / "states") << "not a folder\n";
  }, err.string());
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 1);
  const std::string message = read(err);
  INFO(message);
  CHECK(std::count(message.begin(), message.end(), '\n') == 1);
  CHECK(message.rfind("lagrain: ", 0) == 0);
  CHECK(message.find((out / "states").string()) != std::string::npos);
  // What was written before the failure is whole: every state kept, and path.csv; and nothing
  // after the failed file: every row of path.csv has its state.
  CHECK(require_whole(out, "states-kept") >= 40);
  for (const auto& row : io::read_csv(out / "path.csv").rows) {
    INFO("step " << row[0]);
    CHECK(fs::exists(out / "states-kept" / fmt::format("step-{:05d}.csv", std::stoi(row[0]))));
  }
  // Mended, the folder resumes to the uninterrupted run's files.
  fs::remove(out / "states");
  fs::rename(out / "states-kept", out / "states");
  REQUIRE(app::run(scene.string(), out.string(), {.quiet = true, .resume = true}) == 0);
  require_same_run(dir / "whole", out);
  require_no_temporaries(out);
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

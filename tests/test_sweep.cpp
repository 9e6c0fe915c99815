// `lagrain sweep` through the real binary: the cartesian product of --set values, one ordinary run
// folder each (its path the one an in-process trace of the same scene gives, bit for bit), sweep.csv
// against the folders, --resume running only what is missing, the chart, and bad keys or values
// refused with one line and exit 2 before anything is written.
#include <catch2/catch.hpp>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.render;
import lagrain.testing;

using namespace lagrain;
namespace fs = std::filesystem;

namespace {

const std::string sheared = R"(title = "sweep template"
[grains]
nx = 6
ny = 3
[interactions]
c = 0.5
[interactions.scatter]
fields = ["a", "c"]
amplitude = 0.3
seed = 1
[[constraint]]
select = "bottom"
ux = 0.0
uy = 0.0
rotation = 0.0
[[constraint]]
select = "top"
ux = 1.0
uy = 0.0
rotation = 0.0
[path]
step = 0.2
[render]
frames = false
)";

std::vector<std::vector<std::string>> read_csv(const fs::path& file) {
  std::ifstream in(file);
  std::vector<std::vector<std::string>> rows;
  for (std::string line; std::getline(in, line);) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) cells.push_back(c);
    if (!line.empty() && line.back() == ',') cells.emplace_back();
    rows.push_back(cells);
  }
  return rows;
}

std::string read(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

struct Result {
  int status = -1;
  std::string err;
};

Result run_lagrain(const fs::path& dir, const std::string& args) {
  const std::string cmd = "cd '" + dir.string() + "' && '" LAGRAIN_BINARY "' " + args + " >out.txt 2>err.txt </dev/null";
  const int raw = std::system(cmd.c_str());
  return {WIFEXITED(raw) ? WEXITSTATUS(raw) : -1, read(dir / "err.txt")};
}

std::size_t column(const std::vector<std::string>& header, const std::string& name) {
  const auto it = std::find(header.begin(), header.end(), name);
  REQUIRE(it != header.end());
  return it - header.begin();
}

}  // namespace

TEST_CASE("Sweep: product of values, one run folder each, sweep.csv, chart and resume", "[sweep]") {
  testing::TempDir dir;
  dir.write("t.toml", sheared);
  const std::string args = "sweep t.toml --set interactions.c=0.25,0.75 --set interactions.scatter.seed=1..3 --out s "
                           "--jobs 2 --chart peak_reaction:interactions.scatter.seed";
  REQUIRE(run_lagrain(dir.path, args).status == 0);
  const auto rows = read_csv(dir.path / "s" / "sweep.csv");
  REQUIRE(rows.size() == 7);
  const auto& h = rows[0];
  REQUIRE(h == std::vector<std::string>{"run", "interactions.c", "interactions.scatter.seed", "reached_end", "final_lambda",
                                        "peak_reaction", "peak_lambda", "first_failure_lambda", "failures", "band_angle",
                                        "band_width", "critical_points", "seconds"});
  std::map<std::string, int> seen;
  for (std::size_t r = 1; r < rows.size(); ++r) {
    const auto& row = rows[r];
    REQUIRE(row.size() == h.size());
    const double c = std::stod(row[1]);
    const int seed = std::stoi(row[2]);
    ++seen[row[1] + "/" + row[2]];
    CHECK(row[0] == "c-" + row[1] + "_seed-" + row[2]);
    // The run folder is an ordinary run of the template with these values: the same path as an
    // in-process trace of that scene, bit for bit (results do not depend on threads).
    auto sc = scene::load_scene(dir.path / "t.toml");
    sc.interactions.c = c;
    sc.interactions.scatter.seed = seed;
    const auto ref = testing::trace_all(assembly::build_model(sc), sc.path);
    const auto path = read_csv(dir.path / "s" / row[0] / "path.csv");
    REQUIRE(path.size() == ref.steps.size() + 1);
    double peak = 0, peak_lambda = 0;
    for (std::size_t k = 0; k < ref.steps.size(); ++k) {
      CHECK(std::stod(path[k + 1][6]) == ref.steps[k].reaction);
      if (std::abs(ref.steps[k].reaction) > std::abs(peak)) peak = ref.steps[k].reaction, peak_lambda = ref.steps[k].lambda;
    }
    CHECK(fs::exists(dir.path / "s" / row[0] / "summary.txt"));
    CHECK(row[column(h, "reached_end")] == "1");
    CHECK(std::stod(row[column(h, "final_lambda")]) == 1.0);
    CHECK(std::stod(row[column(h, "peak_reaction")]) == peak);
    CHECK(std::stod(row[column(h, "peak_lambda")]) == peak_lambda);
    CHECK(row[column(h, "failures")] == "0");
    CHECK(row[column(h, "first_failure_lambda")].empty());
    CHECK(std::stod(row[column(h, "seconds")]) > 0);
  }
  CHECK(seen.size() == 6);
  const auto chart = render::read_png(dir.path / "s" / "sweep.png");
  CHECK(chart.width == 1280);

  // A killed sweep: two rows missing, one run's folder gone, the other's left as a killed run
  // leaves it (its checkpoint.bin). --resume runs the first again and takes the second up from its
  // checkpoint (the same bytes as a whole run); the others are not touched.
  std::string csv = read(dir.path / "s" / "sweep.csv");
  for (const int r : {4, 2}) {
    const auto line_start = csv.find("\n" + rows[r][0] + ",");
    csv.erase(line_start, csv.find('\n', line_start + 1) - line_start);
  }
  std::ofstream(dir.path / "s" / "sweep.csv") << csv;
  fs::remove_all(dir.path / "s" / rows[4][0]);
  const fs::path taken_up = dir.path / "s" / rows[2][0];
  REQUIRE(fs::exists(taken_up / "checkpoint.bin"));
  const std::string path_before = read(taken_up / "path.csv");
  const auto kept = fs::last_write_time(dir.path / "s" / rows[1][0] / "path.csv");
  REQUIRE(run_lagrain(dir.path, args + " --resume").status == 0);
  CHECK(fs::last_write_time(dir.path / "s" / rows[1][0] / "path.csv") == kept);
  CHECK(fs::exists(dir.path / "s" / rows[4][0] / "path.csv"));
  CHECK(read(taken_up / "path.csv") == path_before);
  const std::string log = read(dir.path / "s" / "logs" / (rows[2][0] + ".log"));  // appended to when taken up
  CHECK(log.find("reached lambda_end") != log.rfind("reached lambda_end"));
  const auto again = read_csv(dir.path / "s" / "sweep.csv");
  REQUIRE(again.size() == rows.size());
  for (std::size_t r = 0; r < rows.size(); ++r)  // the same rows in the same order, timings aside
    CHECK(std::vector<std::string>(again[r].begin(), again[r].end() - 1) == std::vector<std::string>(rows[r].begin(), rows[r].end() - 1));
}

TEST_CASE("Sweep: a bad key, value, range or chart is one line and exit 2, nothing written", "[sweep]") {
  testing::TempDir dir;
  dir.write("t.toml", sheared);
  const auto refused = [&](const std::string& set, const std::string& word) {
    const auto r = run_lagrain(dir.path, "sweep t.toml " + set + " --out s");
    INFO(set << " -> " << r.err);
    CHECK(r.status == 2);
    CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
    CHECK(r.err.find(word) != std::string::npos);
    CHECK_FALSE(fs::exists(dir.path / "s"));
  };
  refused("--set interactions.cc=1,2", "cc");                 // not a key of the scene
  refused("--set interactions.c=0.5,-1", "interactions.c=-1");  // out of range
  refused("--set interactions.c=0.5,x", "expected a number");  // a string where a number is expected
  refused("--set interactions.scatter.seed=1..x", "range");
  refused("--set interactions.c=0.5 --chart peak:interactions.c", "--chart");
  refused("--set constraint.ux=1", "constraint");              // arrays of tables are not swept
  refused("--set interactions.c", "KEY=");
}

TEST_CASE("Sweep: SIGTERM stops the sweep and the run it has going, and --resume finishes both", "[sweep]") {
  testing::TempDir dir;
  std::string slow = sheared;  // 500 evenly spaced steps: the first run is caught mid-path
  slow.replace(slow.find("step = 0.2"), 10, "step = 0.002\nmax_step = 1\nmax_steps = 1000");
  dir.write("t.toml", slow);
  const std::string args = "sweep t.toml --set interactions.c=0.25,0.5 --out s --jobs 1";
  const std::string shell = "cd '" + dir.path.string() + "' && exec '" LAGRAIN_BINARY "' " + args + " >out.txt 2>err.txt";
  const pid_t pid = fork();
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", shell.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  REQUIRE(pid > 0);
  const fs::path first = dir.path / "s" / "c-0.25";
  for (;;) {  // until the first run has written 20 steps
    int status = 0;
    REQUIRE(waitpid(pid, &status, WNOHANG) == 0);
    if (read_csv(first / "path.csv").size() > 20) break;
    usleep(2000);
  }
  REQUIRE(kill(pid, SIGTERM) == 0);
  int status = 0;
  REQUIRE(waitpid(pid, &status, 0) == pid);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 1);
  CHECK_THAT(read(dir.path / "err.txt"), Catch::Contains("sweep: stopped"));
  // The run stopped after its step (the sweep passed the signal on), and was not recorded.
  CHECK_THAT(read(first / "summary.txt"), Catch::Contains("stopped at lambda = "));
  CHECK(read_csv(dir.path / "s" / "sweep.csv").size() == 1);
  const Result resumed = run_lagrain(dir.path, args + " --resume");
  INFO(resumed.err);
  CHECK(resumed.status == 0);
  const auto rows = read_csv(dir.path / "s" / "sweep.csv");
  REQUIRE(rows.size() == 3);
  for (std::size_t r = 1; r < rows.size(); ++r) CHECK(rows[r][column(rows[0], "reached_end")] == "1");
}

// work-precision at sizes (issue 18): the scipy Newton peer against lagrain on a small shear (states to
// 1e-9, its derivatives against central differences), and the command at the smallest size with our
// methods only: the CSV's columns, every state converged to its own tolerance under our model, and the
// errors of each sweep decreasing as its tolerance tightens.
#include <catch2/catch.hpp>

#include <sys/wait.h>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <vector>
import lagrain.io;
import lagrain.output;
import lagrain.testing;

namespace fs = std::filesystem;
using lagrain::testing::TempDir;

namespace {

int shell(const std::string& command) {
  const int raw = std::system(command.c_str());
  return WIFEXITED(raw) ? WEXITSTATUS(raw) : 128;
}

const std::string peer = "/usr/bin/python3 '" LAGRAIN_SOURCE_DIR "/bench/peers/scipy_newton.py' ";

}  // namespace

TEST_CASE("ScipyNewtonPeerSolvesTheExactModelOfLagrain", "[work-precision][peers]") {
  if (shell("/usr/bin/python3 -c 'import scipy.sparse.linalg' > /dev/null 2>&1") != 0) {
    FAIL("python3-scipy is not installed: tools/test installs it (tools/setup --peers scipy)");
  }
  const TempDir dir;
  // A 7 x 6 shear with large rotations of the grains: top moved by 1.5, four Riks steps.
  dir.write("shear.toml", "[grains]\nnx = 7\nny = 6\n[interactions]\na = 1.0\nb = 0.1\nc = 0.5\n"
                          "[interactions.scatter]\nfields = [\"a\", \"b\", \"c\"]\namplitude = 0.3\n" +
                              lagrain::testing::clamped_bottom +
                              "[[constraint]]\nselect = \"top\"\nux = 1.5\nuy = 0.2\nrotation = 0.1\n"
                              "[path]\nstep = 0.25\nmax_step = 1\ntolerance = 1e-12\n[render]\nframes = false\n");
  REQUIRE(lagrain::testing::run_binary(dir, "run shear.toml --out run --no-frames").status == 0);
  const auto rows = lagrain::output::read_path(dir.path / "run" / "path.csv");
  REQUIRE(rows.size() >= 4);
  std::string lambdas;
  for (std::size_t k = 1; k < rows.size(); ++k) {
    CHECK(rows[k].contacts == 0);  // the peer knows no contact: it must not act here
    lambdas += (lambdas.empty() ? "" : ",") + lagrain::output::number(rows[k].lambda);
  }
  // Exact derivatives: gradient and Hessian against central differences at a random state.
  CHECK(shell(peer + "'" + (dir.path / "run").string() + "' --check-derivatives > '" + (dir.path / "fd.txt").string() +
              "' 2>&1") == 0);
  INFO(lagrain::testing::read(dir.path / "fd.txt"));
  REQUIRE(shell(peer + "'" + (dir.path / "run").string() + "' --out '" + (dir.path / "peer").string() + "' --lambdas " +
                lambdas + " --tolerance 1e-12 > '" + (dir.path / "peer.txt").string() + "' 2>&1") == 0);
  const auto path = lagrain::io::read_csv(dir.path / "peer" / "path.csv");
  REQUIRE(path.rows.size() == rows.size());
  for (std::size_t k = 0; k < rows.size(); ++k) {
    INFO("step " << k);
    const auto ours = lagrain::output::read_state(dir.path / "run" / "states" / (lagrain::output::step_name(rows[k].step) + ".csv"));
    const auto theirs = lagrain::output::read_state(dir.path / "peer" / "states" / (lagrain::output::step_name(k) + ".csv"));
    REQUIRE(theirs.x.size() == ours.x.size());
    double worst = 0;
    for (std::size_t g = 0; g < ours.x.size(); ++g)
      worst = std::max({worst, std::abs(ours.x[g] - theirs.x[g]), std::abs(ours.y[g] - theirs.y[g]),
                        std::abs(ours.rotation[g] - theirs.rotation[g])});
    CHECK(worst < 1e-9);
    const double energy = std::stod(path.rows[k].at(path.column("energy")));
    const double reaction = std::stod(path.rows[k].at(path.column("reaction")));
    CHECK(std::abs(energy - rows[k].energy) <= 1e-9 * std::max(1.0, std::abs(rows[k].energy)));
    CHECK(std::abs(reaction - rows[k].reaction) <= 1e-9 * std::max(1.0, std::abs(rows[k].reaction)));
  }
  if (rows.size() > 1) CHECK(std::abs(rows.back().reaction) > 0.1);  // a real load, not a trivial state
}

TEST_CASE("WorkPrecisionAtTheSmallestSizeWithOurMethods", "[work-precision]") {
  const TempDir dir;
  const auto r = lagrain::testing::run_binary(dir, "work-precision --sizes 20x10 --repeats 1 --out out --work work");
  INFO(r.out << r.err);
  REQUIRE(r.status == 0);
  const auto csv = lagrain::io::read_csv(dir.path / "out" / "work-precision-20x10.csv");
  CHECK(csv.header == std::vector<std::string>{"method", "setting", "seconds", "displacement_error", "rotation_error",
                                               "reaction_error", "residual", "iterations", "grains", "contacts"});
  std::map<std::string, std::vector<std::vector<double>>> sweeps;  // method -> rows of numbers
  for (const auto& row : csv.rows) {
    std::vector<double> v;
    for (std::size_t c = 1; c < row.size(); ++c) v.push_back(std::stod(row[c]));
    sweeps[row[0]].push_back(v);
  }
  CHECK(sweeps.size() == 4);  // no peer asked: ours only
  for (const char* m : {"riks_tolerance", "riks_one_step", "newton_tolerance", "relax_tolerance"}) {
    INFO(m);
    const auto& rows = sweeps[m];
    REQUIRE(rows.size() == 5);
    for (std::size_t k = 0; k < rows.size(); ++k) {
      const double setting = rows[k][0], seconds = rows[k][1], displacement = rows[k][2], residual = rows[k][5];
      CHECK(seconds > 0);
      CHECK(rows[k][7] == 200);  // grains
      CHECK(rows[k][8] == 0);    // no contact at the final state
      CHECK(residual <= setting);  // converged to its own tolerance, measured by our model from the written state
      CHECK(std::isfinite(displacement));
      if (k > 0) {
        INFO("setting " << setting);
        CHECK(rows[k][0] < rows[k - 1][0]);       // the sweep tightens
        CHECK(displacement <= rows[k - 1][2]);    // and its errors decrease
        CHECK(rows[k][4] <= rows[k - 1][4]);      // reaction error too
      }
    }
    CHECK(rows.front()[2] > 100 * rows.back()[2]);  // the sweep spans accuracies, not one
  }
  const auto sizes = lagrain::io::read_csv(dir.path / "out" / "work-precision-sizes.csv");
  CHECK(sizes.header == std::vector<std::string>{"method", "grains", "seconds_to_1e-6"});
  CHECK(sizes.rows.size() == 4);
  for (const char* ext : {".png", ".svg", ".pdf"}) {
    CHECK(fs::file_size(dir.path / "out" / (std::string("work-precision-20x10") + ext)) > 1000);
    CHECK(fs::file_size(dir.path / "out" / (std::string("work-precision-sizes") + ext)) > 1000);
  }

  // Bad input: one line, exit 2, nothing written.
  const auto bad = lagrain::testing::run_binary(dir, "work-precision --sizes 20by10 --out bad");
  CHECK(bad.status == 2);
  CHECK(bad.err.find("'20by10'") != std::string::npos);
  CHECK(!fs::exists(dir.path / "bad"));
  CHECK(lagrain::testing::run_binary(dir, "work-precision --peers scipy --out bad").status == 2);
  CHECK(lagrain::testing::run_binary(dir, "work-precision --sizes 20x10 --peers matlab --out bad").status == 2);
}

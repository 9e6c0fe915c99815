// The mumps backend (issue 15). In-process (MUMPS on this process alone): inertia through 2x2 pivots
// that an LDL^T without pivoting cannot take, a singular matrix with a negative eigenvalue, the
// analysis kept while the pattern stays, and a Riks path of a heterogeneous shear equal to CHOLMOD's.
// Under mpirun (the hidden "[.mpi]" tests, which CTest runs as mpi_paths): the hexagonal
// heterogeneous shear under load control and the Euler column under Riks on 2 ranks give the serial
// (CHOLMOD) path, and ranks that read different scenes are refused. The dense checks (solve,
// tridiag inertia) are test_linalg's.
#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <numbers>
#include <string>
#include <vector>
import lagrain.testing;
import lagrain.scene;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.continuation;
import lagrain.output;

using namespace lagrain;
namespace fs = std::filesystem;

namespace {

const linalg::SolverOptions kMumps{linalg::Backend::mumps, 1e-15, 1};

// tridiag(-1, d, -1) of size n in upper compressed columns (the zero diagonal stored too).
linalg::SymmetricMatrix tridiagonal(int n, double d) {
  linalg::SymmetricMatrix A;
  A.n = n;
  A.colptr.push_back(0);
  for (int j = 0; j < n; ++j) {
    if (j > 0) A.rowind.push_back(j - 1), A.values.push_back(-1);
    A.rowind.push_back(j), A.values.push_back(d);
    A.colptr.push_back(static_cast<int>(A.rowind.size()));
  }
  return A;
}

// |A x - b|_inf for the solver's x.
double residual(const linalg::SymmetricMatrix& A, linalg::SparseSolver& solver, const std::vector<double>& b) {
  std::vector<double> x, r(b.size());
  REQUIRE(solver.solve(b, x) == linalg::SolveStatus::ok);
  A.multiply(x.data(), r.data());
  double worst = 0;
  for (std::size_t i = 0; i < b.size(); ++i) worst = std::max(worst, std::abs(r[i] - b[i]));
  return worst;
}

std::vector<double> ramp(int n) {
  std::vector<double> b(n);
  for (int i = 0; i < n; ++i) b[i] = std::cos(0.3 * i) + 0.1;
  return b;
}

int negatives_of_tridiagonal(int n, double d) {
  int negative = 0;
  for (int k = 1; k <= n; ++k) negative += d - 2 * std::cos(k * std::numbers::pi / (n + 1)) < 0;
  return negative;
}

}  // namespace

TEST_CASE("Mumps: the factorization key reads cholmod and mumps and names itself when wrong", "[mumps]") {
  const std::string head = "[[constraint]]\nselect = \"top\"\nux = 1.0\n[[constraint]]\nselect = \"bottom\"\nux = 0.0\n"
                           "uy = 0.0\nrotation = 0.0\n[path]\n";
  CHECK(scene::parse_scene(head, "s.toml").path.factorization == scene::Factorization::automatic);
  CHECK(scene::parse_scene(head + "factorization = \"cholmod\"\n", "s.toml").path.factorization ==
        scene::Factorization::cholmod);
  CHECK(scene::parse_scene(head + "factorization = \"mumps\"\n", "s.toml").path.factorization ==
        scene::Factorization::mumps);
  try {
    scene::parse_scene(head + "factorization = \"petsc\"\n", "s.toml");
    FAIL("a bad factorization was accepted");
  } catch (const scene::SceneError& e) {
    CHECK(std::string(e.what()).find("s.toml:10: key 'path.factorization'") != std::string::npos);
  }
}

TEST_CASE("Mumps: a zero diagonal takes 2x2 pivots and the inertia stays exact", "[mumps]") {
  if (!linalg::mumps_built()) {
    CHECK_THROWS_AS(kMumps.validate(), options::OptionError);
    return;
  }
  // tridiag(-1, 0, -1), n = 40: eigenvalues -2 cos(k pi / 41), half of them negative, none zero;
  // every 1x1 pivot of the natural order is 0, so only pivoting factorises it.
  const auto A = tridiagonal(40, 0.0);
  REQUIRE(negatives_of_tridiagonal(40, 0.0) == 20);
  linalg::SparseSolver solver(kMumps);
  REQUIRE(solver.factorize(A) == linalg::FactorStatus::indefinite);
  CHECK(solver.negative_eigenvalues() == 20);
  CHECK(residual(A, solver, ramp(40)) < 1e-12);
  CHECK(solver.stats().used == "MUMPS LDL^T");
  CHECK(linalg::describe(kMumps) == "MUMPS on 1 rank");
}

TEST_CASE("Mumps: a singular matrix is singular, its clearly negative eigenvalues counted", "[mumps]") {
  if (!linalg::mumps_built()) return;
  // diag(-1, 0, 2, 3) with the zero stored: one negative eigenvalue, one zero.
  linalg::SymmetricMatrix A;
  A.n = 4;
  A.colptr = {0, 1, 2, 3, 4};
  A.rowind = {0, 1, 2, 3};
  A.values = {-1, 0, 2, 3};
  linalg::SparseSolver solver(kMumps);
  std::vector<double> x;
  CHECK(solver.solve(ramp(4), x) == linalg::SolveStatus::no_factor);
  CHECK(solver.factorize(A) == linalg::FactorStatus::singular);
  CHECK(solver.negative_eigenvalues() == 1);
  // The same matrix with the zero made 1e-3: regular again, one negative eigenvalue.
  A.values[1] = 1e-3;
  CHECK(solver.factorize(A) == linalg::FactorStatus::indefinite);
  CHECK(solver.negative_eigenvalues() == 1);
  CHECK(residual(A, solver, ramp(4)) < 1e-12);
}

TEST_CASE("Mumps: one analysis while the pattern stays, another after new_pattern", "[mumps]") {
  if (!linalg::mumps_built()) return;
  linalg::SparseSolver solver(kMumps);
  for (const double d : {2.5, 1.2, 0.3}) {  // positive definite, then more and more negative eigenvalues
    const auto A = tridiagonal(30, d);
    CHECK(solver.factorize(A) == (d > 2 ? linalg::FactorStatus::positive_definite : linalg::FactorStatus::indefinite));
    CHECK(solver.negative_eigenvalues() == negatives_of_tridiagonal(30, d));
    CHECK(residual(A, solver, ramp(30)) < 1e-10);
  }
  CHECK(solver.stats().analyses == 1);
  CHECK(solver.stats().factorizations == 3);
  solver.new_pattern();
  const auto B = tridiagonal(50, 0.7);
  CHECK(solver.factorize(B) == linalg::FactorStatus::indefinite);
  CHECK(solver.negative_eigenvalues() == negatives_of_tridiagonal(50, 0.7));
  CHECK(residual(B, solver, ramp(50)) < 1e-10);
  CHECK(solver.stats().analyses == 2);
}

TEST_CASE("Mumps: a heterogeneous shear traced by Riks on MUMPS is CHOLMOD's path", "[mumps]") {
  if (!linalg::mumps_built()) return;
  auto sc = testing::shear_block(12, 6, 2.0);
  sc.grains.lattice = scene::Lattice::hexagonal;
  sc.interactions.scatter = {true, true, true, 0.6, 5};
  sc.path.max_steps = 8;
  const auto model = assembly::build_model(sc);
  auto cholmod = sc.path, mumps = sc.path;
  cholmod.factorization = scene::Factorization::cholmod;
  mumps.factorization = scene::Factorization::mumps;
  const auto a = testing::trace_all(model, cholmod), b = testing::trace_all(model, mumps);
  CHECK(a.summary.solver_asked == "CHOLMOD (cholmod-automatic)");
  CHECK(b.summary.solver_asked == "MUMPS on 1 rank");
  CHECK(b.summary.solver_used == "MUMPS LDL^T");
  CHECK(b.summary.analyses == 1);  // one pattern: analysed once for the whole path
  REQUIRE(a.steps.size() == b.steps.size());
  REQUIRE(a.steps.size() >= 6);
  for (std::size_t k = 0; k < a.steps.size(); ++k) {
    INFO("step " << k);
    CHECK(a.steps[k].negative_eigenvalues == b.steps[k].negative_eigenvalues);
    CHECK(a.steps[k].iterations == b.steps[k].iterations);
    CHECK(std::abs(a.steps[k].lambda - b.steps[k].lambda) <= 1e-9 * std::abs(a.steps[k].lambda));
    CHECK(std::abs(a.steps[k].energy() - b.steps[k].energy()) <= 1e-9 * std::abs(a.steps[k].energy()));
  }
}

namespace {

#ifndef LAGRAIN_MPIEXEC
#define LAGRAIN_MPIEXEC "mpirun"
#endif
// 2 ranks on this 2-core machine; as root Open MPI needs to be told that it may.
const std::string kMpirun = std::string("'" LAGRAIN_MPIEXEC "' --allow-run-as-root --oversubscribe");

double relative(double a, double b) {
  const double m = std::max(std::abs(a), std::abs(b));
  return m > 0 ? std::abs(a - b) / m : 0.0;
}

// The largest relative difference of each compared column (lambda, energy, stretch, bend, slide)
// between two paths of the same rows.
std::vector<double> spread(const std::vector<output::PathRow>& a, const std::vector<output::PathRow>& b) {
  std::vector<double> worst(5, 0.0);
  for (std::size_t k = 0; k < std::min(a.size(), b.size()); ++k) {
    const double d[] = {relative(a[k].lambda, b[k].lambda), relative(a[k].energy, b[k].energy),
                        relative(a[k].stretch, b[k].stretch), relative(a[k].bend, b[k].bend),
                        relative(a[k].slide, b[k].slide)};
    for (int c = 0; c < 5; ++c) worst[c] = std::max(worst[c], d[c]);
  }
  return worst;
}

// The scene run serially (CHOLMOD, the default) and under mpirun -n 2 (MUMPS, the default there)
// writes the same path: the same rows, inertia and events exactly; lambdas and energies to 1e-9
// (located critical points 1e-8), or, where the path itself is that sensitive, to no worse than 10
// times what two serial factorisations of the same matrices (CHOLMOD and MUMPS on one process)
// already differ by. Returns that serial spread.
std::vector<double> same_path_on_two_ranks(const std::string& scene_text) {
  testing::TempDir dir;
  dir.write("scene.toml", scene_text);
  std::string mumps_text = scene_text;
  const auto at = mumps_text.find("[path]\n");
  REQUIRE(at != std::string::npos);
  mumps_text.insert(at + 7, "factorization = \"mumps\"\n");
  dir.write("mumps.toml", mumps_text);
  fs::create_directories(dir.path / "io");
  const auto serial = testing::run_binary(dir, "run scene.toml --out serial --no-frames");
  REQUIRE(serial.status == 0);
  REQUIRE(testing::run_binary(dir, "run mumps.toml --out one --no-frames").status == 0);
  const auto mpi = testing::run_binary(dir, "run scene.toml --out mpi --no-frames", kMpirun + " -n 2");
  INFO(mpi.err);
  REQUIRE(mpi.status == 0);
  const auto a = output::read_path(dir.path / "serial" / "path.csv"), b = output::read_path(dir.path / "mpi" / "path.csv"),
             one = output::read_path(dir.path / "one" / "path.csv");
  CHECK(testing::read(dir.path / "serial" / "summary.txt").find("CHOLMOD") != std::string::npos);
  CHECK(testing::read(dir.path / "one" / "summary.txt").find("MUMPS on 1 rank") != std::string::npos);
  CHECK(testing::read(dir.path / "mpi" / "summary.txt").find("MUMPS on 2 ranks") != std::string::npos);
  REQUIRE(a.size() == b.size());
  REQUIRE(a.size() == one.size());
  REQUIRE(a.size() > 5);
  const std::vector<double> serial_spread = spread(a, one);
  for (std::size_t k = 0; k < a.size(); ++k) {
    INFO("step " << a[k].step);
    const bool critical = a[k].event == continuation::Event::limit || a[k].event == continuation::Event::bifurcation;
    const double d[] = {relative(a[k].lambda, b[k].lambda), relative(a[k].energy, b[k].energy),
                        relative(a[k].stretch, b[k].stretch), relative(a[k].bend, b[k].bend),
                        relative(a[k].slide, b[k].slide)};
    for (int c = 0; c < 5; ++c) {
      INFO("column " << c << " (lambda, energy, stretch, bend, slide)");
      CHECK(d[c] <= std::max(c == 0 && critical ? 1e-8 : 1e-9, 10 * serial_spread[c]));
    }
    CHECK(a[k].step == b[k].step);
    CHECK(a[k].iterations == b[k].iterations);
    CHECK(a[k].negative_eigenvalues == b[k].negative_eigenvalues);
    CHECK(a[k].negative_eigenvalues == one[k].negative_eigenvalues);
    CHECK(a[k].event == b[k].event);
  }
  // One summary line: the serving rank wrote nothing.
  CHECK(std::count(mpi.out.begin(), mpi.out.end(), '\n') == std::count(serial.out.begin(), serial.out.end(), '\n'));
  return serial_spread;
}

}  // namespace

TEST_CASE("Mumps on 2 ranks: a heterogeneous hexagonal shear under load control is the serial path", "[.mpi]") {
  // Well conditioned: the two serial factorisations agree to round-off, so the 1e-9 bound is the one.
  const auto serial_spread = same_path_on_two_ranks(R"(
[grains]
lattice = "hexagonal"
nx = 16
ny = 8
[interactions.scatter]
fields = ["a", "b", "c"]
amplitude = 0.6
seed = 5
[[constraint]]
select = "bottom"
ux = 0.0
uy = 0.0
rotation = 0.0
[[constraint]]
select = "top"
ux = 3.0
uy = 0.0
rotation = 0.0
[path]
method = "newton"
step = 0.1
)");
  for (const double d : serial_spread) CHECK(d < 1e-10);
}

TEST_CASE("Mumps on 2 ranks: the Euler column under Riks is the serial path, its bifurcation too", "[.mpi]") {
  // a = c = 1e5 against b = 1: the bifurcation's lambda is as sensitive to round-off as the smallest
  // eigenvalue of K_ff against its norm; CHOLMOD and MUMPS on one process differ there by about 5e-7.
  const auto serial_spread = same_path_on_two_ranks(testing::read(fs::path(LAGRAIN_SOURCE_DIR) / "gallery" / "euler-column.toml"));
  UNSCOPED_INFO("serial spread of lambda " << serial_spread[0]);
  CHECK(serial_spread[0] < 1e-5);
}

TEST_CASE("Mumps on 2 ranks: ranks that read different scenes are refused, nothing written", "[.mpi]") {
  testing::TempDir dir;
  fs::create_directories(dir.path / "io");
  const std::string text = testing::read(fs::path(LAGRAIN_SOURCE_DIR) / "gallery" / "euler-column.toml");
  dir.write("a.toml", text);
  dir.write("b.toml", text + "# another copy\n");
  const auto r = testing::run_binary(dir, "run b.toml --out out", kMpirun + " -n 1 '" LAGRAIN_BINARY "' run a.toml --out out : -n 1");
  CHECK(r.status == 2);
  CHECK(r.err.find("lagrain: a.toml: MPI rank 1 of 2 read another scene than rank 0") != std::string::npos);
  CHECK(!fs::exists(dir.path / "out"));
}

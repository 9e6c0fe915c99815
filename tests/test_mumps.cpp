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

TEST_CASE("Mumps: the Euler column's bifurcation is located alike by CHOLMOD and MUMPS", "[mumps]") {
  // a = c = 1e5 against b = 1: K_ff's condition is about 1e11 at the bifurcation, where a
  // factorisation's inertia and v^T (K v) are wrong by eps |K|; located on the strain-form Rayleigh
  // quotient the two factorisations agree to 3.3e-15 (on their own inertia they differed by 2.9e-7).
  if (!linalg::mumps_built()) return;
  const auto sc = scene::load_scene(fs::path(LAGRAIN_SOURCE_DIR) / "gallery" / "euler-column.toml");
  const auto model = assembly::build_model(sc);
  auto cholmod = sc.path, mumps = sc.path;
  cholmod.factorization = scene::Factorization::cholmod;
  mumps.factorization = scene::Factorization::mumps;
  const auto a = testing::trace_all(model, cholmod), b = testing::trace_all(model, mumps);
  REQUIRE(a.summary.critical.size() == 1);
  REQUIRE(b.summary.critical.size() == 1);
  const double la = a.summary.critical[0].lambda, lb = b.summary.critical[0].lambda;
  CHECK(std::abs(la - lb) <= 1e-10 * std::abs(la));
  CHECK(la == Approx(5.14e-8).epsilon(0.01));  // Euler's clamped-free column (the scene's comment)
  REQUIRE(a.steps.size() == b.steps.size());
  for (std::size_t k = 0; k < a.steps.size(); ++k) CHECK(a.steps[k].negative_eigenvalues == b.steps[k].negative_eigenvalues);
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

// The scene run serially (CHOLMOD, the default) and under mpirun -n 2 (MUMPS, the default there)
// writes the same path: the same rows, iterations, inertia and events exactly; lambdas and energies
// to 1e-9 relative, a located critical point's lambda to 1e-8. The parts stretch, bend and slide are
// compared against the row's energy: the stretch of a nearly inextensible column is a millionth of
// its energy and known to the energy's precision, not to its own.
// The first state of a switched branch is the most sensitive row (its station follows from the
// bifurcation's mode): with the mode as the factor gave it, it was 4.9e-8 apart on the Euler column;
// refined against the strain-form residual, 1.8e-13.
void same_path_on_two_ranks(const std::string& scene_text) {
  testing::TempDir dir;
  dir.write("scene.toml", scene_text);
  fs::create_directories(dir.path / "io");
  const auto serial = testing::run_binary(dir, "run scene.toml --out serial --no-frames");
  REQUIRE(serial.status == 0);
  const auto mpi = testing::run_binary(dir, "run scene.toml --out mpi --no-frames", kMpirun + " -n 2");
  INFO(mpi.err);
  REQUIRE(mpi.status == 0);
  const auto a = output::read_path(dir.path / "serial" / "path.csv"), b = output::read_path(dir.path / "mpi" / "path.csv");
  CHECK(testing::read(dir.path / "serial" / "summary.txt").find("CHOLMOD") != std::string::npos);
  CHECK(testing::read(dir.path / "mpi" / "summary.txt").find("MUMPS on 2 ranks") != std::string::npos);
  REQUIRE(a.size() == b.size());
  REQUIRE(a.size() > 5);
  for (std::size_t k = 0; k < a.size(); ++k) {
    INFO("step " << a[k].step << ", lambda " << a[k].lambda);
    const bool critical = a[k].event == continuation::Event::limit || a[k].event == continuation::Event::bifurcation;
    const double bound = 1e-9;
    CHECK(relative(a[k].lambda, b[k].lambda) <= (critical ? 1e-8 : bound));
    CHECK(relative(a[k].energy, b[k].energy) <= bound);
    const double scale = std::max(std::abs(a[k].energy), std::abs(b[k].energy));
    CHECK(std::abs(a[k].stretch - b[k].stretch) <= bound * scale);
    CHECK(std::abs(a[k].bend - b[k].bend) <= bound * scale);
    CHECK(std::abs(a[k].slide - b[k].slide) <= bound * scale);
    CHECK(a[k].step == b[k].step);
    CHECK(a[k].iterations == b[k].iterations);
    CHECK(a[k].negative_eigenvalues == b[k].negative_eigenvalues);
    CHECK(a[k].event == b[k].event);
  }
  // One summary line: the serving rank wrote nothing.
  CHECK(std::count(mpi.out.begin(), mpi.out.end(), '\n') == std::count(serial.out.begin(), serial.out.end(), '\n'));
}

}  // namespace

TEST_CASE("Mumps on 2 ranks: a heterogeneous hexagonal shear under load control is the serial path", "[.mpi]") {
  same_path_on_two_ranks(R"(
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
}

TEST_CASE("Mumps on 2 ranks: the Euler column under Riks is the serial path, its bifurcation too", "[.mpi]") {
  // a = c = 1e5 against b = 1: the bifurcation is located on the strain-form Rayleigh quotient, which
  // two factorisations give alike (3.3e-15 apart; on their own inertia and v^T (K v), 2.9e-7), and
  // the mode that steers the switch refined against the strain-form residual (1.8e-13 after it).
  same_path_on_two_ranks(testing::read(fs::path(LAGRAIN_SOURCE_DIR) / "gallery" / "euler-column.toml"));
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

// lagrain.linalg against a dense Gaussian elimination written here: every backend (MUMPS too, in a
// build with it) solves the same
// systems, an indefinite matrix goes from the supernodal Cholesky to LDL^T (two factorisations,
// both timed), the inertia of a matrix whose eigenvalues are known in closed form, and the
// singular and not-factorised statuses.
#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>
#include <string>
#include <utility>
#include <vector>
import lagrain.linalg;
import lagrain.scene;
import lagrain.assembly;
import lagrain.testing;

using namespace lagrain;
using linalg::Backend;

namespace {

// Every backend of this build (MUMPS on this process alone: its own tests run it on more ranks).
const std::vector<Backend> kAll = [] {
  std::vector<Backend> all{Backend::automatic, Backend::supernodal, Backend::simplicial, Backend::eigen};
  if (linalg::mumps_built()) all.push_back(Backend::mumps);
  return all;
}();

// Upper triangle of a dense symmetric matrix, in compressed columns.
linalg::SymmetricMatrix sparse(const std::vector<std::vector<double>>& A) {
  linalg::SymmetricMatrix S;
  S.n = static_cast<int>(A.size());
  S.colptr.push_back(0);
  for (int j = 0; j < S.n; ++j) {
    for (int i = 0; i <= j; ++i)
      if (A[i][j] != 0 || i == j) S.rowind.push_back(i), S.values.push_back(A[i][j]);
    S.colptr.push_back(static_cast<int>(S.rowind.size()));
  }
  return S;
}


// tridiag(-1, d, -1) of size n: eigenvalues d - 2 cos(k pi / (n + 1)), k = 1..n.
std::vector<std::vector<double>> tridiagonal(int n, double d) {
  std::vector<std::vector<double>> A(n, std::vector<double>(n, 0.0));
  for (int i = 0; i < n; ++i) {
    A[i][i] = d;
    if (i + 1 < n) A[i][i + 1] = A[i + 1][i] = -1;
  }
  return A;
}

// A denser SPD matrix: a 2D grid Laplacian plus a shift, and a long-range coupling.
std::vector<std::vector<double>> grid(int side) {
  const int n = side * side;
  std::vector<std::vector<double>> A(n, std::vector<double>(n, 0.0));
  for (int i = 0; i < n; ++i) {
    A[i][i] = 4.5 + 0.01 * i;
    if (i % side + 1 < side) A[i][i + 1] = A[i + 1][i] = -1;
    if (i + side < n) A[i][i + side] = A[i + side][i] = -1;
  }
  A[0][n - 1] = A[n - 1][0] = 0.3;
  return A;
}

std::vector<double> rhs(std::size_t n) {
  std::vector<double> b(n);
  for (std::size_t i = 0; i < n; ++i) b[i] = std::sin(1.0 + 0.7 * static_cast<double>(i));
  return b;
}

double max_diff(const std::vector<double>& a, const std::vector<double>& b) {
  double d = 0;
  for (std::size_t i = 0; i < a.size(); ++i) d = std::max(d, std::abs(a[i] - b[i]));
  return d;
}

}  // namespace

TEST_CASE("EveryBackendSolvesAsTheDenseEliminationDoes") {
  for (const auto& A : {grid(7), tridiagonal(30, 1.2)}) {  // positive definite, then indefinite
    const auto b = rhs(A.size());
    const auto expected = testing::dense_solve(A, b);
    for (const Backend backend : kAll) {
      INFO(linalg::backend_name(backend) << ", n = " << A.size());
      linalg::SparseSolver solver({backend});
      REQUIRE(solver.factorize(sparse(A)) != linalg::FactorStatus::singular);
      std::vector<double> x;
      REQUIRE(solver.solve(b, x) == linalg::SolveStatus::ok);
      CHECK(max_diff(x, expected) < 1e-11);
    }
  }
}

TEST_CASE("AnIndefiniteMatrixFallsBackFromCholeskyToLdltCountingBothFactorisations") {
  // tridiag(-1, 1.2, -1), n = 10: eigenvalues 1.2 - 2 cos(k pi / 11) < 0 for k = 1, 2, 3.
  const auto A = sparse(tridiagonal(10, 1.2));
  int negative = 0;
  for (int k = 1; k <= 10; ++k) negative += 1.2 - 2 * std::cos(k * std::numbers::pi / 11) < 0;
  REQUIRE(negative == 3);
  linalg::SparseSolver solver({Backend::supernodal});
  REQUIRE(solver.factorize(A) == linalg::FactorStatus::indefinite);
  CHECK(solver.negative_eigenvalues() == 3);
  CHECK(solver.stats().factorizations == 2);  // the failed LL^T attempt and the LDL^T
  CHECK(solver.stats().fallbacks == 1);
  CHECK(solver.stats().used == "simplicial LDL^T");
  // A positive definite matrix of the same pattern afterwards: one Cholesky, no fallback.
  REQUIRE(solver.factorize(sparse(tridiagonal(10, 2.5))) == linalg::FactorStatus::positive_definite);
  CHECK(solver.stats().factorizations == 3);
  CHECK(solver.stats().fallbacks == 1);
  CHECK(solver.stats().used == "supernodal LL^T");
  CHECK(solver.negative_eigenvalues() == 0);
}

TEST_CASE("TheInertiaOfAKnownIndefiniteMatrixFromEveryBackend") {
  // tridiag(-1, d, -1), n = 40, d = 0.3: negative where 2 cos(k pi / 41) > 0.3.
  const int n = 40;
  const double d = 0.3;
  int negative = 0;
  for (int k = 1; k <= n; ++k) negative += d - 2 * std::cos(k * std::numbers::pi / (n + 1)) < 0;
  REQUIRE(negative > 5);
  REQUIRE(negative < n);
  for (const Backend backend : kAll) {
    INFO(linalg::backend_name(backend));
    linalg::SparseSolver solver({backend});
    CHECK(solver.factorize(sparse(tridiagonal(n, d))) == linalg::FactorStatus::indefinite);
    CHECK(solver.negative_eigenvalues() == negative);
  }
}

TEST_CASE("ASingularMatrixIsReportedAndSolveBeforeFactorizeIsAStatus") {
  // [[1, 1], [1, 1]] beside a positive 2 x 2 block: the LDL^T pivot 1 - 1 is exactly zero.
  const std::vector<std::vector<double>> A = {{1, 1, 0, 0}, {1, 1, 0, 0}, {0, 0, 2, -1}, {0, 0, -1, 2}};
  for (const Backend backend : kAll) {
    INFO(linalg::backend_name(backend));
    linalg::SparseSolver solver({backend});
    std::vector<double> x;
    CHECK(solver.solve(rhs(4), x) == linalg::SolveStatus::no_factor);
    CHECK(x.size() == 4);
    CHECK(std::isnan(x[0]));
    CHECK(solver.factorize(sparse(A)) == linalg::FactorStatus::singular);
    CHECK(solver.negative_eigenvalues() == 0);
  }
}

TEST_CASE("APreconditionerSolveInSinglePrecisionIsCheckedAgainstTheExactOneAndRemadeAfterEachFactorisation") {
  // A 20 x 20 grid: supernodes of many columns and rows below them, as at 10^4 grains.
  auto A = grid(20);
  const auto b1 = rhs(A.size());
  std::vector<double> b2(A.size());
  for (std::size_t i = 0; i < b2.size(); ++i) b2[i] = std::cos(0.3 * static_cast<double>(i));
  linalg::SparseSolver solver({Backend::supernodal});
  for (int round = 0; round < 2; ++round) {
    INFO("round " << round);
    REQUIRE(solver.factorize(sparse(A)) == linalg::FactorStatus::positive_definite);
    const int solves = solver.stats().solves, singles = solver.stats().single_solves;
    // The first vector after a factorisation is solved exactly: it is the check's reference.
    std::vector<double> exact, x;
    REQUIRE(solver.solve(b1, exact) == linalg::SolveStatus::ok);
    REQUIRE(solver.precondition(b1, x) == linalg::SolveStatus::ok);
    CHECK(x == exact);
    CHECK(solver.stats().single_solves == singles);
    // Then single precision: the dense solution of this round's matrix to float round-off, not to
    // double's (so it is the copy; one left from the last round's matrix misses by 10%).
    REQUIRE(solver.precondition(b2, x) == linalg::SolveStatus::ok);
    const auto expected = testing::dense_solve(A, b2);
    double size = 0;
    for (double v : expected) size = std::max(size, std::abs(v));
    CHECK(max_diff(x, expected) < 1e-5 * size);
    CHECK(max_diff(x, expected) > 1e-12 * size);
    CHECK(solver.stats().single_solves == singles + 1);
    CHECK(solver.stats().solves == solves + 3);
    CHECK(solver.stats().single_declined == 0);
    for (std::size_t i = 0; i < A.size(); ++i) A[i][i] *= 1.03;  // the next round's matrix
  }
}

TEST_CASE("AnIllConditionedOrIndefiniteFactorKeepsThePreconditionerInDoublePrecision") {
  // tridiag(-1, d, -1), n = 200, d = 2 cos(pi / 201) + 1e-9: positive definite with smallest
  // eigenvalue 1e-9 (condition 4e9), which single precision cannot even represent.
  const int n = 200;
  const auto ill = tridiagonal(n, 2 * std::cos(std::numbers::pi / (n + 1)) + 1e-9);
  const auto b = rhs(n);
  linalg::SparseSolver solver({Backend::supernodal});
  // Every preconditioner solve of this factor is solve()'s, bit for bit.
  const auto exact_each_time = [&] {
    std::vector<double> exact, x;
    REQUIRE(solver.solve(b, exact) == linalg::SolveStatus::ok);
    for (int k = 0; k < 3; ++k) {
      REQUIRE(solver.precondition(b, x) == linalg::SolveStatus::ok);
      CHECK(x == exact);
    }
  };
  REQUIRE(solver.factorize(sparse(ill)) == linalg::FactorStatus::positive_definite);
  exact_each_time();
  CHECK(solver.stats().single_declined == 1);
  CHECK(solver.stats().single_solves == 0);
  // Past a fold K is indefinite: its LDL^T has no single-precision copy.
  REQUIRE(solver.factorize(sparse(tridiagonal(n, 1.2))) == linalg::FactorStatus::indefinite);
  exact_each_time();
  CHECK(solver.stats().single_solves == 0);
  CHECK(solver.stats().single_declined == 1);
}

TEST_CASE("AFactorOnDisjointSubtreesAtOnceSolvesAsTheDenseEliminationWithTheSameBitsOnAnyThreadCount") {
  // A 30 x 30 grid, its elimination tree cut into pieces (split_entries = 0: every factor is).
  const auto A = grid(30);
  const auto b = rhs(A.size());
  std::vector<double> b2(A.size());
  for (std::size_t i = 0; i < b2.size(); ++i) b2[i] = std::cos(0.3 * static_cast<double>(i));
  const auto expected = testing::dense_solve(A, b), expected2 = testing::dense_solve(A, b2);
  double size = 0;
  for (double v : expected) size = std::max(size, std::abs(v));
  linalg::SolverOptions split{Backend::supernodal};
  split.split_entries = 0;
  std::vector<std::vector<double>> exact, single;
  for (int threads : {1, 2}) {
    INFO(threads << " threads");
    linalg::use_threads(threads);
    linalg::SparseSolver solver(split);
    REQUIRE(solver.factorize(sparse(A)) == linalg::FactorStatus::positive_definite);
    CHECK(solver.stats().used.starts_with("supernodal LL^T, "));
    CHECK(solver.stats().used.ends_with(" subtrees at once"));
    std::vector<double> x, y;
    REQUIRE(solver.solve(b, x) == linalg::SolveStatus::ok);
    CHECK(max_diff(x, expected) < 1e-12 * size);
    // The single-precision copy from the first vector on, checked by A y - b itself.
    REQUIRE(solver.precondition(b, y) == linalg::SolveStatus::ok);
    CHECK(max_diff(y, expected) < 1e-5 * size);
    CHECK(max_diff(y, expected) > 1e-12 * size);
    REQUIRE(solver.precondition(b2, y) == linalg::SolveStatus::ok);
    CHECK(solver.stats().single_solves == 2);
    CHECK(solver.stats().single_declined == 0);
    CHECK(max_diff(y, expected2) < 1e-5 * size);
    CHECK(max_diff(y, expected2) > 1e-12 * size);
    exact.push_back(x);
    single.push_back(y);
  }
  linalg::use_threads(0);
  CHECK(exact[0] == exact[1]);
  CHECK(single[0] == single[1]);
  // CHOLMOD's own factorisation of the same analysis, to round-off.
  linalg::SparseSolver plain({Backend::supernodal});
  REQUIRE(plain.factorize(sparse(A)) == linalg::FactorStatus::positive_definite);
  CHECK(plain.stats().used == "supernodal LL^T");
  std::vector<double> x;
  REQUIRE(plain.solve(b, x) == linalg::SolveStatus::ok);
  CHECK(max_diff(x, exact[0]) < 1e-13 * size);
  // Indefinite: a piece meets a pivot that is not positive, and the LDL^T gives the inertia.
  auto B = A;
  for (std::size_t i = 0; i < B.size(); ++i) B[i][i] -= 3.0;
  int negative = 0;
  for (double e : linalg::dense_eigenvalues(sparse(B))) negative += e < 0;
  REQUIRE(negative > 0);
  linalg::SparseSolver solver(split);
  REQUIRE(solver.factorize(sparse(B)) == linalg::FactorStatus::indefinite);
  CHECK(solver.negative_eigenvalues() == negative);
  CHECK(solver.stats().fallbacks == 1);
  // And positive definite again on the same pattern: the pieces factorise it.
  REQUIRE(solver.factorize(sparse(A)) == linalg::FactorStatus::positive_definite);
  REQUIRE(solver.solve(b, x) == linalg::SolveStatus::ok);
  CHECK(x == exact[0]);
  // Too ill-conditioned for single precision (the grid shifted to a smallest eigenvalue of 1e-9):
  // the check declines the copy and every preconditioner solve is solve()'s.
  auto C = A;
  const double lowest = linalg::dense_eigenvalues(sparse(A)).front();
  for (std::size_t i = 0; i < C.size(); ++i) C[i][i] -= lowest - 1e-9;
  linalg::SparseSolver fine(split);
  REQUIRE(fine.factorize(sparse(C)) == linalg::FactorStatus::positive_definite);
  CHECK(fine.stats().used.ends_with(" subtrees at once"));
  const auto& c = b;
  std::vector<double> z;
  REQUIRE(fine.solve(c, x) == linalg::SolveStatus::ok);
  for (int k = 0; k < 2; ++k) {
    REQUIRE(fine.precondition(c, z) == linalg::SolveStatus::ok);
    CHECK(z == x);
  }
  CHECK(fine.stats().single_declined == 1);
  CHECK(fine.stats().single_solves == 0);
}

TEST_CASE("AJammedPackingWithRattlersFactorisesOnItsSubtreesAsCholmodDoes") {
  // A disordered packing (rattlers pinned, a forest of small trees beside the large one), sheared so
  // its stiffness is not the reference state's: the pieces' factor against CHOLMOD's on the same
  // analysis, by the residual of each solve, and the inertia of a shift past its lowest eigenvalues.
  const testing::TempDir dir;
  const auto sc = scene::load_scene(dir.write("j.toml", "[grains]\nlattice = \"jammed\"\ncount = 1500\nradius = 0.5\n"
                                                        "seed = 3\n" + std::string(testing::clamped_bottom) +
                                                        "[[constraint]]\nselect = \"top\"\nux = 0.5\nuy = 0.0\n"
                                                        "rotation = 0.0\n"));
  const auto m = assembly::build_model(sc);
  assembly::Assembler as(m);
  std::vector<double> u(m.dofs(), 0.0);
  assembly::apply_prescribed(m, 0.01, u);
  assembly::Evaluation ev;
  as.evaluate(u, 0.01, true, ev);
  REQUIRE(!as.pinned_dofs().empty());  // the rattlers' zero modes, pinned
  const auto& K = as.matrix();
  linalg::SolverOptions split{Backend::supernodal};
  split.split_entries = 0;
  linalg::SparseSolver pieces(split), plain({Backend::supernodal});
  REQUIRE(pieces.factorize(K) == linalg::FactorStatus::positive_definite);
  REQUIRE(plain.factorize(K) == linalg::FactorStatus::positive_definite);
  REQUIRE(pieces.stats().used.ends_with(" subtrees at once"));
  const auto b = rhs(static_cast<std::size_t>(K.n));
  std::vector<double> x, y, r(b.size());
  REQUIRE(pieces.solve(b, x) == linalg::SolveStatus::ok);
  REQUIRE(plain.solve(b, y) == linalg::SolveStatus::ok);
  double size = 0, bn = 0, miss = 0;
  for (std::size_t i = 0; i < b.size(); ++i) size = std::max(size, std::abs(y[i])), bn += b[i] * b[i];
  CHECK(max_diff(x, y) < 1e-9 * size);
  K.multiply(x.data(), r.data());
  for (std::size_t i = 0; i < b.size(); ++i) miss += (r[i] - b[i]) * (r[i] - b[i]);
  CHECK(std::sqrt(miss) < 1e-10 * std::sqrt(bn));
  // Shifted by a diagonal of the stiffness's own scale: both find it indefinite, with one inertia.
  auto S = K;
  double dmax = 0;
  for (int j = 0; j < S.n; ++j) dmax = std::max(dmax, S.values[S.colptr[j + 1] - 1]);
  for (int j = 0; j < S.n; ++j) S.values[S.colptr[j + 1] - 1] -= 0.02 * dmax;
  REQUIRE(pieces.factorize(S) == linalg::FactorStatus::indefinite);
  REQUIRE(plain.factorize(S) == linalg::FactorStatus::indefinite);
  CHECK(pieces.negative_eigenvalues() == plain.negative_eigenvalues());
  CHECK(pieces.negative_eigenvalues() > 0);
  CHECK(pieces.stats().fallbacks == 1);
}

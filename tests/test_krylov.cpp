// The Krylov corrector (issue 12): GMRES against a dense elimination written here (indefinite
// systems, a preconditioner from a nearby matrix, its iteration limit and NaN guard), and the
// krylov corrector's paths against the direct one's on the scenes an earlier chord iteration broke
// (Euler column, arch folds, ring roll-up) and a failure cascade: the same steps, energies to 1e-8,
// the same inertia and events, with fewer factorisations.
#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <utility>
#include <vector>
import lagrain.scene;
import lagrain.linalg;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.testing;

using namespace lagrain;
using scene::SelectKind;

namespace {

// tridiag(-1, d, -1) + c e_1 e_n^T + its transpose: indefinite for d < 2.
linalg::SymmetricMatrix tridiagonal(int n, double d, double corner = 0.0) {
  linalg::SymmetricMatrix S;
  S.n = n;
  S.colptr.push_back(0);
  for (int j = 0; j < n; ++j) {
    if (j == n - 1 && corner != 0) S.rowind.push_back(0), S.values.push_back(corner);
    if (j > 0) S.rowind.push_back(j - 1), S.values.push_back(-1.0);
    S.rowind.push_back(j), S.values.push_back(d + 0.001 * j);
    S.colptr.push_back(static_cast<int>(S.rowind.size()));
  }
  return S;
}

// x = A^-1 b on the dense matrix of S.
std::vector<double> dense_solve(const linalg::SymmetricMatrix& S, std::vector<double> b) {
  const std::size_t n = b.size();
  std::vector<std::vector<double>> A(n, std::vector<double>(n, 0.0));
  for (int j = 0; j < S.n; ++j)
    for (int p = S.colptr[j]; p < S.colptr[j + 1]; ++p) A[S.rowind[p]][j] = A[j][S.rowind[p]] = S.values[p];
  return testing::dense_solve(std::move(A), std::move(b));
}

std::vector<double> rhs(int n) {
  std::vector<double> b(n);
  for (int i = 0; i < n; ++i) b[i] = std::sin(1.0 + 0.7 * i);
  return b;
}

linalg::Operator product(const linalg::SymmetricMatrix& A) {
  return [&A](const std::vector<double>& x, std::vector<double>& y) {
    y.resize(x.size());
    A.multiply(x.data(), y.data());
  };
}

}  // namespace

TEST_CASE("GmresSolvesAnIndefiniteSystemPreconditionedByTheFactorOfANearbyMatrix") {
  const int n = 80;
  const auto A = tridiagonal(n, 1.3, 0.2);   // eigenvalues 1.3 - 2 cos(...) + ...: several negative
  const auto P = tridiagonal(n, 1.28);       // the "last converged state": close, without the corner
  linalg::SparseSolver factor;
  REQUIRE(factor.factorize(P) == linalg::FactorStatus::indefinite);
  const linalg::Operator M = [&](const std::vector<double>& x, std::vector<double>& y) { factor.solve(x, y); };
  const auto b = rhs(n);
  const auto expected = dense_solve(A, b);
  std::vector<double> x;
  linalg::KrylovOptions o;
  o.tolerance = 1e-12;
  const auto r = linalg::gmres(product(A), M, b, x, o);
  INFO("iterations " << r.iterations << " residual " << r.residual);
  REQUIRE(r.status == linalg::KrylovStatus::converged);
  REQUIRE(r.iterations <= n / 4);  // far fewer than n: the preconditioner is nearly A^-1
  // The residual it reports is the true one, and the solution the elimination's.
  std::vector<double> Ax(n);
  A.multiply(x.data(), Ax.data());
  double miss = 0;
  for (int i = 0; i < n; ++i) miss += (b[i] - Ax[i]) * (b[i] - Ax[i]);
  REQUIRE(std::sqrt(miss) <= 1e-11 * linalg::norm(b));
  double err = 0;
  for (int i = 0; i < n; ++i) err = std::max(err, std::abs(x[i] - expected[i]));
  REQUIRE(err <= 1e-9 * (1 + linalg::norm(expected)));
}

TEST_CASE("GmresRestartsAndStillConvergesWithoutAPreconditioner") {
  const int n = 40;
  const auto A = tridiagonal(n, 3.0);  // SPD, condition about 5: restarts of 4 still converge
  const linalg::Operator identity = [](const std::vector<double>& x, std::vector<double>& y) { y = x; };
  const auto b = rhs(n);
  std::vector<double> x;
  linalg::KrylovOptions o;
  o.tolerance = 1e-10, o.restart = 4, o.max_iterations = 200, o.stall_window = 50;
  const auto r = linalg::gmres(product(A), identity, b, x, o);
  REQUIRE(r.status == linalg::KrylovStatus::converged);
  REQUIRE(r.iterations > 4);  // it did restart
  const auto expected = dense_solve(A, b);
  for (int i = 0; i < n; ++i) REQUIRE(x[i] == Approx(expected[i]).margin(1e-8));
}

TEST_CASE("GmresReportsItsIterationLimitAStallANaNAndAZeroRightHandSide") {
  const int n = 60;
  const auto A = tridiagonal(n, 1.3, 0.2);
  const linalg::Operator identity = [](const std::vector<double>& x, std::vector<double>& y) { y = x; };
  const auto b = rhs(n);
  std::vector<double> x;
  linalg::KrylovOptions o;
  o.max_iterations = 5;
  o.stall_window = 100;
  auto r = linalg::gmres(product(A), identity, b, x, o);
  REQUIRE(r.status == linalg::KrylovStatus::iteration_limit);
  REQUIRE(r.iterations == 5);
  REQUIRE(r.residual > o.tolerance);
  REQUIRE(r.residual < 1);  // it did reduce the residual, monotonically from 1
  // The cyclic shift with b = e_1: GMRES makes no progress at all before the n-th iteration.
  const linalg::Operator shift = [](const std::vector<double>& x, std::vector<double>& y) {
    y.resize(x.size());
    for (std::size_t i = 0; i < x.size(); ++i) y[(i + 1) % x.size()] = x[i];
  };
  std::vector<double> e1(n, 0.0);
  e1[0] = 1;
  o.max_iterations = 200, o.stall_window = 3;
  r = linalg::gmres(shift, identity, e1, x, o);
  REQUIRE(r.status == linalg::KrylovStatus::stalled);
  REQUIRE(r.iterations == o.stall_window + 1);
  REQUIRE(r.residual == Approx(1.0));
  const linalg::Operator broken = [](const std::vector<double>& x, std::vector<double>& y) {
    y.assign(x.size(), std::numeric_limits<double>::quiet_NaN());
  };
  r = linalg::gmres(product(A), broken, b, x, {});
  REQUIRE(r.status == linalg::KrylovStatus::not_finite);
  r = linalg::gmres(product(A), identity, std::vector<double>(n, 0.0), x, {});
  REQUIRE(r.status == linalg::KrylovStatus::converged);
  REQUIRE(r.iterations == 0);
  REQUIRE(std::all_of(x.begin(), x.end(), [](double v) { return v == 0; }));
}

namespace {

int reason(const continuation::Summary& s, const std::string& name) {
  for (const auto& [r, c] : s.factorization_reasons)
    if (r == name) return c;
  return 0;
}

// The krylov corrector's path against the direct one's: the same steps (lambda and energies to
// 1e-8 relative), inertia and events, and no more factorisations.
testing::Traced same_path(const assembly::Model& m, scene::PathOptions o, int* direct_factorisations = nullptr) {
  o.linear_solver = scene::LinearSolver::direct;
  const auto direct = testing::trace_all(m, o);
  o.linear_solver = scene::LinearSolver::krylov;
  const auto krylov = testing::trace_all(m, o);
  INFO(direct.summary.full() << "\n" << krylov.summary.full());
  REQUIRE(direct.summary.termination == krylov.summary.termination);
  REQUIRE(direct.steps.size() == krylov.steps.size());
  // Below 1e-12 of the path's largest energy a state stores round-off only (a cascade that broke
  // everything leaves 1e-28): relative agreement means nothing there.
  double largest = 0;
  for (const auto& s : direct.steps) largest = std::max(largest, std::abs(s.energy()));
  for (std::size_t k = 0; k < direct.steps.size(); ++k) {
    const auto &a = direct.steps[k], &b = krylov.steps[k];
    INFO("step " << k << " lambda " << a.lambda << " / " << b.lambda << ", energy " << a.energy() << " / " << b.energy());
    REQUIRE(a.event == b.event);
    REQUIRE(a.negative_eigenvalues == b.negative_eigenvalues);
    REQUIRE(a.broken == b.broken);
    const double scale = std::max({std::abs(a.energy()), std::abs(b.energy()), 1e-4 * largest});
    REQUIRE(std::abs(a.energy() - b.energy()) <= 1e-8 * scale);
    REQUIRE(std::abs(a.lambda - b.lambda) <= 1e-8 * std::max(std::abs(a.lambda), 1e-12));
  }
  REQUIRE(direct.summary.critical.size() == krylov.summary.critical.size());
  for (std::size_t k = 0; k < direct.summary.critical.size(); ++k) {
    const auto &a = direct.summary.critical[k], &b = krylov.summary.critical[k];
    REQUIRE(a.type == b.type);
    REQUIRE(a.before == b.before);
    REQUIRE(a.after == b.after);
    REQUIRE(a.branch == b.branch);
  }
  REQUIRE(krylov.summary.factorizations <= direct.summary.factorizations);
  REQUIRE(krylov.summary.linear_solver == "krylov");
  REQUIRE(krylov.summary.krylov_solves > 0);
  REQUIRE(reason(direct.summary, "newton iteration") > 0);
  REQUIRE(reason(krylov.summary, "newton iteration") == 0);
  if (direct_factorisations) *direct_factorisations = direct.summary.factorizations;
  return krylov;
}

assembly::Model gallery(const std::string& name) {
  return assembly::build_model(scene::load_scene(std::string(LAGRAIN_SOURCE_DIR) + "/gallery/" + name + ".toml"));
}

scene::PathOptions gallery_path(const std::string& name) {
  return scene::load_scene(std::string(LAGRAIN_SOURCE_DIR) + "/gallery/" + name + ".toml").path;
}

}  // namespace

TEST_CASE("TheKrylovCorrectorTracesTheDirectPathOfTheEulerColumn") {
  same_path(gallery("euler-column"), gallery_path("euler-column"));
}

TEST_CASE("TheKrylovCorrectorTracesTheDirectPathThroughBothArchFolds") {
  same_path(gallery("arch-snap"), gallery_path("arch-snap"));
}

TEST_CASE("TheKrylovCorrectorTracesTheDirectPathOfTheRingRollUp") {
  int direct_factorisations = 0;
  const auto t = same_path(gallery("ring-rollup"), gallery_path("ring-rollup"), &direct_factorisations);
  // The chord iteration of an earlier attempt tripled the factorisations here. The direct corrector
  // makes one per iteration (about four a step) and one per state: this makes one per state, and
  // one more on the few steps whose large rotations outrun the old factor.
  REQUIRE(2 * t.summary.factorizations <= direct_factorisations);
}

TEST_CASE("TheKrylovCorrectorTracesTheDirectPathOfAFailureCascade") {
  // The ladder of test_failure.cpp: two rows joined by rungs, one row's weakest pair fails and its
  // load breaks the other row at the same lambda; K_ff changes by a rank-few update each time.
  auto sc = testing::lattice(8, 2);
  sc.failure.stretch = 0.005;
  sc.failure.scatter = {true, false, false, false, 0.1, 9};
  sc.constraints.push_back(testing::constrain(SelectKind::left, {}, 0.0, 0.0, 0.0));
  sc.constraints.push_back(testing::constrain(SelectKind::right, {}, 0.1, 0.0, 0.0));
  scene::PathOptions o;
  o.step = 0.1;
  same_path(assembly::build_model(sc), o);
}

TEST_CASE("LinearSolverKeysHaveTheirDefaultsAndBadValuesNameTheKey") {
  const auto base = std::string("[[constraint]]\nselect = 'left'\nux = 0.0\nuy = 0.0\nrotation = 0.0\n"
                                "[[constraint]]\nselect = 'right'\nux = 1.0\n[path]\n");
  const auto sc = scene::parse_scene(base, "k.toml");
  REQUIRE(sc.path.linear_solver == scene::LinearSolver::krylov);
  REQUIRE(sc.path.krylov_tolerance == 1e-8);
  REQUIRE(sc.path.krylov_max_iterations == 20);
  const auto d = scene::parse_scene(base + "linear_solver = 'direct'\nkrylov_tolerance = 1e-6\nkrylov_max_iterations = 5\n", "k.toml");
  REQUIRE(d.path.linear_solver == scene::LinearSolver::direct);
  REQUIRE(d.path.krylov_tolerance == 1e-6);
  REQUIRE(d.path.krylov_max_iterations == 5);
  REQUIRE_THROWS_WITH(scene::parse_scene(base + "linear_solver = 'lu'\n", "k.toml"), Catch::Contains("linear_solver"));
  REQUIRE_THROWS_WITH(scene::parse_scene(base + "linear_solver = 'factorization'\n", "k.toml"), Catch::Contains("k.toml:10"));
  REQUIRE_THROWS_WITH(scene::parse_scene(base + "krylov_tolerance = 1.0\n", "k.toml"),
                      Catch::Contains("k.toml:10: key 'path.krylov_tolerance'"));
  REQUIRE_THROWS_WITH(scene::parse_scene(base + "krylov_max_iterations = 0\n", "k.toml"),
                      Catch::Contains("k.toml:10: key 'path.krylov_max_iterations'"));
}

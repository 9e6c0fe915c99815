// Branch switching and the bordered tangent on the deep clamped arch of issue 10 (21 grains,
// half-opening 0.5 rad, crown load), against an independent dense pseudo-arclength continuation
// written here: its own Newton, its own bordered solves (Gaussian elimination), its own location
// of folds and bifurcations (bisection on dense inertia), its own switch.
#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <iomanip>
#include <vector>
import lagrain.scene;
import lagrain.assembly;
import lagrain.linalg;
import lagrain.continuation;
import lagrain.testing;

using namespace lagrain;
using Vec = std::vector<double>;

namespace {

scene::Scene deep_arch() {
  auto sc = testing::arch(21, 0.5 / std::sin(0.025));  // 20 chords of 0.05 rad: half-opening 0.5 rad
  scene::Load load;
  load.select.kind = scene::SelectKind::ids;
  load.select.ids = {10};
  load.fy = -1.0;
  sc.loads.push_back(load);
  return sc;
}

// ---- the independent continuation: z = (free unknowns, lambda), Euclidean metric with theta on lambda ----
constexpr double theta = 10;

struct Dense {
  int n = 0;
  Vec a;
  double& operator()(int i, int j) { return a[i * n + j]; }
};

Vec gauss(Dense A, Vec b) {  // partial pivoting
  const int n = A.n;
  for (int k = 0; k < n; ++k) {
    int p = k;
    for (int i = k + 1; i < n; ++i)
      if (std::abs(A(i, k)) > std::abs(A(p, k))) p = i;
    for (int j = 0; j < n; ++j) std::swap(A(k, j), A(p, j));
    std::swap(b[k], b[p]);
    for (int i = k + 1; i < n; ++i) {
      const double f = A(i, k) / A(k, k);
      for (int j = k; j < n; ++j) A(i, j) -= f * A(k, j);
      b[i] -= f * b[k];
    }
  }
  for (int k = n - 1; k >= 0; --k) {
    for (int j = k + 1; j < n; ++j) b[k] -= A(k, j) * b[j];
    b[k] /= A(k, k);
  }
  return b;
}

struct Dense_path {
  const assembly::Model& m;
  int nf;
  Vec r, rl;
  Dense K;
  int negative = 0;
  explicit Dense_path(const assembly::Model& model) : m(model), nf(model.free()) {}

  Vec all(const Vec& z) const {
    Vec u(m.dofs(), 0.0);
    for (int f = 0; f < nf; ++f) u[m.free_dofs[f]] = z[f];
    assembly::apply_prescribed(m, z[nf], u);
    return u;
  }
  void evaluate(const Vec& z) {
    assembly::Assembler as(m);
    assembly::Evaluation ev;
    as.evaluate(all(z), z[nf], true, ev);
    r = ev.residual, rl = ev.dr_dlambda;
    const auto& S = as.matrix();
    K = {nf, Vec(nf * nf, 0.0)};
    for (int j = 0; j < nf; ++j)
      for (int p = S.colptr[j]; p < S.colptr[j + 1]; ++p) K(S.rowind[p], j) = K(j, S.rowind[p]) = S.values[p];
    const auto eig = linalg::dense_eigenvalues(S);
    negative = static_cast<int>(std::count_if(eig.begin(), eig.end(), [](double e) { return e < 0; }));
  }
  double wdot(const Vec& a, const Vec& b) const {
    double s = 0;
    for (int f = 0; f < nf; ++f) s += a[f] * b[f];
    return s + theta * theta * a[nf] * b[nf];
  }
  // The bordered matrix [K, rl; c^T W] at the last evaluation.
  Dense bordered(const Vec& c) {
    Dense B{nf + 1, Vec((nf + 1) * (nf + 1), 0.0)};
    for (int i = 0; i < nf; ++i) {
      for (int j = 0; j < nf; ++j) B(i, j) = K(i, j);
      B(i, nf) = rl[i];
    }
    for (int j = 0; j < nf; ++j) B(nf, j) = c[j];
    B(nf, nf) = theta * theta * c[nf];
    return B;
  }
  Vec tangent(const Vec& z, const Vec& previous) {
    evaluate(z);
    Vec e(nf + 1, 0.0);
    e[nf] = 1;
    Vec t = gauss(bordered(previous), e);
    const double n = std::sqrt(wdot(t, t));
    for (double& c : t) c /= n;
    return t;
  }
  // Newton on r(z) = 0, t.W(z - z0) = h from z0 + h t.
  bool correct(const Vec& z0, const Vec& t, double h, Vec& z) {
    z = z0;
    for (int k = 0; k <= nf; ++k) z[k] += h * t[k];
    for (int it = 0; it < 30; ++it) {
      evaluate(z);
      Vec d(nf + 1);
      for (int k = 0; k <= nf; ++k) d[k] = z[k] - z0[k];
      double rr = 0;
      for (double x : r) rr = std::max(rr, std::abs(x));
      Vec rhs(nf + 1);
      for (int f = 0; f < nf; ++f) rhs[f] = -r[f];
      rhs[nf] = -(wdot(t, d) - h);
      if (rr < 1e-13 && std::abs(rhs[nf]) < 1e-13) return true;
      const Vec dz = gauss(bordered(t), rhs);
      for (int k = 0; k <= nf; ++k) z[k] += dz[k];
    }
    return false;
  }
};

struct Sample {
  Vec z, t;
  int negative;
};

// Pseudo-arclength from (z, t) with step h for `count` steps (orientation follows the path).
std::vector<Sample> follow(Dense_path& p, Sample s, double h, int count) {
  std::vector<Sample> out{s};
  for (int k = 0; k < count; ++k) {
    Vec z;
    REQUIRE(p.correct(out.back().z, out.back().t, h, z));
    const Vec t = p.tangent(z, out.back().t);
    out.push_back({z, t, p.negative});
  }
  return out;
}

// Bisection on the step from sample a: where `side(z, t)` changes from its value at a.
template <class F> Sample bisect(Dense_path& p, const Sample& a, double h, F side) {
  double lo = 0, hi = h;
  Sample best = a;
  const bool at_a = side(a);
  for (int it = 0; it < 60; ++it) {
    const double mid = 0.5 * (lo + hi);
    Vec z;
    REQUIRE(p.correct(a.z, a.t, mid, z));
    Sample s{z, p.tangent(z, a.t), p.negative};
    if (side(s) == at_a) lo = mid, best = s;
    else hi = mid;
  }
  return best;
}

// The null vector of K at z by inverse iteration (K nearly singular there).
Vec null_vector(Dense_path& p, const Vec& z) {
  p.evaluate(z);
  Vec x(p.nf);
  for (int f = 0; f < p.nf; ++f) x[f] = std::sin(0.7 * f + 0.1);
  for (int it = 0; it < 8; ++it) {
    x = gauss(p.K, x);
    double n = 0;
    for (double c : x) n += c * c;
    for (double& c : x) c /= std::sqrt(n);
  }
  return x;
}

double lambda_of(const Sample& s, int nf) { return s.z[nf]; }

// The independent path from the reference state, lambda increasing, in steps h (to past the second fold).
constexpr double h = 0.05;
std::vector<Sample> primary(Dense_path& p, double step) {
  const int nf = p.nf;
  Sample s0{Vec(nf + 1, 0.0), {}, 0};
  Vec up(nf + 1, 0.0);
  up[nf] = 1;
  s0.t = p.tangent(s0.z, up);
  s0.negative = p.negative;
  return follow(p, s0, step, 150);
}

}  // namespace

TEST_CASE("TheSwitchedArchPathIsTheAsymmetricBranchOfADenseIndependentContinuation") {
  const auto m = assembly::build_model(deep_arch());
  const int nf = m.free();
  scene::PathOptions o;
  o.step = 0.01;
  o.lambda_end = 0.3;
  const auto t = testing::trace_all(m, o);
  INFO(t.summary.full());
  REQUIRE(t.summary.ok());
  REQUIRE(testing::first_false_step(m, t.steps, o.tolerance) == "");
  const auto& crit = t.summary.critical;
  REQUIRE(crit.size() >= 3);
  REQUIRE(crit[0].type == continuation::Event::limit);
  REQUIRE(crit[1].type == continuation::Event::bifurcation);
  REQUIRE(crit[1].branch == "switched");
  REQUIRE(crit[1].before == 1);
  REQUIRE(crit[1].after == 2);
  REQUIRE(crit[2].type == continuation::Event::bifurcation);  // where the asymmetric branch meets the symmetric one
  const int from = crit[1].step, to = crit[2].step;

  // 1. The independent path: up to the fold, past it to the bifurcation.
  Dense_path p(m);
  auto path = primary(p, h);
  std::size_t k = 1;
  while (k < path.size() && path[k].t[nf] > 0) ++k;
  REQUIRE(k < path.size());
  const Sample fold = bisect(p, path[k - 1], h, [&](const Sample& s) { return s.t[nf] > 0; });
  INFO(std::setprecision(12) << "fold: lagrain " << crit[0].lambda << " dense " << lambda_of(fold, nf));
  REQUIRE(std::abs(crit[0].lambda - lambda_of(fold, nf)) <= 1e-6 * lambda_of(fold, nf));
  while (k < path.size() && path[k].negative == 1) ++k;
  REQUIRE(path[k].negative == 2);
  const Sample bif = bisect(p, path[k - 1], h, [&](const Sample& s) { return s.negative == 1; });
  INFO(std::setprecision(12) << "bifurcation: lagrain " << crit[1].lambda << " dense " << lambda_of(bif, nf));
  REQUIRE(std::abs(crit[1].lambda - lambda_of(bif, nf)) <= 1e-6 * lambda_of(bif, nf));

  // 2. Its own switch: the null vector, the half lagrain took, the hyperplane through bif + h phi.
  Vec phi = null_vector(p, bif.z);
  phi.push_back(0.0);
  double c = 0;
  for (int f = 0; f < nf; ++f) c += phi[f] * (t.steps[from + 1].u[m.free_dofs[f]] - bif.z[f]);
  if (c < 0)
    for (double& x : phi) x = -x;
  const double n = std::sqrt(p.wdot(phi, phi));
  for (double& x : phi) x /= n;
  Vec z1;
  REQUIRE(p.correct(bif.z, phi, h, z1));
  Sample first{z1, p.tangent(z1, phi), p.negative};
  auto branch = follow(p, first, h, 100);

  // 3. Every lagrain state of the switched branch lies on it: corrected in the dense code onto the
  //    hyperplane through it normal to the nearest sample's tangent, it does not move.
  for (int st = from + 1; st < to; ++st) {
    const auto& s = t.steps[st];
    Vec zl(nf + 1);
    for (int f = 0; f < nf; ++f) zl[f] = s.u[m.free_dofs[f]];
    zl[nf] = s.lambda;
    std::size_t near = 0;
    double best = INFINITY;
    for (std::size_t j = 0; j < branch.size(); ++j) {
      double d = 0;
      for (int q = 0; q <= nf; ++q) d += (branch[j].z[q] - zl[q]) * (branch[j].z[q] - zl[q]);
      if (d < best) best = d, near = j;
    }
    Vec d(nf + 1);
    for (int q = 0; q <= nf; ++q) d[q] = zl[q] - branch[near].z[q];
    Vec zi;
    REQUIRE(p.correct(branch[near].z, branch[near].t, p.wdot(branch[near].t, d), zi));
    double moved = 0;
    for (int q = 0; q < nf; ++q) moved = std::max(moved, std::abs(zi[q] - zl[q]));
    INFO("step " << st << " lambda " << s.lambda << ": moved " << moved << ", asymmetry " << testing::asymmetry(m, s.u));
    REQUIRE(moved <= 1e-6);
    REQUIRE(std::abs(zi[nf] - zl[nf]) <= 1e-6 * zl[nf]);
    REQUIRE(testing::asymmetry(m, s.u) > 1e-3);  // measurably asymmetric
  }

  // 4. Where the branch meets the symmetric path again: the symmetric path's second bifurcation
  //    (inertia 2 -> 1), located in the dense code by bisection on its inertia.
  while (k < path.size() && path[k].negative == 2) ++k;
  REQUIRE(k < path.size());
  REQUIRE(path[k].negative == 1);
  const Sample meet = bisect(p, path[k - 1], h, [&](const Sample& s) { return s.negative == 2; });
  INFO(std::setprecision(12) << "branches meet: lagrain " << crit[2].lambda << " dense " << lambda_of(meet, nf));
  REQUIRE(std::abs(crit[2].lambda - lambda_of(meet, nf)) <= 1e-6 * lambda_of(meet, nf));
  // The located point is on the arriving branch, whose asymmetry goes as the square root of the
  // distance in lambda: 1e-7 in lambda leaves about 1e-5 of it.
  REQUIRE(testing::asymmetry(m, t.steps[to].u) < 1e-4);
  // ... and the path goes on along the symmetric path to lambda_end: symmetric after it.
  REQUIRE(testing::asymmetry(m, t.steps.back().u) < 1e-6);
  REQUIRE(t.steps.back().negative_eigenvalues == 0);
}

TEST_CASE("WithBranchStayTheDeepArchPassesBothFoldsOnItsSymmetricPath") {
  const auto m = assembly::build_model(deep_arch());
  scene::PathOptions o;
  o.step = 0.01;
  o.lambda_end = 0.3;
  o.branch = scene::Branch::stay;
  const auto t = testing::trace_all(m, o);
  REQUIRE(t.summary.ok());
  REQUIRE(testing::first_false_step(m, t.steps, o.tolerance) == "");
  int folds = 0;
  for (const auto& c : t.summary.critical) folds += c.type == continuation::Event::limit;
  REQUIRE(folds == 2);
  for (const auto& s : t.steps) REQUIRE(testing::asymmetry(m, s.u) < 1e-6);
  // Both bifurcations of the symmetric path against the dense code's bisection on its inertia.
  const int nf = m.free();
  Dense_path p(m);
  auto path = primary(p, h);
  std::vector<double> dense;
  for (std::size_t k = 1; k < path.size(); ++k)
    if (path[k].negative != path[k - 1].negative && path[k].t[nf] * path[k - 1].t[nf] > 0) {
      const int was = path[k - 1].negative;
      dense.push_back(lambda_of(bisect(p, path[k - 1], h, [&](const Sample& s) { return s.negative == was; }), nf));
    }
  std::vector<double> found;
  for (const auto& c : t.summary.critical)
    if (c.type == continuation::Event::bifurcation) found.push_back(c.lambda);
  REQUIRE(found.size() == 2);
  REQUIRE(dense.size() >= 2);
  for (int b = 0; b < 2; ++b) {
    INFO(std::setprecision(12) << "bifurcation " << b << ": lagrain " << found[b] << " dense " << dense[b]);
    REQUIRE(std::abs(found[b] - dense[b]) <= 1e-6 * dense[b]);
  }
}

// lagrain.app, `bench --factorizations`: what the factorisation costs in time and in memory per rank,
// CHOLMOD (rank 0, one process) against MUMPS on rank 0 alone and on every rank of the run, on the
// K_ff of a sheared square membrane one Newton step from the reference (as `bench` times it).
module;
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>
module lagrain.app;
import lagrain.io;
import lagrain.scene;
import lagrain.assembly;
import lagrain.linalg;

namespace lagrain::app {

namespace {

using Clock = std::chrono::steady_clock;

std::string per_rank(const std::vector<double>& mib) {
  std::string s;
  for (std::size_t r = 0; r < mib.size(); ++r) s += (r ? " / " : "") + std::to_string(static_cast<long>(std::lround(mib[r])));
  return s;
}

// |A x - b| / |b|: the factorisation solved what it was given.
double relative_residual(const linalg::SymmetricMatrix& A, const std::vector<double>& x, const std::vector<double>& b) {
  std::vector<double> r(b.size());
  A.multiply(x.data(), r.data());
  for (std::size_t i = 0; i < r.size(); ++i) r[i] -= b[i];
  return linalg::norm(r) / linalg::norm(b);
}

}  // namespace

int bench_factorizations(const BenchOptions& o) {
  const linalg::Ranks world = linalg::ranks();
  const int cores = linalg::available_cores();
  // The ranks of one machine share its cores: MUMPS on all of them gets cores / ranks threads each.
  const int shared = std::max(1, cores / world.size);
  if (world.rank > 0) return 0;  // (on_ranks serves on the others)
  const int repeats = std::max(o.repeats, 1);
  std::printf("Factorisation of K_ff, sheared square membrane (one Newton step at lambda = 0.05), %d MPI rank%s, "
              "%d cores here; median of %d factorisations after the first (which includes the analysis)\n",
              world.size, world.size > 1 ? "s" : "", cores, repeats);
  std::printf("peak MiB: resident memory high-water mark of each rank (rank 0 / 1 / ...) from the solver's creation, "
              "model and matrix included on rank 0\n");
  std::printf("%9s %9s %-18s %8s %10s %10s %9s %12s %10s  %s\n", "grains", "unknowns", "solver", "threads", "analyse s",
              "factor s", "solve s", "nnz(L)", "residual", "peak MiB per rank");
  const struct Variant {
    linalg::SolverOptions options;
    bool every_rank;
  } variants[] = {{{linalg::Backend::automatic}, false},
                  {{linalg::Backend::mumps, 1e-15, 1}, false},
                  {{linalg::Backend::mumps, 1e-15, 0}, true}};
  for (int side : o.sides) {
    const auto model = assembly::build_model(sheared(side));
    assembly::Assembler as(model);
    assembly::Evaluation ev;
    std::vector<double> u(model.dofs(), 0.0), du, rhs;
    assembly::apply_prescribed(model, 0.05, u);
    as.evaluate(u, 0.05, true, ev);
    rhs.assign(ev.residual.size(), 0.0);
    for (std::size_t f = 0; f < rhs.size(); ++f) rhs[f] = -ev.residual[f];
    for (const Variant& v : variants) {
      if (v.every_rank && world.size == 1) continue;  // the same as MUMPS on rank 0 alone
      if (v.options.backend == linalg::Backend::mumps && !linalg::mumps_built()) continue;
      const linalg::Threads threads = linalg::use_threads(v.every_rank ? shared : o.threads);
      linalg::peak_mib(true);
      std::vector<double> tf;
      double analyse = 0, solve = 0, residual = 0, nnz = 0;
      {
        linalg::SparseSolver solver(v.options);
        const auto t0 = Clock::now();
        solver.factorize(as.matrix());
        analyse = solver.stats().analyze_seconds;
        tf.push_back(since(t0) - analyse);
        for (int r = 0; r < repeats; ++r) {
          const auto t1 = Clock::now();
          solver.factorize(as.matrix());
          tf.push_back(since(t1));
        }
        if (repeats > 0) tf.erase(tf.begin());
        const auto t2 = Clock::now();
        solver.solve(rhs, du);
        solve = since(t2);
        residual = relative_residual(as.matrix(), du, rhs);
        nnz = solver.stats().factor_nonzeros;
      }
      const std::string name = v.options.backend == linalg::Backend::mumps ? linalg::describe(v.options) : "CHOLMOD";
      std::printf("%9zu %9d %-18s %8d %10.2f %10.3f %9.4f %12.0f %10.1e  %s\n", model.grains.size(), model.free(),
                  name.c_str(), threads.used, analyse, io::median(tf), solve, nnz, residual,
                  per_rank(linalg::peak_mib(false)).c_str());
      std::fflush(stdout);
    }
  }
  double load[3] = {};
  if (std::FILE* f = std::fopen("/proc/loadavg", "r")) {
    if (std::fscanf(f, "%lf %lf %lf", &load[0], &load[1], &load[2]) != 3) load[0] = NAN;
    std::fclose(f);
  }
  std::printf("load average at the end %.2f %.2f %.2f\n", load[0], load[1], load[2]);
  return 0;
}

}  // namespace lagrain::app

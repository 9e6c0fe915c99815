// work-precision at sizes: the peers, each through its own command line on the model of a lagrain run
// folder (bench/peers/): a numpy/scipy Newton of our exact model, and YADE's damped dynamics.
module;
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>
#include <unistd.h>
#include <fmt/format.h>
module lagrain.app;
import lagrain.io;
import lagrain.output;

namespace fs = std::filesystem;

namespace lagrain::app {

namespace {

constexpr const char* python = "/usr/bin/python3";  // Debian's, with python3-scipy (not a pyenv one)

bool on_path(const std::string& name) {
  const char* path = std::getenv("PATH");
  for (std::string dirs = path ? path : ""; !dirs.empty();) {
    const auto colon = dirs.find(':');
    const std::string dir = dirs.substr(0, colon);
    if (!dir.empty() && access((fs::path(dir) / name).c_str(), X_OK) == 0) return true;
    dirs = colon == std::string::npos ? "" : dirs.substr(colon + 1);
  }
  return false;
}

std::string join(const std::vector<double>& v) {
  std::string s;
  for (double x : v) s += (s.empty() ? "" : ",") + output::number(x);
  return s;
}

// The sum of a path.csv column (the peers' iterations).
double column_sum(const fs::path& csv, const std::string& column) {
  const auto table = io::read_csv(csv);
  const std::size_t c = table.column(column);
  double sum = 0;
  for (const auto& row : table.rows) sum += std::stod(row.at(c));
  return sum;
}

}  // namespace

std::string peer_missing(const std::string& peer, const WorkPrecisionOptions& o) {
  if (peer == "scipy") {
    if (!fs::exists(fs::path(o.peers_dir) / "scipy_newton.py"))
      return fmt::format("peer scipy: {} not found (--peers-dir)", (fs::path(o.peers_dir) / "scipy_newton.py").string());
    if (std::system(fmt::format("{} -c 'import numpy, scipy.sparse.linalg' > /dev/null 2>&1", python).c_str()) != 0)
      return "peer scipy is missing: /usr/bin/python3 cannot import scipy (install it: tools/setup --peers scipy, "
             "or apt-get install python3-scipy)";
    return "";
  }
  if (peer == "yade") {
    if (!fs::exists(fs::path(o.peers_dir) / "yade_relax.py"))
      return fmt::format("peer yade: {} not found (--peers-dir)", (fs::path(o.peers_dir) / "yade_relax.py").string());
    if (!on_path("yade"))
      return "peer yade is missing: no `yade` on PATH (install it: tools/setup --peers yade, or apt-get install yade)";
    return "";
  }
  throw InvalidInput(fmt::format("--peers: unknown peer '{}' (scipy, yade)", peer));
}

std::vector<TimedRun> run_scipy(const WorkPrecisionOptions& o, const fs::path& model_run, const fs::path& work,
                                const std::vector<double>& lambdas) {
  std::vector<TimedRun> out;
  for (const double tol : {1e-2, 1e-4, 1e-6, 1e-8, 1e-10}) {
    const fs::path dir = work / fmt::format("scipy_tolerance-{:g}", tol);
    fs::create_directories(dir);
    const std::vector<std::string> argv{python, (fs::path(o.peers_dir) / "scipy_newton.py").string(), model_run.string(),
                                        "--out", dir.string(), "--lambdas", join(lambdas), "--tolerance",
                                        output::number(tol)};
    std::vector<double> times;
    for (int r = 0; r < o.repeats; ++r) {
      const auto p = run_process(argv, dir / "log.txt", 1);
      if (p.status != 0)
        throw std::runtime_error(fmt::format("scipy_newton at tolerance {:g} exited with {}: see {}", tol, p.status,
                                             (dir / "log.txt").string()));
      times.push_back(p.seconds);
      if (p.seconds >= repeat_below_seconds) break;
    }
    out.push_back({"scipy_tolerance", tol, io::median(times), column_sum(dir / "path.csv", "iterations"),
                   dir / "states" / (output::step_name(static_cast<int>(lambdas.size())) + ".csv")});
    if (out.back().seconds > o.budget) break;
  }
  return out;
}

std::vector<TimedRun> run_yade(const WorkPrecisionOptions& o, const fs::path& model_run, const fs::path& work) {
  const std::vector<double> thresholds{1e-2, 1e-3, 1e-4, 1e-5, 1e-6};
  const fs::path dir = work / "yade";
  // Per threshold: the seconds of each repetition, from the fork to YADE's own timestamp at it.
  std::map<int, std::vector<double>> seconds;
  std::map<int, double> iterations;
  for (int r = 0; r < o.repeats; ++r) {
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::vector<std::string> argv{"yade", "-n", "-x", fmt::format("-j{}", o.threads),
                                        (fs::path(o.peers_dir) / "yade_relax.py").string(), model_run.string(),
                                        dir.string(), join(thresholds), "200", "0.4", output::number(o.yade_seconds)};
    const auto p = run_process(argv, dir / "log.txt", o.threads);
    if (p.status != 0 || !fs::exists(dir / "yade.csv"))
      throw std::runtime_error(fmt::format("yade exited with {}: see {}", p.status, (dir / "log.txt").string()));
    const auto table = io::read_csv(dir / "yade.csv");
    const std::size_t epoch = table.column("epoch"), its = table.column("iterations");
    for (std::size_t k = 0; k < table.rows.size(); ++k) {
      seconds[static_cast<int>(k)].push_back(std::stod(table.rows[k].at(epoch)) - p.started_epoch);
      iterations[static_cast<int>(k)] = std::stod(table.rows[k].at(its));
    }
    if (p.seconds >= repeat_below_seconds) break;
  }
  std::vector<TimedRun> out;
  for (const auto& [k, times] : seconds)
    out.push_back({"yade_unbalanced", thresholds[k], io::median(times), iterations[k],
                   dir / "states" / fmt::format("threshold-{}.csv", k)});
  return out;
}

}  // namespace lagrain::app

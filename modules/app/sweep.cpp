// `lagrain sweep`: a parameter study. The cartesian product of --set values over a template scene,
// each combination an ordinary run folder written by a child process of this program (one thread
// each), N at a time; DIR/sweep.csv one row per finished run, rewritten atomically after each, so a
// killed sweep resumes (--resume) where it stopped; DIR/sweep.png one column against one parameter.
module;
#include <fcntl.h>
#include <sched.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>
#include <algorithm>
#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <utility>
#include <vector>
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <toml++/toml.h>
module lagrain.app;
import lagrain.scene;
import lagrain.output;
import lagrain.io;

namespace fs = std::filesystem;

namespace lagrain::app {

namespace {

using Clock = std::chrono::steady_clock;

struct Combination {
  std::string name;                  // folder name under DIR
  std::vector<std::string> values;   // one per --set key, as given
};

// "V1,V2,..." or an integer range "A..B" (inclusive, either direction).
std::vector<std::string> expand_values(const std::string& key, const std::string& list) {
  const auto dots = list.find("..");
  if (dots != std::string::npos) {
    long a = 0, b = 0;
    char tail = 0;
    if (std::sscanf(list.c_str(), "%ld..%ld%c", &a, &b, &tail) != 2)
      throw InvalidInput(fmt::format("--set {}={}: a range is two integers A..B", key, list));
    std::vector<std::string> out;
    for (long v = a;; v += a <= b ? 1 : -1) {
      out.push_back(std::to_string(v));
      if (v == b) break;
    }
    return out;
  }
  auto out = split_cells(list, ',');
  for (const auto& v : out)
    if (v.empty()) throw InvalidInput(fmt::format("--set {}={}: an empty value", key, list));
  return out;
}

// A value as the scene file would spell it: a TOML literal (number, boolean, array, quoted string),
// or else a bare word taken as a string (path.method=newton).
toml::table value_table(const std::string& v) {
  try {
    return toml::parse("v = " + v);
  } catch (const toml::parse_error&) {
    toml::table t;
    t.insert("v", v);
    return t;
  }
}

// The template with KEY (dotted: a.b.c, tables created as needed) set to V.
void set_key(toml::table& root, const std::string& key, const std::string& value) {
  const auto parts = split_cells(key, '.');
  toml::table* t = &root;
  for (std::size_t k = 0; k + 1 < parts.size(); ++k) {
    if (parts[k].empty()) throw InvalidInput(fmt::format("--set {}: an empty key component", key));
    toml::node* n = t->get(parts[k]);
    if (!n) n = &t->insert_or_assign(parts[k], toml::table{}).first->second;
    if (!n->is_table())
      throw InvalidInput(fmt::format("--set {}: '{}' is not a table of the scene (arrays of tables such as "
                                     "[[constraint]] cannot be swept)", key, parts[k]));
    t = n->as_table();
  }
  if (parts.back().empty()) throw InvalidInput(fmt::format("--set {}: an empty key component", key));
  const auto parsed = value_table(value);
  t->insert_or_assign(parts.back(), *parsed.get("v"));
}

// Folder names from the parameters: "c-0.3_seed-4" (the last key component, or the whole key
// when two keys end alike); characters other than [A-Za-z0-9.+-] become '_'.
std::string folder_name(const std::vector<std::string>& keys, const std::vector<std::string>& values) {
  std::string name;
  for (std::size_t k = 0; k < keys.size(); ++k) {
    std::string label = keys[k].substr(keys[k].rfind('.') + 1);
    for (std::size_t j = 0; j < keys.size(); ++j)
      if (j != k && keys[j].substr(keys[j].rfind('.') + 1) == label) label = keys[k];
    std::string part = label + "-" + values[k];
    for (char& c : part)
      if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '+' && c != '-') c = '_';
    name += (name.empty() ? "" : "_") + part;
  }
  return name.empty() ? "run" : name;
}

std::vector<Combination> combinations(const std::vector<std::string>& keys,
                                      const std::vector<std::vector<std::string>>& values) {
  std::vector<Combination> out{{"", {}}};
  for (const auto& list : values) {  // the last key varies fastest
    std::vector<Combination> next;
    for (const auto& c : out)
      for (const auto& v : list) {
        auto d = c;
        d.values.push_back(v);
        next.push_back(std::move(d));
      }
    out = std::move(next);
  }
  for (auto& c : out) c.name = folder_name(keys, c.values);
  return out;
}

int default_jobs() {
  cpu_set_t set;
  if (sched_getaffinity(0, sizeof set, &set) == 0) return std::max(1, CPU_COUNT(&set));
  return std::max(1L, sysconf(_SC_NPROCESSORS_ONLN));
}

// `program run SCENE --out DIR [--resume]`, one thread, stdout and stderr into LOG; returns the
// child's pid. The child dies with the sweep (a killed sweep leaves no run going on unseen).
// Everything the child needs is prepared before fork: after it, only async-signal-safe calls.
pid_t launch(const std::string& program, const fs::path& scene_file, const fs::path& dir, const fs::path& log,
             bool resume) {
  std::vector<std::string> env{"OMP_NUM_THREADS=1", "OPENBLAS_NUM_THREADS=1"};
  for (char** e = environ; *e; ++e)
    if (std::strncmp(*e, "OMP_NUM_THREADS=", 16) != 0 && std::strncmp(*e, "OPENBLAS_NUM_THREADS=", 21) != 0)
      env.emplace_back(*e);
  std::vector<char*> envp;
  for (auto& e : env) envp.push_back(e.data());
  envp.push_back(nullptr);
  std::string s = scene_file.string(), d = dir.string(), prog = program, cmd = "run", out = "--out", res = "--resume";
  char* argv[] = {prog.data(), cmd.data(), s.data(), out.data(), d.data(), resume ? res.data() : nullptr, nullptr};
  const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_CLOEXEC | (resume ? O_APPEND : O_TRUNC), 0644);
  if (fd < 0) return -1;
  std::fflush(nullptr);  // nothing buffered is written twice
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid == 0) {
    if (prctl(PR_SET_PDEATHSIG, SIGKILL) != 0 || getppid() != parent) _exit(127);
    dup2(fd, STDOUT_FILENO), dup2(fd, STDERR_FILENO);
    execve(prog.c_str(), argv, envp.data());
    _exit(127);
  }
  close(fd);
  return pid;
}

volatile sig_atomic_t sweep_interrupted = 0;
extern "C" void on_sweep_stop(int) { sweep_interrupted = 1; }  // SIGINT or SIGTERM

}  // namespace

int sweep(const SweepOptions& o) {
  // 1. Every combination's scene is written and checked by the scene reader before anything runs.
  std::vector<std::string> keys;
  std::vector<std::vector<std::string>> values;
  std::vector<Combination> runs;
  toml::table base;
  const fs::path dir = o.out_dir;
  std::string chart_y, chart_x;
  try {
    if (o.sets.empty()) throw InvalidInput("sweep: at least one --set KEY=V1,V2,...");
    for (const auto& s : o.sets) {
      const auto eq = s.find('=');
      if (eq == std::string::npos || eq == 0) throw InvalidInput(fmt::format("--set {}: expected KEY=V1,V2,...", s));
      const std::string key = s.substr(0, eq);
      if (std::find(keys.begin(), keys.end(), key) != keys.end())
        throw InvalidInput(fmt::format("--set {}: the key is set twice", key));
      keys.push_back(key);
      values.push_back(expand_values(key, s.substr(eq + 1)));
    }
    if (!o.chart.empty()) {
      const auto colon = o.chart.find(':');
      chart_y = o.chart.substr(0, colon), chart_x = colon == std::string::npos ? "" : o.chart.substr(colon + 1);
      if (std::find(sweep_columns.begin(), sweep_columns.end(), chart_y) == sweep_columns.end() ||
          std::find(keys.begin(), keys.end(), chart_x) == keys.end())
        throw InvalidInput(fmt::format("--chart {}: expected Y:X, Y one of the sweep.csv columns {} and X a --set key",
                                       o.chart, fmt::join(sweep_columns, ", ")));
    }
    std::error_code ec;
    if (!fs::is_regular_file(o.template_file, ec)) throw InvalidInput(fmt::format("{}: no such file", o.template_file));
    try {
      base = toml::parse_file(o.template_file);
    } catch (const toml::parse_error& e) {
      throw InvalidInput(fmt::format("{}:{}: {}", o.template_file, e.source().begin.line, e.description()));
    }
    // A packing file named relative to the template stays that file from DIR/scenes/.
    if (auto* f = base["grains"]["file"].as_string(); f && fs::path(f->get()).is_relative())
      *f = (fs::absolute(o.template_file).parent_path() / f->get()).lexically_normal().string();
    runs = combinations(keys, values);
    for (std::size_t r = 0; r < runs.size(); ++r)
      for (std::size_t q = 0; q < r; ++q)
        if (runs[q].name == runs[r].name) throw InvalidInput(fmt::format("sweep: two runs would be named {}", runs[r].name));
  } catch (const InvalidInput& e) {
    error_line(e.what());
    return 2;
  } catch (const std::exception& e) {
    error_line(fmt::format("{}: {}", o.template_file, e.what()));
    return 2;
  }
  std::vector<std::string> texts;
  for (const auto& c : runs) {
    toml::table t = base;
    try {
      for (std::size_t k = 0; k < keys.size(); ++k) set_key(t, keys[k], c.values[k]);
      std::ostringstream text;
      text << "# " << fs::path(o.template_file).filename().string() << " with";
      for (std::size_t k = 0; k < keys.size(); ++k) text << " " << keys[k] << "=" << c.values[k];
      text << " (lagrain sweep)\n" << t << "\n";
      texts.push_back(text.str());
      scene::parse_scene(texts.back(), dir / "scenes" / (c.name + ".toml"));
    } catch (const std::exception& e) {
      std::string set;
      for (std::size_t k = 0; k < keys.size(); ++k) set += fmt::format(" {}={}", keys[k], c.values[k]);
      error_line(fmt::format("sweep:{}: {}", set, e.what()));
      return 2;
    }
  }

  // 2. Earlier results (--resume): rows of runs of the same combination are kept and not run again.
  std::vector<std::string> header{"run"};
  header.insert(header.end(), keys.begin(), keys.end());
  header.insert(header.end(), sweep_columns.begin(), sweep_columns.end());
  const std::string header_line = fmt::format("{}", fmt::join(header, ","));
  std::map<std::string, std::string> rows;  // run name -> its row
  io::FolderLock lock;  // held to the end: one sweep per folder (its runs lock their own)
  if (const int status = lock_folder(dir, lock)) return status;
  try {
    fs::create_directories(dir / "scenes");
    fs::create_directories(dir / "logs");
    if (o.resume && fs::exists(dir / "sweep.csv")) {
      std::ifstream in(dir / "sweep.csv");
      std::string line;
      std::getline(in, line);
      if (line != header_line) {
        error_line(fmt::format("--resume: {} is a sweep over other keys (header {})", (dir / "sweep.csv").string(), line));
        return 2;
      }
      while (std::getline(in, line)) rows[line.substr(0, line.find(','))] = line;
    }
    for (std::size_t r = 0; r < runs.size(); ++r)
      if (!rows.count(runs[r].name)) output::write_atomic(dir / "scenes" / (runs[r].name + ".toml"), texts[r]);
  } catch (const std::exception& e) {
    error_line(e.what());
    return 1;
  }
  const auto write_csv = [&] {
    std::string csv = header_line + "\n";
    for (const auto& c : runs)
      if (rows.count(c.name)) csv += rows[c.name] + "\n";
    output::write_atomic(dir / "sweep.csv", csv);
  };

  // 3. Run what is left, N child processes at a time.
  const int jobs = o.jobs > 0 ? o.jobs : default_jobs();
  const bool tty = !o.quiet && isatty(STDERR_FILENO);
  std::vector<std::size_t> pending;
  for (std::size_t r = 0; r < runs.size(); ++r)
    if (!rows.count(runs[r].name)) pending.push_back(r);
  const std::size_t skipped = runs.size() - pending.size();
  std::map<pid_t, std::pair<std::size_t, Clock::time_point>> running;
  int done = 0, failed = 0;
  double run_seconds = 0;
  const auto t0 = Clock::now();
  sweep_interrupted = 0;
  struct sigaction sa{}, old_sa{}, old_term{};
  sa.sa_handler = on_sweep_stop;
  sigaction(SIGINT, &sa, &old_sa);
  sigaction(SIGTERM, &sa, &old_term);
  const auto restore = [&] { sigaction(SIGINT, &old_sa, nullptr), sigaction(SIGTERM, &old_term, nullptr); };
  bool passed_on = false;  // the stop has been sent to the running children
  std::size_t next = 0;
  std::vector<char> resumed(runs.size(), 0);  // 1: run with --resume, 2: that failed, run afresh
  try {
    while (next < pending.size() || !running.empty()) {
      while (!sweep_interrupted && next < pending.size() && static_cast<int>(running.size()) < jobs) {
        const std::size_t r = pending[next++];
        const auto& c = runs[r];
        // A run killed with the sweep goes on from its checkpoint (the same bytes as a whole run).
        if (o.resume && !resumed[r] && fs::exists(dir / c.name / "checkpoint.bin")) resumed[r] = 1;
        const pid_t pid = launch(o.program, dir / "scenes" / (c.name + ".toml"), dir / c.name,
                                 dir / "logs" / (c.name + ".log"), resumed[r] == 1);
        if (pid < 0) throw std::runtime_error("sweep: cannot start a child process");
        running[pid] = {r, Clock::now()};
      }
      if (running.empty()) break;
      // Ctrl-C reaches the whole process group, a SIGTERM only the sweep: its runs stop too, and resume.
      if (sweep_interrupted && !std::exchange(passed_on, true))
        for (const auto& [child, _] : running) kill(child, SIGTERM);
      int status = 0;
      const pid_t pid = waitpid(-1, &status, 0);
      if (pid < 0) {
        if (errno == EINTR) continue;
        throw std::runtime_error("sweep: waitpid failed");
      }
      const auto it = running.find(pid);
      if (it == running.end()) continue;
      const auto [r, started] = it->second;
      running.erase(it);
      const double secs = std::chrono::duration<double>(Clock::now() - started).count();
      const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      if (sweep_interrupted && code != 0) continue;  // stopped by Ctrl-C: run again on --resume
      if (code == 2 && resumed[r] == 1) {  // its folder could not be taken up: from the start
        resumed[r] = 2;
        pending.push_back(r);
        continue;
      }
      const auto& c = runs[r];
      std::vector<std::string> row{c.name};
      row.insert(row.end(), c.values.begin(), c.values.end());
      const auto res = sweep_results(dir / c.name, code, secs);
      row.insert(row.end(), res.begin(), res.end());
      rows[c.name] = fmt::format("{}", fmt::join(row, ","));
      write_csv();
      ++done, failed += code != 0, run_seconds += secs;
      if (tty)
        std::fprintf(stderr, "\r  sweep: %zu/%zu runs done, %d not reaching lambda_end, %zu running, %.0f s   ",
                     skipped + done, runs.size(), failed, running.size(),
                     std::chrono::duration<double>(Clock::now() - t0).count());
    }
  } catch (const std::exception& e) {
    restore();
    for (const auto& [pid, _] : running) kill(pid, SIGINT), waitpid(pid, nullptr, 0);
    error_line(e.what());
    return 1;
  }
  restore();
  if (tty) std::fprintf(stderr, "\n");
  write_csv();
  const double wall = std::chrono::duration<double>(Clock::now() - t0).count();

  // 4. The chart: Y against X, one curve per combination of the other parameters.
  if (!chart_y.empty()) {
    const std::size_t xk = std::find(keys.begin(), keys.end(), chart_x) - keys.begin();
    const std::size_t yc = 1 + keys.size() + (std::find(sweep_columns.begin(), sweep_columns.end(), chart_y) - sweep_columns.begin());
    std::vector<SweepPoint> points;
    for (const auto& c : runs) {
      if (!rows.count(c.name)) continue;
      std::string others;
      for (std::size_t k = 0; k < keys.size(); ++k)
        if (k != xk) others += fmt::format("{}{} = {}", others.empty() ? "" : ", ", keys[k], c.values[k]);
      const std::size_t pos = std::find(values[xk].begin(), values[xk].end(), c.values[xk]) - values[xk].begin();
      char* end = nullptr;
      const double x = std::strtod(c.values[xk].c_str(), &end);
      points.push_back({others, end && *end == 0 ? x : double(pos), split_cells(rows[c.name], ',')[yc]});
    }
    try {
      sweep_chart(dir / "sweep.png", fmt::format("{} against {} ({})", chart_y, chart_x, fs::path(o.template_file).filename().string()),
                  chart_x, chart_y, points);
    } catch (const std::exception& e) {
      error_line(e.what());
      return 1;
    }
  }
  if (!o.quiet)
    std::printf("sweep: %zu runs (%zu already done), %d not reaching lambda_end; %.2f s wall, %.2f s summed over "
                "runs, %d jobs; %s\n", runs.size(), skipped, failed, wall, run_seconds, jobs,
                (dir / "sweep.csv").c_str());
  if (sweep_interrupted) {
    error_line("sweep: stopped (Ctrl-C or SIGTERM); --resume goes on");
    return 1;
  }
  return failed ? 1 : 0;
}

}  // namespace lagrain::app

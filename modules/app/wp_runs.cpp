// work-precision at sizes: what every method's run shares. A run is a whole child process, timed from
// before its fork to its end; its final state is measured under our exact model (lagrain.assembly), the
// same way whoever computed it: lagrain, a scipy Newton or YADE.
module;
#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <fcntl.h>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.assembly;
import lagrain.output;

namespace fs = std::filesystem;

namespace lagrain::app {

std::string shear_scene(const std::string& title, int nx, int ny, double shift, const std::string& path_keys) {
  return fmt::format(
      "title = \"{}\"\n[grains]\nlattice = \"square\"\nnx = {}\nny = {}\nradius = 0.5\n"
      "[interactions]\na = 1.0\nb = 0.1\nc = 0.5\n"
      "[[constraint]]\nselect = \"bottom\"\nux = 0.0\nuy = 0.0\nrotation = 0.0\n"
      "[[constraint]]\nselect = \"top\"\nux = {}\nuy = 0.0\nrotation = 0.0\n"
      "[path]\n{}[render]\nframes = false\n",
      title, nx, ny, output::number(shift), path_keys);
}

ProcessResult run_process(const std::vector<std::string>& args, const fs::path& log, int threads) {
  // Every thread count a child could read, set to ours (OpenMP of YADE, BLAS of numpy); 0: as they are.
  const std::string t = std::to_string(threads);
  std::vector<std::string> env;
  if (threads > 0) env = {"OMP_NUM_THREADS=" + t, "OPENBLAS_NUM_THREADS=" + t, "MKL_NUM_THREADS=" + t};
  for (char** e = environ; *e; ++e)
    if (threads == 0 || (std::strncmp(*e, "OMP_NUM_THREADS=", 16) && std::strncmp(*e, "OPENBLAS_NUM_THREADS=", 21) &&
                         std::strncmp(*e, "MKL_NUM_THREADS=", 16)))
      env.emplace_back(*e);
  std::vector<char*> envp, argv;
  for (auto& e : env) envp.push_back(e.data());
  envp.push_back(nullptr);
  std::vector<std::string> a = args;
  for (auto& s : a) argv.push_back(s.data());
  argv.push_back(nullptr);
  const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error(fmt::format("cannot write {}", log.string()));
  std::fflush(nullptr);  // nothing buffered is written twice
  ProcessResult r;
  r.started_epoch = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid == 0) {
    // The child dies with us: a killed benchmark leaves no run going on unseen.
    if (prctl(PR_SET_PDEATHSIG, SIGKILL) != 0 || getppid() != parent) _exit(127);
    dup2(fd, STDOUT_FILENO), dup2(fd, STDERR_FILENO);
    execvpe(argv[0], argv.data(), envp.data());
    _exit(127);
  }
  close(fd);
  if (pid < 0) throw std::runtime_error("fork failed");
  int status = 0;
  while (waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) throw std::runtime_error("waitpid failed");
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.status = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return r;
}

std::vector<double> read_unknowns(const fs::path& state_csv, const assembly::Model& model) {
  const auto st = output::read_state(state_csv);
  if (st.x.size() != model.grains.size())
    throw std::runtime_error(
        fmt::format("{}: {} grains, the model has {}", state_csv.string(), st.x.size(), model.grains.size()));
  std::vector<double> u(model.dofs());
  for (std::size_t k = 0; k < model.grains.size(); ++k)
    u[3 * k] = st.x[k] - model.grains[k].x, u[3 * k + 1] = st.y[k] - model.grains[k].y, u[3 * k + 2] = st.rotation[k];
  return u;
}

StateError state_error(const assembly::Model& model, const std::vector<double>& u, double lambda,
                       const std::vector<double>& u_ref, double reaction_ref) {
  StateError e;
  // The prescribed components as the model says (a peer's round-off there is not its error).
  std::vector<double> x = u;
  assembly::apply_prescribed(model, lambda, x);
  assembly::Assembler assembler(model);
  assembly::Evaluation ev;
  assembler.evaluate(x, lambda, false, ev);
  e.residual = ev.relative_residual();
  e.reaction_value = ev.reaction;
  e.reaction = std::abs(ev.reaction - reaction_ref) / std::abs(reaction_ref);
  e.contacts = ev.contacts;
  double worst = 0, scale = 0;
  for (std::size_t k = 0; k < model.grains.size(); ++k) {
    worst = std::max(worst, std::hypot(u[3 * k] - u_ref[3 * k], u[3 * k + 1] - u_ref[3 * k + 1]));
    scale = std::max(scale, std::hypot(u_ref[3 * k], u_ref[3 * k + 1]));
    e.rotation = std::max(e.rotation, std::abs(u[3 * k + 2] - u_ref[3 * k + 2]));
  }
  e.displacement = worst / scale;
  return e;
}

}  // namespace lagrain::app

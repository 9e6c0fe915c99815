module;
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string_view>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>
#include <fmt/format.h>
module lagrain.output;

namespace fs = std::filesystem;

namespace lagrain::output {

void write_atomic(const fs::path& file, const std::string& text) {
  const fs::path tmp = file.string() + ".tmp";
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw std::runtime_error(fmt::format("cannot write {}: {}", tmp.string(), std::strerror(errno)));
  const bool written = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  const int err = errno;
  if (std::fclose(f) != 0 || !written) {
    std::remove(tmp.c_str());
    throw std::runtime_error(fmt::format("cannot write {}: {}", tmp.string(), std::strerror(written ? errno : err)));
  }
  std::error_code ec;
  fs::rename(tmp, file, ec);
  if (ec) throw std::runtime_error(fmt::format("cannot rename {} to {}: {}", tmp.string(), file.string(), ec.message()));
}

std::string number(double v) { return fmt::format("{:.17g}", v); }

std::string step_name(int step) { return fmt::format("step-{:05d}", step); }

RunWriter::RunWriter(const fs::path& dir, const assembly::Model& model, const std::string& scene_text)
    : dir_(dir), model_(model) {
  std::error_code ec;
  for (const char* sub : {"model", "states", "frames"}) {
    fs::create_directories(dir / sub, ec);
    if (ec) throw std::runtime_error(fmt::format("cannot create {}: {}", (dir / sub).string(), ec.message()));
  }
  // States and frames of an earlier run in the same folder would be mistaken for this one's.
  for (const char* sub : {"states", "frames"})
    for (const auto& e : fs::directory_iterator(dir / sub, ec))
      if (e.path().filename().string().rfind("step-", 0) == 0) fs::remove(e.path(), ec);
  for (const auto& e : fs::directory_iterator(dir / "vtk", ec))  // VTK files of an earlier run, if any
    if (e.path().extension() == ".vtp" || e.path().extension() == ".pvd") fs::remove(e.path(), ec);

  std::string g = "grain,x,y,radius\n";
  for (std::size_t k = 0; k < model.grains.size(); ++k)
    g += fmt::format("{},{},{},{}\n", k, number(model.grains[k].x), number(model.grains[k].y),
                     number(model.grains[k].radius));
  write_atomic(dir / "model" / "grains.csv", g);

  // Failure thresholds follow the constants (inf: the criterion is off).
  std::string p = "pair,i,j,a,b,c,stretch_limit,slide_limit,bend_limit,energy_limit\n";
  for (std::size_t q = 0; q < model.pairs.size(); ++q) {
    const assembly::PairLimits l = model.limits.empty() ? assembly::PairLimits{} : model.limits[q];
    p += fmt::format("{},{},{},{},{},{},{},{},{},{}\n", q, model.pairs[q].i, model.pairs[q].j,
                     number(model.constants[q].a), number(model.constants[q].b), number(model.constants[q].c),
                     number(l.stretch), number(l.slide), number(l.bend), number(l.energy));
  }
  write_atomic(dir / "model" / "pairs.csv", p);

  std::string c = "grain,component,value\n";
  for (std::size_t q = 0; q < model.prescribed_dofs.size(); ++q)
    c += fmt::format("{},{},{}\n", model.prescribed_dofs[q] / 3, assembly::component_name(model.prescribed_dofs[q] % 3),
                     number(model.ubar[q]));
  write_atomic(dir / "model" / "constraints.csv", c);

  std::string l = "grain,component,value\n";
  for (int d = 0; d < model.dofs(); ++d)
    if (model.load[d] != 0.0)
      l += fmt::format("{},{},{}\n", d / 3, assembly::component_name(d % 3), number(model.load[d]));
  write_atomic(dir / "model" / "loads.csv", l);
  write_atomic(dir / "scene.toml", scene_text);

  path_csv_ = "step,lambda,energy,stretch,bend,slide,reaction,iterations,residual,negative_eigenvalues,event,"
              "load_displacement\n";
  write_atomic(dir / "path.csv", path_csv_);
  broken_csv_ = "pair,step,lambda,criterion\n";
  write_atomic(dir / "model" / "broken.csv", broken_csv_);
}

void RunWriter::add(const continuation::Step& s) {
  std::string st = "grain,x,y,rotation\n";
  st.reserve(st.size() + model_.grains.size() * 64);
  for (std::size_t k = 0; k < model_.grains.size(); ++k)
    fmt::format_to(std::back_inserter(st), "{},{:.17g},{:.17g},{:.17g}\n", k, model_.grains[k].x + s.u[3 * k],
                   model_.grains[k].y + s.u[3 * k + 1], s.u[3 * k + 2]);
  write_atomic(dir_ / "states" / (step_name(s.step) + ".csv"), st);
  path_csv_ += fmt::format("{},{},{},{},{},{},{},{},{},{},{},{}\n", s.step, number(s.lambda), number(s.energy()),
                           number(s.stretch), number(s.bend), number(s.slide), number(s.reaction), s.iterations,
                           number(s.residual), s.negative_eigenvalues, continuation::event_name(s.event),
                           number(s.load_displacement));
  write_atomic(dir_ / "path.csv", path_csv_);
  if (!s.broken.empty()) {
    for (std::size_t k = 0; k < s.broken.size(); ++k)
      broken_csv_ += fmt::format("{},{},{},{}\n", s.broken[k], s.step, number(s.lambda), s.criteria[k]);
    write_atomic(dir_ / "model" / "broken.csv", broken_csv_);
  }
}

void RunWriter::finish(const continuation::Summary& summary) { write_atomic(dir_ / "summary.txt", summary.full()); }

namespace {

// Rows of a CSV text whose first column (a step number) is below `from`, header kept.
std::string rows_before(const std::string& text, int from, int column) {
  std::istringstream in(text);
  std::string line, out;
  std::getline(in, line);
  out = line + "\n";
  while (std::getline(in, line)) {
    std::istringstream cells(line);
    std::string cell;
    for (int c = 0; c <= column; ++c) std::getline(cells, cell, ',');
    if (std::stol(cell) < from) out += line + "\n";
  }
  return out;
}

// The checkpoint file: this magic, then the path state's own versioned serialisation.
constexpr std::uint64_t checkpoint_magic = 0x31504b43474c;  // "LGCKP1"

}  // namespace

std::string read_all(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw std::runtime_error(fmt::format("cannot read {}", file.string()));
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void RunWriter::checkpoint(const continuation::Checkpoint& c) {
  std::string bytes(reinterpret_cast<const char*>(&checkpoint_magic), sizeof checkpoint_magic);
  write_atomic(dir_ / "checkpoint.bin", bytes + continuation::serialize(c));
}

continuation::Checkpoint read_checkpoint(const fs::path& file) {
  const std::string bytes = read_all(file);
  std::uint64_t magic = 0;
  if (bytes.size() >= sizeof magic) std::memcpy(&magic, bytes.data(), sizeof magic);
  if (magic != checkpoint_magic) throw std::runtime_error(fmt::format("{}: not a lagrain checkpoint", file.string()));
  try {
    return continuation::deserialize(std::string_view(bytes).substr(sizeof magic));
  } catch (const std::runtime_error& e) {
    throw std::runtime_error(fmt::format("{}: {}", file.string(), e.what()));
  }
}

RunWriter::RunWriter(const fs::path& dir, const assembly::Model& model, int from) : dir_(dir), model_(model) {
  path_csv_ = rows_before(read_all(dir / "path.csv"), from, 0);
  broken_csv_ = rows_before(read_all(dir / "model" / "broken.csv"), from, 1);
  write_atomic(dir / "path.csv", path_csv_);
  write_atomic(dir / "model" / "broken.csv", broken_csv_);
}

State read_state(const fs::path& file) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error(fmt::format("cannot read {}", file.string()));
  State s;
  std::string line;
  std::getline(in, line);  // header
  int row = 1;
  while (std::getline(in, line)) {
    ++row;
    long k;
    double x, y, r;
    if (std::sscanf(line.c_str(), "%ld,%lf,%lf,%lf", &k, &x, &y, &r) != 4)
      throw std::runtime_error(fmt::format("{}:{}: expected grain,x,y,rotation", file.string(), row));
    s.x.push_back(x);
    s.y.push_back(y);
    s.rotation.push_back(r);
  }
  return s;
}

}  // namespace lagrain::output

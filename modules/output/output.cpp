module;
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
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
              "load_displacement,contacts,contact\n";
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
  path_csv_ += fmt::format("{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n", s.step, number(s.lambda), number(s.energy()),
                           number(s.stretch), number(s.bend), number(s.slide), number(s.reaction), s.iterations,
                           number(s.residual), s.negative_eigenvalues, continuation::event_name(s.event),
                           number(s.load_displacement), s.contacts, number(s.contact));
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

// Little helpers for the checkpoint's binary layout: sizes as 64-bit, values as their bytes.
struct Out {
  std::string bytes;
  template <class T> void put(const T& v) { bytes.append(reinterpret_cast<const char*>(&v), sizeof v); }
  template <class T> void put(const std::vector<T>& v) {
    put(static_cast<std::uint64_t>(v.size()));
    if (!v.empty()) bytes.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));  // data() may be null
  }
  void put(const std::string& s) {
    put(static_cast<std::uint64_t>(s.size()));
    bytes += s;
  }
};
struct In {
  const std::string& bytes;
  const fs::path& file;
  std::size_t at = 0;
  void need(std::size_t n) {
    if (at + n > bytes.size()) throw std::runtime_error(fmt::format("{}: truncated checkpoint", file.string()));
  }
  template <class T> void get(T& v) {
    need(sizeof v);
    std::memcpy(&v, bytes.data() + at, sizeof v);
    at += sizeof v;
  }
  template <class T> void get(std::vector<T>& v) {
    std::uint64_t n;
    get(n);
    need(n * sizeof(T));
    v.resize(n);
    if (n) std::memcpy(v.data(), bytes.data() + at, n * sizeof(T));  // an empty vector's data() may be null
    at += n * sizeof(T);
  }
  void get(std::string& s) {
    std::uint64_t n;
    get(n);
    need(n);
    s.assign(bytes.data() + at, n);
    at += n;
  }
};
constexpr std::uint64_t checkpoint_magic = 0x32504b43474c;  // "LGCKP2" (2: the contact pattern)

template <class IO, class C>
void fields(IO& io, C& c) {  // one list of fields for both directions
  io.put_or_get(c.step), io.put_or_get(c.arc), io.put_or_get(c.ds), io.put_or_get(c.neg_ref);
  io.put_or_get(c.lambda_sign), io.put_or_get(c.refinements), io.put_or_get(c.fresh_branch);
  io.put_or_get(c.lambda), io.put_or_get(c.u), io.put_or_get(c.tangent_lambda), io.put_or_get(c.tangent);
  io.put_or_get(c.mode), io.put_or_get(c.active), io.put_or_get(c.prescribed_dofs), io.put_or_get(c.ubar);
  io.put_or_get(c.u0), io.put_or_get(c.psi2), io.put_or_get(c.s0), io.put_or_get(c.steps);
  io.put_or_get(c.iterations), io.put_or_get(c.cutbacks), io.put_or_get(c.pinned);
  std::uint64_t n = c.critical.size();
  io.put_or_get(n);
  c.critical.resize(n);
  for (auto& p : c.critical) io.put_or_get(p.step), io.put_or_get(p.lambda), io.put_or_get(p.type), io.put_or_get(p.branch);
  n = c.broken.size();
  io.put_or_get(n);
  c.broken.resize(n);
  for (auto& b : c.broken) io.put_or_get(b.pair), io.put_or_get(b.step), io.put_or_get(b.lambda), io.put_or_get(b.criterion);
  io.put_or_get(c.contact_pattern);
}
struct Writer : Out {
  template <class T> void put_or_get(const T& v) { put(v); }
};
struct Reader : In {
  template <class T> void put_or_get(T& v) { get(v); }
};

}  // namespace

std::string read_all(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw std::runtime_error(fmt::format("cannot read {}", file.string()));
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void RunWriter::checkpoint(const continuation::Checkpoint& c) {
  Writer w;
  w.put(checkpoint_magic);
  continuation::Checkpoint copy = c;  // fields() serves both directions, so it takes a mutable one
  fields(w, copy);
  write_atomic(dir_ / "checkpoint.bin", w.bytes);
}

continuation::Checkpoint read_checkpoint(const fs::path& file) {
  const std::string bytes = read_all(file);
  Reader r{{bytes, file}};
  std::uint64_t magic = 0;
  r.get(magic);
  if (magic != checkpoint_magic) throw std::runtime_error(fmt::format("{}: not a lagrain checkpoint", file.string()));
  continuation::Checkpoint c;
  fields(r, c);
  return c;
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

module;
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>
#include <fmt/format.h>
module lagrain.output;
import lagrain.io;
import lagrain.linalg;

namespace fs = std::filesystem;

namespace lagrain::output {

namespace {

// v in 17 significant digits (%.17g), which read back to the same double: std::to_chars gives fmt's
// "{:.17g}" character for character (4.1 million doubles compared: random bit patterns, subnormals,
// infinities, NaNs) in half its time (84 against 154 ns), on a state's 3 numbers per grain.
void append_number(std::string& out, double v) {
  char buf[32];
  out.append(buf, std::to_chars(buf, buf + sizeof buf, v, std::chars_format::general, 17).ptr);
}

}  // namespace

std::string number(double v) {
  std::string s;
  append_number(s, v);
  return s;
}

std::string step_name(int step) { return fmt::format("step-{:05d}", step); }

RunWriter::RunWriter(const fs::path& dir, const assembly::Model& model, const std::string& scene_text)
    : dir_(dir), model_(model), background_(linalg::threads().used > 1) {
  std::error_code ec;
  for (const char* sub : {"model", "states", "frames"}) {
    fs::create_directories(dir / sub, ec);
    if (ec) throw std::runtime_error(fmt::format("cannot create {}: {}", (dir / sub).string(), ec.message()));
  }
  io::remove_temporaries(dir);
  // States and frames of an earlier run in the same folder would be mistaken for this one's.
  for (const char* sub : {"states", "frames"})
    for (const auto& e : fs::directory_iterator(dir / sub, ec))
      if (const auto name = e.path().filename().string(); name.rfind("step-", 0) == 0 || name.rfind("pinned-", 0) == 0 ||
                                                                          name.rfind("contacts-", 0) == 0)
        fs::remove(e.path(), ec);
  for (const auto& e : fs::directory_iterator(dir / "vtk", ec))  // VTK files of an earlier run, if any
    if (e.path().extension() == ".vtp" || e.path().extension() == ".pvd") fs::remove(e.path(), ec);
  // Nor may a later --resume go on from the earlier run's checkpoint.
  fs::remove(dir / "checkpoint.bin", ec);
  broken_.assign(model.pairs.size(), 0);
  background_.submit([this, scene_text] { write_model(scene_text); });
  path_csv_ = "step,lambda,energy,stretch,bend,slide,reaction,iterations,residual,negative_eigenvalues,event,"
              "load_displacement,contacts,contact,dissipated\n";
  broken_csv_ = "pair,step,lambda,criterion\n";
  descents_csv_ = "step,lambda,kind\n";
  background_.submit([this, p = path_csv_, b = broken_csv_, d = descents_csv_] {
    io::write_atomic(dir_ / "path.csv", p);
    io::write_atomic(dir_ / "model" / "broken.csv", b);
    io::write_atomic(dir_ / "descents.csv", d);
  });
}

void RunWriter::write_model(const std::string& scene_text) const {
  const assembly::Model& model = model_;
  const fs::path& dir = dir_;
  std::string g = "grain,x,y,radius\n";
  for (std::size_t k = 0; k < model.grains.size(); ++k)
    g += fmt::format("{},{},{},{}\n", k, number(model.grains[k].x), number(model.grains[k].y),
                     number(model.grains[k].radius));
  io::write_atomic(dir / "model" / "grains.csv", g);

  // Failure thresholds follow the constants (inf: the criterion is off).
  std::string p = "pair,i,j,a,b,c,stretch_limit,slide_limit,bend_limit,energy_limit\n";
  for (std::size_t q = 0; q < model.pairs.size(); ++q) {
    const assembly::PairLimits l = model.limits.empty() ? assembly::PairLimits{} : model.limits[q];
    p += fmt::format("{},{},{},{},{},{},{},{},{},{}\n", q, model.pairs[q].i, model.pairs[q].j,
                     number(model.constants[q].a), number(model.constants[q].b), number(model.constants[q].c),
                     number(l.stretch), number(l.slide), number(l.bend), number(l.energy));
  }
  io::write_atomic(dir / "model" / "pairs.csv", p);

  std::string c = "grain,component,value\n";
  for (std::size_t q = 0; q < model.prescribed_dofs.size(); ++q)
    c += fmt::format("{},{},{}\n", model.prescribed_dofs[q] / 3, assembly::component_name(model.prescribed_dofs[q] % 3),
                     number(model.ubar[q]));
  io::write_atomic(dir / "model" / "constraints.csv", c);

  std::string l = "grain,component,value\n";
  for (int d = 0; d < model.dofs(); ++d)
    if (model.load[d] != 0.0)
      l += fmt::format("{},{},{}\n", d / 3, assembly::component_name(d % 3), number(model.load[d]));
  io::write_atomic(dir / "model" / "loads.csv", l);
  io::write_atomic(dir / "scene.toml", scene_text);
}

void RunWriter::add(const continuation::Step& s) {
  background_.submit([this, step = s.step, u = s.u] {
    std::string st = "grain,x,y,rotation\n";
    st.reserve(st.size() + model_.grains.size() * 64);
    for (std::size_t k = 0; k < model_.grains.size(); ++k) {
      fmt::format_to(std::back_inserter(st), "{},", k);
      append_number(st, model_.grains[k].x + u[3 * k]);
      st += ',';
      append_number(st, model_.grains[k].y + u[3 * k + 1]);
      st += ',';
      append_number(st, u[3 * k + 2]);
      st += '\n';
    }
    io::write_atomic(dir_ / "states" / (step_name(step) + ".csv"), st);
  });
  // Every active contact of this state (the contacts of path.csv): where it acts and the force that
  // i exerts on j, k (overlap - round-off) along the line of centres from i to j, plus friction's
  // tangential force.
  for (int p : s.broken) broken_[p] = 1;
  if (model_.contact)
    background_.submit([this, step = s.step, u = s.u, broken = broken_, friction = s.friction] {
      std::vector<char> intact(broken.size());
      for (std::size_t p = 0; p < broken.size(); ++p) intact[p] = !broken[p];
      const bool frictional = model_.friction > 0;
      std::string c = "i,j,x,y,fx,fy\n";
      for (const auto& t : assembly::active_contacts(model_, u, intact, friction.get())) {
        const double xi = model_.grains[t.i].x + u[3 * t.i], yi = model_.grains[t.i].y + u[3 * t.i + 1];
        // Without friction the force lies along the line of centres: its direction is that line's.
        const double f = std::hypot(t.fx, t.fy);
        const double nx = frictional ? t.nx : t.fx / f, ny = frictional ? t.ny : t.fy / f;
        const double at = model_.grains[t.i].radius - 0.5 * t.overlap;  // the middle of the overlap
        fmt::format_to(std::back_inserter(c), "{},{}", t.i, t.j);
        for (const double v : {xi + at * nx, yi + at * ny, t.fx, t.fy}) {
          c += ',';
          append_number(c, v);
        }
        c += '\n';
      }
      io::write_atomic(dir_ / "states" / fmt::format("contacts-{:05d}.csv", step), c);
    });
  // The zero modes pinned in this state (docs/model.md, "Zero modes"), when there are any.
  if (!s.pinned.empty())
    background_.submit([this, step = s.step, pinned = s.pinned, causes = s.pin_causes] {
      std::string p = "grain,component,cause\n";
      for (std::size_t k = 0; k < pinned.size(); ++k)
        p += fmt::format("{},{},{}\n", pinned[k] / 3, assembly::component_name(pinned[k] % 3),
                         assembly::pin_cause_name(static_cast<assembly::PinCause>(causes[k])));
      io::write_atomic(dir_ / "states" / fmt::format("pinned-{:05d}.csv", step), p);
    });
  path_csv_ += fmt::format("{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n", s.step, number(s.lambda), number(s.energy()),
                           number(s.stretch), number(s.bend), number(s.slide), number(s.reaction), s.iterations,
                           number(s.residual), s.negative_eigenvalues, continuation::event_name(s.event),
                           number(s.load_displacement), s.contacts, number(s.contact), number(s.dissipated()));
  background_.submit([this, p = path_csv_] { io::write_atomic(dir_ / "path.csv", p); });
  if (!s.broken.empty()) {
    for (std::size_t k = 0; k < s.broken.size(); ++k)
      broken_csv_ += fmt::format("{},{},{},{}\n", s.broken[k], s.step, number(s.lambda), s.criteria[k]);
    background_.submit([this, b = broken_csv_] { io::write_atomic(dir_ / "model" / "broken.csv", b); });
  }
  if (s.reached != continuation::Reached::path) {
    descents_csv_ += fmt::format("{},{},{}\n", s.step, number(s.lambda), continuation::reached_name(s.reached));
    background_.submit([this, d = descents_csv_] { io::write_atomic(dir_ / "descents.csv", d); });
  }
}

void RunWriter::finish(const continuation::Summary& summary) {
  background_.submit([this, text = summary.full()] { io::write_atomic(dir_ / "summary.txt", text); });
}

void RunWriter::close() { background_.wait(); }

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

}  // namespace

RunWriter::RunWriter(const fs::path& dir, const assembly::Model& model, int from)
    : dir_(dir), model_(model), background_(linalg::threads().used > 1) {
  io::remove_temporaries(dir);  // a kill between a write and its rename leaves FILE.tmp
  path_csv_ = rows_before(io::read_all(dir / "path.csv"), from, 0);
  broken_csv_ = rows_before(io::read_all(dir / "model" / "broken.csv"), from, 1);
  // (a folder written before descents.csv existed has none: its steps before `from` are not marked)
  descents_csv_ = fs::exists(dir / "descents.csv") ? rows_before(io::read_all(dir / "descents.csv"), from, 0)
                                                   : std::string("step,lambda,kind\n");
  broken_.assign(model.pairs.size(), 0);  // the pairs failed before `from`
  std::istringstream rows(broken_csv_);
  std::string row;
  std::getline(rows, row);
  while (std::getline(rows, row)) broken_.at(std::stoul(row.substr(0, row.find(',')))) = 1;
  io::write_atomic(dir / "path.csv", path_csv_);
  io::write_atomic(dir / "model" / "broken.csv", broken_csv_);
  io::write_atomic(dir / "descents.csv", descents_csv_);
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

std::vector<PathRow> read_path(const fs::path& path_csv) {
  const io::Csv csv = io::read_csv(path_csv);
  const auto col = [&](std::string_view name) { return csv.column(name); };
  const std::size_t step = col("step"), lambda = col("lambda"), energy = col("energy"), stretch = col("stretch"),
                    bend = col("bend"), slide = col("slide"), reaction = col("reaction"), iterations = col("iterations"),
                    residual = col("residual"), negative = col("negative_eigenvalues"), event = col("event"),
                    work = col("load_displacement");
  // Contact's columns (issue 11): absent from folders of earlier versions.
  const auto has = [&](std::string_view name) { return std::find(csv.header.begin(), csv.header.end(), std::string(name)) != csv.header.end(); };
  const std::size_t contacts = has("contacts") && has("contact") ? col("contacts") : SIZE_MAX,
                    contact = contacts != SIZE_MAX ? col("contact") : SIZE_MAX;
  const std::size_t dissipated = has("dissipated") ? col("dissipated") : SIZE_MAX;
  std::vector<PathRow> rows;
  for (std::size_t r = 0; r < csv.rows.size(); ++r) {
    const auto& c = csv.rows[r];
    try {
      PathRow p;
      p.step = std::stoi(c[step]), p.lambda = std::stod(c[lambda]), p.energy = std::stod(c[energy]);
      p.stretch = std::stod(c[stretch]), p.bend = std::stod(c[bend]), p.slide = std::stod(c[slide]);
      p.reaction = std::stod(c[reaction]), p.iterations = std::stoi(c[iterations]), p.residual = std::stod(c[residual]);
      p.negative_eigenvalues = std::stoi(c[negative]), p.load_displacement = std::stod(c[work]);
      if (contacts < c.size()) p.contacts = std::stoi(c[contacts]), p.contact = std::stod(c[contact]);
      if (dissipated < c.size()) p.dissipated = std::stod(c[dissipated]);
      for (auto e : {continuation::Event::limit, continuation::Event::bifurcation, continuation::Event::failure})
        if (c[event] == continuation::event_name(e)) p.event = e;
      rows.push_back(p);
    } catch (const std::logic_error&) {  // stoi/stod: not a number
      throw std::runtime_error(fmt::format("{}: row {}: a cell is not a number", path_csv.string(), r + 1));
    }
  }
  return rows;
}

}  // namespace lagrain::output

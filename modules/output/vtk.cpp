// lagrain.output: VTK XML files for ParaView — per step a PolyData of the grains (a vertex per
// grain at its current centre) and one of the interactions (a line per pair of model/pairs.csv, then
// one per active contact), and two .pvd collections. Arrays are binary, base64 inline, as VTK's XML readers expect.
module;
#include <array>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.output;
import lagrain.energies;
import lagrain.assembly;

namespace fs = std::filesystem;

namespace lagrain::output {

namespace {

std::string base64(const std::vector<std::uint8_t>& bytes) {
  static constexpr char digits[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  for (std::size_t i = 0; i < bytes.size(); i += 3) {
    const std::uint32_t b0 = bytes[i], b1 = i + 1 < bytes.size() ? bytes[i + 1] : 0, b2 = i + 2 < bytes.size() ? bytes[i + 2] : 0;
    const std::uint32_t v = b0 << 16 | b1 << 8 | b2;
    out += digits[v >> 18 & 63];
    out += digits[v >> 12 & 63];
    out += i + 1 < bytes.size() ? digits[v >> 6 & 63] : '=';
    out += i + 2 < bytes.size() ? digits[v & 63] : '=';
  }
  return out;
}

// One DataArray: a UInt64 byte count, then the values (little endian, as the files say). Field data
// needs NumberOfTuples (it has no piece to count from); it is given everywhere.
template <class T>
std::string data_array(const char* type, const std::string& name, const std::vector<T>& values, int components = 1) {
  const std::uint64_t size = values.size() * sizeof(T);
  std::vector<std::uint8_t> bytes(sizeof size + size);
  std::memcpy(bytes.data(), &size, sizeof size);
  if (size) std::memcpy(bytes.data() + sizeof size, values.data(), size);
  return fmt::format("        <DataArray type=\"{}\" Name=\"{}\" NumberOfComponents=\"{}\" NumberOfTuples=\"{}\" "
                     "format=\"binary\">{}</DataArray>\n",
                     type, name, components, values.size() / components, base64(bytes));
}

std::string doubles(const std::string& name, const std::vector<double>& v) { return data_array("Float64", name, v); }

// The head of a PolyData file: step and lambda as field data, the points (z = 0).
std::string poly_data_head(int step, double lambda, const std::vector<double>& xyz, std::size_t verts, std::size_t lines) {
  std::string s = "<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" "
                  "header_type=\"UInt64\">\n  <PolyData>\n    <FieldData>\n";
  s += doubles("lambda", {lambda});
  s += data_array("Int32", "step", std::vector<std::int32_t>{step});
  s += fmt::format("    </FieldData>\n    <Piece NumberOfPoints=\"{}\" NumberOfVerts=\"{}\" NumberOfLines=\"{}\" "
                   "NumberOfStrips=\"0\" NumberOfPolys=\"0\">\n      <Points>\n",
                   xyz.size() / 3, verts, lines);
  s += data_array("Float64", "Points", xyz, 3);
  s += "      </Points>\n";
  return s;
}

// Cells of `per_cell` points each, numbered through `connectivity`.
std::string cells(const char* kind, const std::vector<std::int64_t>& connectivity, int per_cell) {
  std::vector<std::int64_t> offsets(connectivity.size() / per_cell);
  for (std::size_t c = 0; c < offsets.size(); ++c) offsets[c] = std::int64_t(c + 1) * per_cell;
  return fmt::format("      <{}>\n{}{}      </{}>\n", kind, data_array("Int64", "connectivity", connectivity),
                     data_array("Int64", "offsets", offsets), kind);
}

constexpr const char* kTail = "    </Piece>\n  </PolyData>\n</VTKFile>\n";

}  // namespace

GrainEnergies grain_energies(const assembly::Model& m, const std::vector<double>& u, const std::vector<std::uint8_t>& broken) {
  const std::size_t n = m.grains.size();
  GrainEnergies g{std::vector<double>(n), std::vector<double>(n), std::vector<double>(n)};
  for (std::size_t p = 0; p < m.pairs.size(); ++p) {
    if (!broken.empty() && broken[p]) continue;
    const auto e = energies::energy(m.geometry[p], m.constants[p], assembly::pair_state(m, p, u));
    for (const int k : {m.pairs[p].i, m.pairs[p].j})
      g.stretch[k] += 0.5 * e.stretch, g.bend[k] += 0.5 * e.bend, g.slide[k] += 0.5 * e.slide;
  }
  return g;
}

void write_vtk_step(const fs::path& dir, const assembly::Model& m, int step, double lambda, const std::vector<double>& u,
                    const std::vector<std::uint8_t>& broken, const assembly::FrictionState* friction) {
  const std::size_t n = m.grains.size(), pairs = m.pairs.size();
  std::vector<double> xyz(3 * n), radius(n), rotation(n), ux(n), uy(n);
  std::vector<std::int64_t> verts(n), lines(2 * pairs);
  for (std::size_t k = 0; k < n; ++k) {
    xyz[3 * k] = m.grains[k].x + u[3 * k], xyz[3 * k + 1] = m.grains[k].y + u[3 * k + 1];
    radius[k] = m.grains[k].radius, rotation[k] = u[3 * k + 2], ux[k] = u[3 * k], uy[k] = u[3 * k + 1];
    verts[k] = std::int64_t(k);
  }
  const GrainEnergies e = grain_energies(m, u, broken);
  std::vector<double> energy(n);
  for (std::size_t k = 0; k < n; ++k) energy[k] = e.stretch[k] + e.bend[k] + e.slide[k];

  std::string g = poly_data_head(step, lambda, xyz, n, 0);
  g += "      <PointData Scalars=\"radius\">\n" + doubles("radius", radius) + doubles("rotation", rotation) +
       doubles("ux", ux) + doubles("uy", uy) + doubles("energy", energy) + doubles("stretch_energy", e.stretch) +
       doubles("bend_energy", e.bend) + doubles("slide_energy", e.slide) + "      </PointData>\n";
  g += cells("Verts", verts, 1) + kTail;
  write_atomic(dir / "vtk" / fmt::format("grains-{:05d}.vtp", step), g);

  // Strains of every pair (broken ones too: geometry goes on), energy of the intact ones; then one
  // cell per active contact (the contacts of path.csv), its energy and overlap, no strains.
  std::vector<char> intact(pairs, 1);
  for (std::size_t p = 0; p < pairs && !broken.empty(); ++p) intact[p] = !broken[p];
  const bool frictional = m.friction > 0;
  const auto touching = assembly::active_contacts(m, u, intact, frictional ? friction : nullptr);
  const std::size_t ncells = pairs + touching.size();
  std::vector<double> normal(frictional ? ncells : 0, 0.0), tangential(frictional ? ncells : 0, 0.0);
  std::vector<std::uint8_t> slipping(frictional ? ncells : 0, 0);
  std::vector<double> stretch(ncells, 0.0), bend(ncells, 0.0), slide(ncells, 0.0), pair_energy(ncells), overlap(ncells, 0.0);
  std::vector<std::uint8_t> is_broken(ncells, 0), contact(ncells, 0);
  lines.resize(2 * ncells);
  for (std::size_t p = 0; p < pairs; ++p) {
    const auto state = assembly::pair_state(m, p, u);
    const auto s = energies::strains(m.geometry[p], state);
    stretch[p] = s.stretch, bend[p] = s.bend, slide[p] = s.slide;
    is_broken[p] = !broken.empty() && broken[p];
    pair_energy[p] = is_broken[p] ? 0.0 : energies::energy(m.geometry[p], m.constants[p], state).total();
    lines[2 * p] = m.pairs[p].i, lines[2 * p + 1] = m.pairs[p].j;
  }
  for (std::size_t c = 0; c < touching.size(); ++c) {
    const std::size_t k = pairs + c;
    pair_energy[k] = touching[c].energy, overlap[k] = touching[c].overlap, contact[k] = 1;
    lines[2 * k] = touching[c].i, lines[2 * k + 1] = touching[c].j;
    if (!frictional) continue;
    const double ft = touching[c].ft;
    pair_energy[k] += 0.5 * ft * ft / m.tangential_stiffness;
    normal[k] = touching[c].fn, tangential[k] = ft, slipping[k] = touching[c].slipping;
  }
  std::string b = poly_data_head(step, lambda, xyz, 0, ncells);
  b += "      <CellData Scalars=\"energy\">\n" + doubles("stretch", stretch) + doubles("bend", bend) +
       doubles("slide", slide) + doubles("energy", pair_energy) + data_array("UInt8", "broken", is_broken) +
       data_array("UInt8", "contact", contact) + doubles("overlap", overlap) +
       (frictional ? doubles("normal_force", normal) + doubles("tangential_force", tangential) +
                         data_array("UInt8", "slipping", slipping)
                   : std::string()) +
       "      </CellData>\n";
  b += cells("Lines", lines, 2) + kTail;
  write_atomic(dir / "vtk" / fmt::format("bonds-{:05d}.vtp", step), b);
}

void write_vtk_collections(const fs::path& dir, const std::vector<int>& steps) {
  for (const char* kind : {"grains", "bonds"}) {
    std::string s = "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\" byte_order=\"LittleEndian\">\n"
                    "  <Collection>\n";
    for (const int step : steps)
      s += fmt::format("    <DataSet timestep=\"{}\" group=\"\" part=\"0\" file=\"{}-{:05d}.vtp\"/>\n", step, kind, step);
    s += "  </Collection>\n</VTKFile>\n";
    write_atomic(dir / "vtk" / (std::string(kind) + ".pvd"), s);
  }
}

}  // namespace lagrain::output

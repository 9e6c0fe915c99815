// checkpoint.bin's frame: a header that says which format, which model and which payload it holds,
// so that `run --resume` never goes on from a checkpoint that is damaged or belongs to another model
// (a packing file edited under the same scene text, bytes flipped, a file cut short).
module;
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>
#include <fmt/format.h>
module lagrain.output;
import lagrain.io;
import lagrain.assembly;
import lagrain.continuation;

namespace fs = std::filesystem;

namespace lagrain::output {
namespace {

constexpr char kMagic[8] = {'L', 'G', 'R', 'N', 'C', 'K', 'P', 'T'};
constexpr std::uint32_t kVersion = 4;  // 1: the unframed payload of earlier versions (refused); 3: the contact pattern;
                                       // 4: the contact law and friction's history

// What of the model the header records: sizes, then one FNV-1a hash per part, named for messages.
enum Part { grains, pairs, unknowns, grain_hash, pair_hash, constant_hash, constraint_hash, load_hash,
            threshold_hash, contact_hash, parts };
constexpr const char* kPartNames[parts] = {
    "grain count", "pair count", "unknown count", "grain positions or radii", "pair list",
    "interaction constants", "constraints", "loads", "failure thresholds", "contact law or friction"};

struct Header {
  char magic[8];
  std::uint32_t version, header_bytes;
  std::array<std::uint64_t, parts> model;
  std::uint64_t payload_bytes, payload_checksum;
  std::uint64_t header_checksum;  // over every byte before it
};
static_assert(sizeof(Header) == 8 + 4 + 4 + 8 * parts + 8 * 3, "no padding: the header is its bytes");

template <class T>
std::uint64_t hash(const std::vector<T>& v) {
  return io::fnv1a({reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T)});
}
template <class T>
std::uint64_t hash_value(const T& v, std::uint64_t seed) {
  return io::fnv1a({reinterpret_cast<const char*>(&v), sizeof v}, seed);
}

std::array<std::uint64_t, parts> fingerprint(const assembly::Model& m) {
  std::array<std::uint64_t, parts> f{};
  f[grains] = m.grains.size(), f[pairs] = m.pairs.size(), f[unknowns] = static_cast<std::uint64_t>(m.dofs());
  f[grain_hash] = io::fnv_offset;
  for (const auto& g : m.grains)
    f[grain_hash] = hash_value(g.radius, hash_value(g.y, hash_value(g.x, f[grain_hash])));
  f[pair_hash] = io::fnv_offset;
  for (const auto& p : m.pairs) f[pair_hash] = hash_value(p.j, hash_value(p.i, f[pair_hash]));
  f[constant_hash] = io::fnv_offset;
  for (const auto& k : m.constants)
    f[constant_hash] = hash_value(k.c, hash_value(k.b, hash_value(k.a, f[constant_hash])));
  f[constraint_hash] = hash(m.prescribed_dofs) ^ (hash(m.ubar) * 31) ^ (hash(m.u0) * 961);
  f[load_hash] = hash(m.load);
  f[threshold_hash] = hash_value(m.stretch_both_signs, io::fnv_offset);
  for (const auto& l : m.limits)
    f[threshold_hash] = hash_value(l.energy, hash_value(l.bend, hash_value(l.slide, hash_value(l.stretch, f[threshold_hash]))));
  f[contact_hash] = hash_value(m.tangential_stiffness, hash_value(m.friction, hash_value(m.contact_stiffness,
                             hash_value(m.contact, io::fnv_offset))));
  return f;
}

[[noreturn]] void refuse(std::string_view name, std::string_view what) {
  throw CheckpointError(fmt::format("{}: {}", name, what));
}

// Every size and index of a checkpoint against the model it resumes: what trace() indexes with.
void check_fits(const continuation::Checkpoint& c, const assembly::Model& m, std::string_view name) {
  const auto n = static_cast<std::size_t>(m.dofs());
  const auto fail = [&](std::string_view what) { refuse(name, fmt::format("does not fit the model: {}", what)); };
  if (c.u.size() != n) fail(fmt::format("{} unknowns, the model has {}", c.u.size(), n));
  if (c.active.size() != m.pairs.size()) fail(fmt::format("{} pair flags, the model has {} pairs", c.active.size(), m.pairs.size()));
  if (c.ubar.size() != c.prescribed_dofs.size() || c.u0.size() != c.prescribed_dofs.size())
    fail("prescribed values and unknowns differ in count");
  for (std::size_t q = 0; q < c.prescribed_dofs.size(); ++q)
    if (c.prescribed_dofs[q] < 0 || static_cast<std::size_t>(c.prescribed_dofs[q]) >= n ||
        (q > 0 && c.prescribed_dofs[q] <= c.prescribed_dofs[q - 1]))
      fail("prescribed unknowns out of range or not ascending");
  const std::size_t free = n - c.prescribed_dofs.size();
  if (c.tangent.size() != free) fail(fmt::format("a tangent of {} components, {} are free", c.tangent.size(), free));
  if (!c.mode.empty() && c.mode.size() != free) fail(fmt::format("a mode of {} components, {} are free", c.mode.size(), free));
  for (const auto& b : c.broken)
    if (b.pair < 0 || static_cast<std::size_t>(b.pair) >= m.pairs.size()) fail(fmt::format("broken pair {}", b.pair));
  for (const auto& p : c.critical)
    if (p.type < continuation::Event::none || p.type > continuation::Event::failure) fail("an unknown event");
  if (c.contact_pattern.size() % 2 != 0) fail("a contact pattern of an odd count");
  for (int g : c.contact_pattern)
    if (g < 0 || static_cast<std::size_t>(g) >= m.grains.size()) fail(fmt::format("contact pattern grain {}", g));
  for (std::size_t k = 0; k < c.friction.contacts.size(); ++k) {
    const auto& f = c.friction.contacts[k];
    if (f.i < 0 || f.i >= f.j || static_cast<std::size_t>(f.j) >= m.grains.size() || !std::isfinite(f.ft) ||
        (k > 0 && (f.i < c.friction.contacts[k - 1].i || (f.i == c.friction.contacts[k - 1].i && f.j <= c.friction.contacts[k - 1].j))))
      fail(fmt::format("friction contact ({}, {}) out of range, not finite or not in order", f.i, f.j));
  }
  if (!c.friction.contacts.empty() && !(m.friction > 0)) fail("friction's history in a model without friction");
  if (c.step < 0 || c.steps < 0 || c.iterations < 0 || c.cutbacks < 0 || c.pinned < 0 || c.refinements < 0)
    fail("a negative count");
  if (!(c.ds > 0) || !std::isfinite(c.ds) || !std::isfinite(c.lambda)) fail("a step or lambda that is not finite");
}

}  // namespace

std::string frame_checkpoint(const continuation::Checkpoint& c, const assembly::Model& model) {
  return frame_payload(output::serialize(c), model);
}

std::string frame_payload(std::string_view payload, const assembly::Model& model) {
  Header h{};
  std::memcpy(h.magic, kMagic, sizeof kMagic);
  h.version = kVersion;
  h.header_bytes = sizeof(Header);
  h.model = fingerprint(model);
  h.payload_bytes = payload.size();
  h.payload_checksum = io::fnv1a(payload);
  h.header_checksum = io::fnv1a({reinterpret_cast<const char*>(&h), offsetof(Header, header_checksum)});
  std::string bytes(reinterpret_cast<const char*>(&h), sizeof h);
  return bytes.append(payload);
}

continuation::Checkpoint parse_checkpoint(std::string_view bytes, const assembly::Model& model, std::string_view name) {
  // Format 1 (before the frame) began with "LGCKP1": say so rather than "not a checkpoint".
  if (bytes.starts_with(std::string_view("LGCKP1\0\0", 8)))
    refuse(name, fmt::format("checkpoint format 1, this lagrain reads format {}: run the scene again without --resume", kVersion));
  if (bytes.size() < sizeof(Header))
    refuse(name, fmt::format("truncated checkpoint: {} bytes, its header alone has {}", bytes.size(), sizeof(Header)));
  Header h;
  std::memcpy(&h, bytes.data(), sizeof h);
  if (std::memcmp(h.magic, kMagic, sizeof kMagic) != 0) refuse(name, "not a lagrain checkpoint");
  if (h.header_checksum != io::fnv1a({bytes.data(), offsetof(Header, header_checksum)}))
    refuse(name, "damaged checkpoint: its header's checksum does not match");
  if (h.version != kVersion || h.header_bytes != sizeof(Header))
    refuse(name, fmt::format("checkpoint format {}, this lagrain reads format {}", h.version, kVersion));
  const auto now = fingerprint(model);
  for (int p = 0; p < parts; ++p)
    if (h.model[p] != now[p])
      refuse(name, p <= unknowns ? fmt::format("belongs to another model: {} {} in the checkpoint, {} in the scene",
                                               kPartNames[p], h.model[p], now[p])
                                 : fmt::format("belongs to another model: the {} differ", kPartNames[p]));
  const std::string_view payload = bytes.substr(sizeof(Header));
  if (payload.size() != h.payload_bytes)
    refuse(name, fmt::format("{} checkpoint: a payload of {} bytes, {} present",
                             payload.size() < h.payload_bytes ? "truncated" : "damaged", h.payload_bytes, payload.size()));
  if (io::fnv1a(payload) != h.payload_checksum) refuse(name, "damaged checkpoint: its payload's checksum does not match");
  continuation::Checkpoint c;
  try {
    c = output::deserialize(payload);
  } catch (const std::runtime_error& e) {
    refuse(name, fmt::format("damaged checkpoint payload: {}", e.what()));
  }
  check_fits(c, model, name);
  return c;
}

continuation::Checkpoint read_checkpoint(const fs::path& file, const assembly::Model& model) {
  std::string bytes;
  try {
    bytes = io::read_all(file);
  } catch (const std::runtime_error& e) {
    throw CheckpointError(e.what());
  }
  return parse_checkpoint(bytes, model, file.string());
}

void RunWriter::checkpoint(const continuation::Checkpoint& c) {
  background_.submit([this, c] { io::write_atomic(dir_ / "checkpoint.bin", frame_checkpoint(c, model_)); });
}

}  // namespace lagrain::output

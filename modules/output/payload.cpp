// The checkpoint's payload: every field of continuation::Checkpoint in one list that serves both
// directions, sizes as 64-bit counts, values as their bytes. Reading checks every count against the
// bytes left before it allocates or copies anything.
module;
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>
#include <fmt/format.h>
module lagrain.output;

namespace lagrain::output {
namespace {

struct Writer {
  std::string bytes;
  template <class T> void field(const T& v) { bytes.append(reinterpret_cast<const char*>(&v), sizeof v); }
  void field(const bool& v) { field(static_cast<std::uint8_t>(v)); }
  template <class T> void field(const std::vector<T>& v) {
    field(static_cast<std::uint64_t>(v.size()));
    if (!v.empty()) bytes.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));  // data() may be null
  }
  void field(const std::string& s) {
    field(static_cast<std::uint64_t>(s.size()));
    bytes += s;
  }
  // A count of records that follow, each of at least `min_bytes`.
  std::uint64_t count(std::uint64_t n, std::size_t /*min_bytes*/) {
    field(n);
    return n;
  }
};

struct Reader {
  std::string_view bytes;
  std::size_t at = 0;
  std::size_t left() const { return bytes.size() - at; }
  void need(std::uint64_t n, const char* what) {
    if (n > left()) throw std::runtime_error(fmt::format("{} needs {} bytes, {} left", what, n, left()));
  }
  template <class T> void field(T& v) {
    need(sizeof v, "a value");
    std::memcpy(&v, bytes.data() + at, sizeof v);
    at += sizeof v;
  }
  void field(bool& v) {  // only 0 and 1 are bools; any other byte would be undefined behaviour
    std::uint8_t b = 0;
    field(b);
    if (b > 1) throw std::runtime_error(fmt::format("a flag of value {}", b));
    v = b;
  }
  template <class T> void field(std::vector<T>& v) {
    std::uint64_t n = 0;
    field(n);
    if (n > left() / sizeof(T)) throw std::runtime_error(fmt::format("an array of {} values, {} bytes left", n, left()));
    v.resize(n);
    if (n) std::memcpy(v.data(), bytes.data() + at, n * sizeof(T));  // an empty vector's data() may be null
    at += n * sizeof(T);
  }
  void field(std::string& s) {
    std::uint64_t n = 0;
    field(n);
    need(n, "a string");
    s.assign(bytes.data() + at, n);
    at += n;
  }
  std::uint64_t count(std::uint64_t, std::size_t min_bytes) {
    std::uint64_t n = 0;
    field(n);
    if (n > left() / min_bytes) throw std::runtime_error(fmt::format("{} records, {} bytes left", n, left()));
    return n;
  }
};

template <class IO, class C>
void fields(IO& io, C& c) {  // one list of fields for both directions
  io.field(c.step), io.field(c.arc), io.field(c.ds), io.field(c.neg_ref);
  io.field(c.lambda_sign), io.field(c.refinements), io.field(c.fresh_branch);
  io.field(c.lambda), io.field(c.u), io.field(c.tangent_lambda), io.field(c.tangent);
  io.field(c.mode), io.field(c.active), io.field(c.prescribed_dofs), io.field(c.ubar);
  io.field(c.u0), io.field(c.psi2), io.field(c.s0), io.field(c.steps);
  io.field(c.iterations), io.field(c.cutbacks), io.field(c.pinned);
  // Records: step, lambda, type, then a string's count: at least 24 bytes each.
  c.critical.resize(io.count(c.critical.size(), 24));
  for (auto& p : c.critical) io.field(p.step), io.field(p.lambda), io.field(p.type), io.field(p.branch);
  c.broken.resize(io.count(c.broken.size(), 24));
  for (auto& b : c.broken) io.field(b.pair), io.field(b.step), io.field(b.lambda), io.field(b.criterion);
  io.field(c.contact_pattern);  // issue 11: the contact pairs K_ff's pattern holds
}

}  // namespace

std::string serialize(const continuation::Checkpoint& c) {
  Writer w;
  continuation::Checkpoint copy = c;  // fields() serves both directions, so it takes a mutable one
  fields(w, copy);
  return std::move(w.bytes);
}

continuation::Checkpoint deserialize(std::string_view bytes) {
  Reader r{bytes};
  continuation::Checkpoint c;
  fields(r, c);
  if (r.left() != 0) throw std::runtime_error(fmt::format("{} bytes after the last field", r.left()));
  return c;
}

}  // namespace lagrain::output

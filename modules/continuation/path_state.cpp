// The path state's versioned binary form: little helpers that write sizes as 64-bit counts and
// values as their bytes, and a reader that checks every count against the bytes left before it
// allocates or copies. One list of fields serves both directions.
module;
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>
#include <fmt/format.h>
module lagrain.continuation;

namespace lagrain::continuation {

namespace {

// Version 1 was output's field-by-field copy; 2 drops fresh_branch for the pending switch (known)
// and adds the inertia either side of each critical point, the branch's origin and the contact
// pattern (issue 11).
constexpr std::uint32_t state_version = 4;  // 3: the pinned zero modes; 4: friction

struct Writer {
  std::string bytes;
  template <class T> void field(const T& v, const char*) {
    static_assert(std::is_trivially_copyable_v<T>);
    bytes.append(reinterpret_cast<const char*>(&v), sizeof v);
  }
  template <class T> void field(const std::vector<T>& v, const char* name) {
    field(static_cast<std::uint64_t>(v.size()), name);
    if (!v.empty()) bytes.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
  }
  void field(const std::string& s, const char* name) {
    field(static_cast<std::uint64_t>(s.size()), name);
    bytes += s;
  }
  // A list of records: its count, then each record's fields.
  template <class T, class F> void records(const std::vector<T>& v, const char* name, std::size_t, F&& each) {
    field(static_cast<std::uint64_t>(v.size()), name);
    for (const auto& r : v) each(*this, const_cast<T&>(r));  // each() only reads when writing
  }
};

struct Reader {
  std::string_view bytes;
  std::size_t at = 0;
  std::size_t left() const { return bytes.size() - at; }
  void need(std::size_t n, const char* name) const {
    if (n > left())
      throw std::runtime_error(fmt::format("path state truncated: '{}' needs {} bytes, {} left", name, n, left()));
  }
  template <class T> void field(T& v, const char* name) {
    need(sizeof v, name);
    std::memcpy(&v, bytes.data() + at, sizeof v);
    at += sizeof v;
  }
  // A count of items of `size` bytes each, checked against what is left before anything is allocated.
  std::size_t count(const char* name, std::size_t size) {
    std::uint64_t n = 0;
    field(n, name);
    if (size > 0 && n > left() / size)
      throw std::runtime_error(fmt::format("path state inconsistent: '{}' claims {} items, only {} bytes left", name,
                                           n, left()));
    return static_cast<std::size_t>(n);
  }
  template <class T> void field(std::vector<T>& v, const char* name) {
    const std::size_t n = count(name, sizeof(T));
    v.resize(n);
    if (n) std::memcpy(v.data(), bytes.data() + at, n * sizeof(T));
    at += n * sizeof(T);
  }
  void field(std::string& s, const char* name) {
    const std::size_t n = count(name, 1);
    s.assign(bytes.data() + at, n);
    at += n;
  }
  template <class T, class F> void records(std::vector<T>& v, const char* name, std::size_t min_size, F&& each) {
    v.resize(count(name, min_size));
    for (auto& r : v) each(*this, r);
  }
};

template <class IO> void critical_point(IO& io, CriticalPoint& p) {
  io.field(p.step, "critical.step"), io.field(p.lambda, "critical.lambda"), io.field(p.type, "critical.type");
  io.field(p.branch, "critical.branch"), io.field(p.before, "critical.before"), io.field(p.after, "critical.after");
}
template <class IO> void failed_pair(IO& io, Break& b) {
  io.field(b.pair, "broken.pair"), io.field(b.step, "broken.step"), io.field(b.lambda, "broken.lambda");
  io.field(b.criterion, "broken.criterion");
}
template <class IO> void friction_contact(IO& io, assembly::Friction& f) {
  io.field(f.i, "friction.i"), io.field(f.j, "friction.j"), io.field(f.ft, "friction.ft");
  io.field(f.dx, "friction.dx"), io.field(f.dy, "friction.dy"), io.field(f.rot_i, "friction.rot_i");
  io.field(f.rot_j, "friction.rot_j"), io.field(f.slipping, "friction.slipping");
}
// The smallest number of bytes a record can take (strings empty): a count that needs more is false.
constexpr std::size_t critical_size = 3 * sizeof(int) + sizeof(double) + sizeof(Event) + 8;
constexpr std::size_t break_size = 2 * sizeof(int) + sizeof(double) + 8;
constexpr std::size_t friction_size = 2 * sizeof(int) + 5 * sizeof(double) + sizeof(bool);

template <class IO> void fields(IO& io, PathState& c) {
  io.field(c.step, "step"), io.field(c.arc, "arc"), io.field(c.ds, "ds"), io.field(c.neg_ref, "neg_ref");
  io.field(c.lambda_sign, "lambda_sign"), io.field(c.refinements, "refinements");
  io.field(c.lambda, "lambda"), io.field(c.u, "u");
  io.field(c.tangent_lambda, "tangent_lambda"), io.field(c.tangent, "tangent"), io.field(c.mode, "mode");
  io.field(c.active, "active"), io.field(c.prescribed_dofs, "prescribed_dofs"), io.field(c.ubar, "ubar");
  io.field(c.u0, "u0"), io.field(c.psi2, "psi2"), io.field(c.s0, "s0"), io.field(c.steps, "steps");
  io.field(c.iterations, "iterations"), io.field(c.cutbacks, "cutbacks"), io.field(c.pinned, "pinned");
  io.records(c.critical, "critical", critical_size, critical_point<IO>);
  io.records(c.broken, "broken", break_size, failed_pair<IO>);
  io.field(c.known_lambda, "known_lambda"), io.field(c.known, "known");
  io.field(c.origin_lambda, "origin_lambda"), io.field(c.origin, "origin");
  io.field(c.contact_pattern, "contact_pattern");
  io.field(c.pins, "pins");
  io.records(c.friction.contacts, "friction", friction_size, friction_contact<IO>);
  io.field(c.friction.dissipated, "dissipated");
}

}  // namespace

std::string serialize(const PathState& state) {
  Writer w;
  w.field(state_version, "version");
  fields(w, const_cast<PathState&>(state));  // the writer only reads
  return w.bytes;
}

PathState deserialize(std::string_view bytes) {
  Reader r{bytes};
  std::uint32_t version = 0;
  r.field(version, "version");
  if (version != state_version)
    throw std::runtime_error(fmt::format("path state version {} (this build reads version {})", version, state_version));
  PathState c;
  fields(r, c);
  if (r.left() != 0) throw std::runtime_error(fmt::format("path state has {} bytes after its end", r.left()));
  const auto bad = [](const std::string& what) { throw std::runtime_error("path state inconsistent: " + what); };
  if (c.step < 0 || c.steps < 0 || c.iterations < 0 || c.cutbacks < 0 || c.pinned < 0) bad("a negative count");
  if (c.u.size() % 3 != 0) bad(fmt::format("{} unknowns is not three per grain", c.u.size()));
  if (c.prescribed_dofs.size() != c.ubar.size() || c.ubar.size() != c.u0.size())
    bad(fmt::format("{} prescribed unknowns with {} motions and {} offsets", c.prescribed_dofs.size(), c.ubar.size(),
                    c.u0.size()));
  for (const int d : c.prescribed_dofs)
    if (d < 0 || static_cast<std::size_t>(d) >= c.u.size()) bad(fmt::format("prescribed unknown {} out of range", d));
  if (c.prescribed_dofs.size() > c.u.size()) bad("more prescribed unknowns than unknowns");
  const std::size_t free = c.u.size() - c.prescribed_dofs.size();
  if (c.tangent.size() != free)
    bad(fmt::format("tangent of {} components for {} free unknowns", c.tangent.size(), free));
  if (!c.mode.empty() && c.mode.size() != free) bad(fmt::format("mode of {} components", c.mode.size()));
  if (!c.known.empty() && c.known.size() != free) bad(fmt::format("known tangent of {} components", c.known.size()));
  if (!c.origin.empty() && c.origin.size() != c.u.size()) bad(fmt::format("origin of {} unknowns", c.origin.size()));
  for (const int d : c.pins)
    if (d < 0 || static_cast<std::size_t>(d) >= c.u.size()) bad(fmt::format("pinned unknown {} out of range", d));
  const auto grains = static_cast<int>(c.u.size() / 3);
  for (const auto& f : c.friction.contacts)
    if (f.i < 0 || f.i >= f.j || f.j >= grains) bad(fmt::format("friction contact ({}, {}) out of range", f.i, f.j));
  for (const auto& p : c.critical)
    if (p.type != Event::limit && p.type != Event::bifurcation) bad("a critical point of unknown type");
  for (const auto& b : c.broken)
    if (b.pair < 0 || static_cast<std::size_t>(b.pair) >= c.active.size()) bad(fmt::format("failed pair {} out of range", b.pair));
  return c;
}

}  // namespace lagrain::continuation

// lagrain.geometry implementation: lattices, packing files, cell-grid pair search, selections.
module;
#include <fmt/format.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstddef>
#include <cstring>
#include <exception>
#include <thread>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <optional>
#include <stdexcept>
#include <ranges>
#include <string>
#include <string_view>
#include <utility>
#include <vector>
module lagrain.geometry;

namespace lagrain::geometry {
namespace {

using scene::SceneError;

std::string_view trim(std::string_view s) {
  const auto first = s.find_first_not_of(" \t\r");
  if (first == std::string_view::npos) return {};
  return s.substr(first, s.find_last_not_of(" \t\r") - first + 1);
}

std::vector<std::string_view> split_fields(std::string_view line) {
  std::vector<std::string_view> fields;
  for (std::size_t start = 0;;) {
    const std::size_t comma = line.find(',', start);
    fields.push_back(trim(line.substr(start, comma - start)));
    if (comma == std::string_view::npos) return fields;
    start = comma + 1;
  }
}

std::optional<double> parse_finite(std::string_view field) {
  double v = 0;
  const auto [end, ec] = std::from_chars(field.data(), field.data() + field.size(), v);
  if (ec != std::errc{} || end != field.data() + field.size() || !std::isfinite(v)) return std::nullopt;
  return v;
}

std::vector<Grain> read_packing(const std::filesystem::path& file) {
  const std::string name = file.string();
  errno = 0;
  std::ifstream in(file);
  if (!in) throw SceneError(fmt::format("{}: cannot read packing file ({})", name, std::strerror(errno)));
  std::vector<Grain> grains;
  bool first_row = true;
  std::string raw;
  for (int row = 1; std::getline(in, raw); ++row) {
    const std::string_view line = trim(raw);
    if (line.empty() || line.front() == '#') continue;
    const auto fields = split_fields(line);
    // A header is recognised by a first field that is not a number, so a typo in row 1 stays a bad row.
    if (std::exchange(first_row, false) && !parse_finite(fields[0])) {
      if (fields == std::vector<std::string_view>{"x", "y", "radius"}) continue;
      throw SceneError(fmt::format("{}:{}: expected the header 'x,y,radius', got '{}'", name, row, line));
    }
    std::optional<double> x, y, r;
    if (fields.size() == 3) x = parse_finite(fields[0]), y = parse_finite(fields[1]), r = parse_finite(fields[2]);
    if (!x || !y || !r)
      throw SceneError(fmt::format("{}:{}: expected three numbers x,y,radius, got '{}'", name, row, line));
    if (*r <= 0) throw SceneError(fmt::format("{}:{}: radius must be > 0, got '{}'", name, row, line));
    // Beyond this, differences of centres (and the cell grid's counts) overflow a double.
    if (std::max({std::abs(*x), std::abs(*y), *r}) > 1e150)
      throw SceneError(fmt::format("{}:{}: coordinates and radii must lie within +-1e150, got '{}'", name, row, line));
    grains.push_back({*x, *y, *r});
  }
  if (grains.empty()) throw SceneError(fmt::format("{}: the packing file has no grain", name));
  return grains;
}

std::vector<Grain> build_lattice(const scene::GrainsOptions& o) {
  const bool hexagonal = o.lattice == scene::Lattice::hexagonal;
  const double r = o.radius, row_pitch = hexagonal ? std::sqrt(3.0) * r : 2 * r;
  std::vector<Grain> grains;
  grains.reserve(static_cast<std::size_t>(o.nx) * static_cast<std::size_t>(o.ny));
  for (int j = 0; j < o.ny; ++j)
    for (int i = 0; i < o.nx; ++i) grains.push_back({2 * r * i + (hexagonal && j % 2 ? r : 0), row_pitch * j, r});
  return grains;
}

}  // namespace

std::vector<Grain> build_grains(const scene::GrainsOptions& options) {
  if (options.lattice == scene::Lattice::jammed) throw std::logic_error("lattice = \"jammed\" is made by lagrain.packing");
  return options.lattice == scene::Lattice::file ? read_packing(options.file) : build_lattice(options);
}

std::vector<Pair> find_pairs(const std::vector<Grain>& grains, double contact_tolerance, int threads) {
  if (grains.empty()) return {};
  const double reach = 1 + contact_tolerance;
  const auto [xmin, xmax] = std::ranges::minmax(grains | std::views::transform(&Grain::x));
  const auto [ymin, ymax] = std::ranges::minmax(grains | std::views::transform(&Grain::y));
  const double rmax = std::ranges::max(grains | std::views::transform(&Grain::radius));
  const double n = static_cast<double>(grains.size());

  // Any cell at least as wide as the longest interaction works; sparse packings get wider cells.
  double cell = 2 * rmax * reach;
  const double cells_needed = ((xmax - xmin) / cell + 1) * ((ymax - ymin) / cell + 1);
  if (cells_needed > 4 * n) cell *= std::sqrt(cells_needed / (4 * n));
  const int nx = static_cast<int>((xmax - xmin) / cell) + 1, ny = static_cast<int>((ymax - ymin) / cell) + 1;
  const auto column = [&](const Grain& g) { return std::min(static_cast<int>((g.x - xmin) / cell), nx - 1); };
  const auto row = [&](const Grain& g) { return std::min(static_cast<int>((g.y - ymin) / cell), ny - 1); };

  // Counting sort of the ids by cell: grains of cell c are order[start[c] .. start[c+1]).
  std::vector<int> start(static_cast<std::size_t>(nx) * ny + 1, 0), order(grains.size());
  for (const Grain& g : grains) ++start[row(g) * nx + column(g) + 1];
  std::partial_sum(start.begin(), start.end(), start.begin());
  std::vector<int> next(start.begin(), start.end() - 1);
  for (int k = 0; k < static_cast<int>(grains.size()); ++k) order[next[row(grains[k]) * nx + column(grains[k])]++] = k;

  const auto interacting = [&](int i, int j) {
    const Grain &a = grains[i], &b = grains[j];
    const double dx = b.x - a.x, dy = b.y - a.y, contact = a.radius + b.radius, far = contact * reach;
    // The square settles all but the pairs within round-off of the reach or of coincidence, for
    // which hypot decides.
    const double d2 = dx * dx + dy * dy, c2 = contact * contact;
    if (d2 > far * far * (1 + 1e-9) && d2 > 1e-24 * c2 * (1 + 1e-9)) return false;
    if (d2 < far * far * (1 - 1e-9) && d2 > 1e-24 * c2 * (1 + 1e-9)) return true;
    const double distance = std::hypot(dx, dy);
    if (distance <= 1e-12 * contact)
      throw SceneError(fmt::format("grains {} and {} have coincident centres ({}, {})", i, j, a.x, a.y));
    return distance <= far;
  };
  // Grains i in [from, to): their pairs (i, j > i) in order.
  const auto search = [&](int from, int to, std::vector<Pair>& pairs) {
    std::vector<int> partners;
    for (int i = from; i < to; ++i) {
      partners.clear();
      const int ci = column(grains[i]), cj = row(grains[i]);
      for (int y = std::max(cj - 1, 0); y <= std::min(cj + 1, ny - 1); ++y)
        for (int x = std::max(ci - 1, 0); x <= std::min(ci + 1, nx - 1); ++x)
          for (int s = start[y * nx + x]; s < start[y * nx + x + 1]; ++s)
            if (order[s] > i && interacting(i, order[s])) partners.push_back(order[s]);
      std::ranges::sort(partners);
      for (int j : partners) pairs.push_back({i, j});
    }
  };
  const int count = static_cast<int>(grains.size());
  threads = count >= kParallelPairs ? std::clamp(threads, 1, 2) : 1;
  if (threads == 1) {
    std::vector<Pair> pairs;
    search(0, count, pairs);
    return pairs;
  }
  // Two halves of the ids at once, joined in order: the same list as one pass; an error is the one
  // the first half would have met first.
  std::vector<Pair> half[2];
  std::exception_ptr error[2];
  const auto run = [&](int k) {
    try {
      search(k == 0 ? 0 : count / 2, k == 0 ? count / 2 : count, half[k]);
    } catch (...) {
      error[k] = std::current_exception();
    }
  };
  std::thread second(run, 1);
  run(0);
  second.join();
  for (const auto& e : error)
    if (e) std::rethrow_exception(e);
  std::vector<Pair> pairs;
  pairs.reserve(half[0].size() + half[1].size());
  pairs.insert(pairs.end(), half[0].begin(), half[0].end());
  pairs.insert(pairs.end(), half[1].begin(), half[1].end());
  return pairs;
}

std::vector<int> select(const std::vector<Grain>& grains, const scene::Selection& selection,
                        const std::filesystem::path& scene_file, double wall_gap) {
  const std::string where = fmt::format("{}:{}", scene_file.string(), selection.line);
  const int n = static_cast<int>(grains.size());
  std::vector<int> ids;
  const auto keep_if = [&](auto&& keep) {
    for (int k = 0; k < n; ++k)
      if (keep(grains[k])) ids.push_back(k);
  };
  // `inward` grows away from the edge; a grain belongs to it within half its own radius.
  // Against a wall: `inward` of the surface point nearest it.
  const auto edge = [&](auto&& inward, double sign) {
    if (wall_gap >= 0) {
      const auto surface = [&](const Grain& g) { return inward(g) - sign * g.radius; };
      const double wall = std::ranges::min(grains | std::views::transform(surface));
      keep_if([&](const Grain& g) { return surface(g) - wall <= wall_gap * 2 * g.radius; });
      return;
    }
    const double extreme = std::ranges::min(grains | std::views::transform(inward));
    keep_if([&](const Grain& g) { return inward(g) - extreme <= g.radius / 2; });
  };
  using scene::SelectKind;
  switch (selection.kind) {
    case SelectKind::bottom: edge([](const Grain& g) { return g.y; }, 1); break;
    case SelectKind::top: edge([](const Grain& g) { return -g.y; }, 1); break;
    case SelectKind::left: edge([](const Grain& g) { return g.x; }, 1); break;
    case SelectKind::right: edge([](const Grain& g) { return -g.x; }, 1); break;
    case SelectKind::all: keep_if([](const Grain&) { return true; }); break;
    case SelectKind::ids:
      for (long id : selection.ids) {
        if (id < 0 || id >= n)
          throw SceneError(fmt::format("{}: key 'ids': grain {} does not exist (the assembly has {} grains, ids 0..{})",
                                       where, id, n, n - 1));
        ids.push_back(static_cast<int>(id));
      }
      std::ranges::sort(ids);
      ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
      break;
    case SelectKind::box: {
      const auto& [x0, y0, x1, y1] = selection.box;
      keep_if([&](const Grain& g) { return x0 <= g.x && g.x <= x1 && y0 <= g.y && g.y <= y1; });
      break;
    }
  }
  if (ids.empty())
    throw SceneError(fmt::format("{}: selection '{}' selects no grain", where, scene::to_string(selection.kind)));
  return ids;
}

}  // namespace lagrain::geometry

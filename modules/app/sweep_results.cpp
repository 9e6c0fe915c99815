// sweep.csv's columns after the parameters, and the chart of `lagrain sweep`: what it reads of each
// finished run folder (path.csv, model/broken.csv, summary.txt) and how one column is drawn.
module;
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.output;
import lagrain.render;

namespace fs = std::filesystem;

namespace lagrain::app {

const std::vector<std::string> sweep_columns{"reached_end", "final_lambda", "peak_reaction", "peak_lambda",
                                             "first_failure_lambda", "failures", "band_angle", "band_width",
                                             "critical_points", "seconds"};

std::vector<std::string> split_cells(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::stringstream in(s);
  for (std::string part; std::getline(in, part, sep);) out.push_back(part);
  if (!s.empty() && s.back() == sep) out.emplace_back();
  return out;
}

// What sweep.csv says of one finished run, read back from its folder.
std::vector<std::string> sweep_results(const fs::path& dir, int status, double seconds) {
  double final_lambda = NAN, peak = NAN, peak_lambda = NAN, first_failure = NAN, band_angle = NAN, band_width = NAN;
  int failures = 0, critical = 0;
  std::ifstream path(dir / "path.csv");
  std::string line;
  std::getline(path, line);
  while (std::getline(path, line)) {
    const auto c = split_cells(line, ',');
    if (c.size() < 11) continue;
    const double lambda = std::stod(c[1]), reaction = std::stod(c[6]);
    final_lambda = lambda;
    if (!(std::abs(reaction) <= std::abs(peak))) peak = reaction, peak_lambda = lambda;
    critical += c[10] == "limit" || c[10] == "bifurcation";
  }
  std::ifstream broken(dir / "model" / "broken.csv");
  std::getline(broken, line);
  while (std::getline(broken, line)) {
    const auto c = split_cells(line, ',');
    if (c.size() < 3) continue;
    ++failures;
    first_failure = std::fmin(first_failure, std::stod(c[2]));
  }
  std::ifstream summary(dir / "summary.txt");
  while (std::getline(summary, line)) {
    std::sscanf(line.c_str(), " band orientation %lf", &band_angle);
    std::sscanf(line.c_str(), " band width %lf", &band_width);
  }
  const auto num = [](double v) { return std::isfinite(v) ? output::number(v) : std::string(""); };
  return {status == 0 ? "1" : "0", num(final_lambda), num(peak), num(peak_lambda), num(first_failure),
          std::to_string(failures), num(band_angle), num(band_width), std::to_string(critical),
          fmt::format("{:.3f}", seconds)};
}

void sweep_chart(const fs::path& file, const std::string& title, const std::string& xlabel, const std::string& ylabel,
                 const std::vector<SweepPoint>& points) {
  std::map<std::string, render::Series> curves;
  for (const auto& p : points) {
    auto& s = curves[p.curve];
    s.name = p.curve;
    s.x.push_back(p.x);
    s.y.push_back(p.y.empty() ? NAN : std::stod(p.y));
    s.markers = true;
  }
  render::Chart chart{.title = title, .xlabel = xlabel, .ylabel = ylabel, .series = {}};
  const std::array<std::array<std::uint8_t, 3>, 6> colours{{{31, 119, 180}, {214, 39, 40}, {44, 160, 44},
                                                           {148, 103, 189}, {255, 127, 14}, {23, 190, 207}}};
  for (auto& [_, s] : curves) {
    s.color = colours[chart.series.size() % colours.size()];
    chart.series.push_back(std::move(s));
  }
  render::Renderer renderer(1280, 720);
  render::write_png(file, renderer.chart(chart));
}

}  // namespace lagrain::app

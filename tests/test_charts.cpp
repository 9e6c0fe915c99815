// Charts drawn by cairo: checked on their own layout (legend clear of the data, every text inside
// the image, titles that fit), on pixels, and on the files (SVG parses as XML, PDF is one, and the
// three formats are byte-identical from one run to the next).
#include <catch2/catch.hpp>

#include <sys/wait.h>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>
import lagrain.render;
import lagrain.testing;

using namespace lagrain::render;
namespace fs = std::filesystem;

namespace {

std::string bytes(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

bool overlaps(const Rect& a, const Rect& b) { return a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1; }

// Points everywhere in the four corners and along the top: no corner is free.
Chart crowded_chart() {
  Chart c;
  c.title = "a chart whose data fill every corner";
  c.xlabel = "x";
  c.ylabel = "y";
  Series a{"first series", {}, {}, {31, 119, 180}, false, true, true}, b{"second", {}, {}, {214, 39, 40}, true};
  for (int i = 0; i <= 40; ++i) {
    a.x.push_back(i), a.y.push_back(i % 2 ? 10.0 : 0.0);  // zig-zag over the whole plot
    b.x.push_back(i), b.y.push_back(5 + 5 * std::sin(i));
  }
  c.series = {a, b};
  return c;
}

// The work-precision shape: points down to the lower right, a title longer than the image.
Chart falling_chart() {
  Chart c;
  c.title = "shear-square: error = max|R - R_ref| / max|R_ref|, R linear between steps, with a long explanation "
            "that cannot fit on one line of this chart";
  c.xlabel = "seconds";
  c.ylabel = "error";
  c.log_x = c.log_y = true;
  const std::array<std::uint8_t, 3> colors[] = {{31, 119, 180}, {255, 127, 14}, {44, 160, 44}};
  for (int s = 0; s < 3; ++s) {
    Series series{"sweep " + std::to_string(s), {}, {}, colors[s], false, true, true};
    for (int k = 0; k < 7; ++k) series.x.push_back(0.004 * std::pow(2.0, k) * (1 + s)), series.y.push_back(1e-2 / std::pow(4.0, k));
    c.series.push_back(series);
  }
  return c;
}

int shell(const std::string& command) {
  const int raw = std::system(command.c_str());
  return WIFEXITED(raw) ? WEXITSTATUS(raw) : 128;
}

}  // namespace

TEST_CASE("ChartLegendCoversNoPlottedPoint", "[charts]") {
  for (const Chart& chart : {falling_chart(), crowded_chart()}) {
    INFO(chart.title);
    CHECK(lagrain::testing::legend_fault(chart, chart_layout(chart, 1280, 720)) == "");
  }
  // The zig-zag leaves no free place inside: the legend goes beside the plot.
  const ChartLayout crowded = chart_layout(crowded_chart(), 1280, 720);
  CHECK(crowded.legend_outside);
  CHECK(crowded.legend.x0 >= crowded.plot.x1);
  CHECK(!chart_layout(falling_chart(), 1280, 720).legend_outside);
}

TEST_CASE("ChartTextIsInsideTheImageAndTitlesFit", "[charts]") {
  for (const auto [w, h] : {std::array{1280, 720}, std::array{640, 400}, std::array{320, 240}}) {
    const Chart chart = falling_chart();
    const ChartLayout l = chart_layout(chart, w, h);
    INFO(w << "x" << h);
    int title_lines = 0;
    for (const TextBox& t : l.texts)
      if (t.role == TextRole::title) {
        ++title_lines;
        CHECK(!overlaps(t.box, l.plot));
      }
    // Too long for one line below 1000 px: shrunk, then wrapped, each line within the image.
    CHECK(title_lines >= (w < 1000 ? 2 : 1));
    CHECK(lagrain::testing::text_fault(l) == "");
    CHECK(!l.legend.empty());
  }
  Chart short_title = falling_chart();
  short_title.title = "short";
  const ChartLayout l = chart_layout(short_title, 1280, 720);
  CHECK(std::count_if(l.texts.begin(), l.texts.end(), [](const TextBox& t) { return t.role == TextRole::title; }) == 1);
}

TEST_CASE("ChartTextIsAntialiasedInk", "[charts]") {
  const Chart chart = falling_chart();
  const ChartLayout l = chart_layout(chart, 640, 400);
  const Image image = draw_chart(chart, 640, 400);
  // Inside the first title line: dark ink and grey edge pixels (antialiasing), nothing coloured.
  const Rect t = l.texts.front().box;
  REQUIRE(l.texts.front().role == TextRole::title);
  int dark = 0, grey = 0;
  for (int y = int(t.y0); y < int(t.y1); ++y)
    for (int x = int(t.x0); x < int(t.x1); ++x) {
      const std::uint8_t* p = &image.rgb[(std::size_t(y) * image.width + x) * 3];
      dark += p[0] < 80;
      grey += p[0] > 100 && p[0] < 200 && p[0] == p[1] && p[1] == p[2];
    }
  CHECK(dark > 50);
  CHECK(grey > 20);
}

TEST_CASE("ChartFilesArePngSvgAndPdfAndRepeatByteForByte", "[charts]") {
  const lagrain::testing::TempDir dir;
  write_chart(dir.path / "a" , falling_chart(), 800, 500);
  write_chart(dir.path / "b.png", falling_chart(), 800, 500);  // an extension is replaced
  for (const char* format : {".png", ".svg", ".pdf"}) {
    INFO(format);
    REQUIRE(fs::exists(dir.path / (std::string("a") + format)));
    CHECK(bytes(dir.path / (std::string("a") + format)) == bytes(dir.path / (std::string("b") + format)));
    CHECK(!fs::exists(dir.path / (std::string("a") + format + ".tmp")));
  }
  const Image png = read_png(dir.path / "a.png");
  CHECK(png.width == 800);
  CHECK(png.rgb == draw_chart(falling_chart(), 800, 500).rgb);
  CHECK(bytes(dir.path / "a.pdf").rfind("%PDF-", 0) == 0);
  // The SVG parses as XML, is 800x500 and carries the drawing (paths, glyphs).
  const std::string svg = (dir.path / "a.svg").string();
  CHECK(shell("/usr/bin/python3 -c \"import sys, xml.etree.ElementTree as E; r = E.parse(sys.argv[1]).getroot(); "
              "sys.exit(0 if r.tag.endswith('svg') and r.get('width').startswith('800') and "
              "len(list(r.iter('{http://www.w3.org/2000/svg}path'))) > 20 else 1)\" '" + svg + "'") == 0);
  std::ofstream(dir.path / "broken.svg") << bytes(dir.path / "a.svg").substr(0, 300);
  CHECK(shell("/usr/bin/python3 -c \"import sys, xml.etree.ElementTree as E; E.parse(sys.argv[1])\" '" +
              (dir.path / "broken.svg").string() + "' 2>/dev/null") != 0);  // the check can fail
}

TEST_CASE("TextIsDrawnWithTheFixedFontFile", "[charts]") {
  CHECK(fs::exists(font_file()));
  CHECK(font_file().filename() == "DejaVuSans.ttf");
}

TEST_CASE("AnEventSqueezedAgainstTheLeftEdgePutsXOnALogAxis", "[charts]") {
  // Euler's column: the bifurcation at lambda = 5e-8, then the buckled branch up to lambda = 1.
  auto euler = [](double event) {
    Chart c;
    c.xlabel = "lambda";
    c.auto_log_x = true;
    Series path{"stable", {0, event}, {0, 0.0185}, {31, 119, 180}};
    for (int k = 1; k <= 40; ++k) path.x.push_back(0.025 * k), path.y.push_back(0.0185 + 0.003 * k / 40.0);
    c.series = {path, Series{"bifurcation", {event}, {0.0185}, {44, 160, 44}, false, false, true}};
    return c;
  };
  const ChartLayout squeezed = chart_layout(euler(5e-8), 1280, 720);
  CHECK(squeezed.log_x);
  CHECK(std::any_of(squeezed.texts.begin(), squeezed.texts.end(),
                    [](const TextBox& t) { return t.role == TextRole::xlabel && t.text == "lambda (log scale)"; }));
  // On it the event sits well inside the plot, not on its left edge.
  const Point mark = squeezed.runs[1][0][0];
  CHECK(mark[0] - squeezed.plot.x0 > 0.05 * (squeezed.plot.x1 - squeezed.plot.x0));
  CHECK(!chart_layout(euler(0.3), 1280, 720).log_x);  // an event in view: linear
  Chart off = euler(5e-8);
  off.auto_log_x = false;
  CHECK(!chart_layout(off, 1280, 720).log_x);
  Chart negative = euler(5e-8);
  negative.series[0].x.push_back(-0.5), negative.series[0].y.push_back(0);
  CHECK(!chart_layout(negative, 1280, 720).log_x);  // a log axis could not show it
}

TEST_CASE("FigurePanelsSitSideBySideEachLaidOutInItsOwnShare", "[charts]") {
  const Figure figure{{crowded_chart(), falling_chart()}, {3, 2}};
  const FigureLayout f = figure_layout(figure, 1280, 720);
  REQUIRE(f.panels.size() == 2);
  CHECK(f.panels[0].x0 == 0);
  CHECK(f.panels[0].x1 == f.panels[1].x0);  // adjacent, whole pixels
  CHECK(f.panels[1].x1 == 1280);
  CHECK(f.panels[0].x1 == 768);             // 3 : 2
  for (std::size_t k = 0; k < 2; ++k) {
    INFO("panel " << k);
    CHECK(f.charts[k].width == f.panels[k].x1 - f.panels[k].x0);
    CHECK(lagrain::testing::text_fault(f.charts[k]) == "");
    CHECK(lagrain::testing::legend_fault(figure.panels[k], f.charts[k]) == "");
  }
  // The second panel's title is drawn in its own place: ink there, right of the first panel.
  const Image image = draw_figure(figure, 1280, 720);
  const Rect t = f.charts[1].texts.front().box;
  REQUIRE(f.charts[1].texts.front().role == TextRole::title);
  int dark = 0;
  for (int y = int(t.y0); y < int(t.y1); ++y)
    for (int x = int(f.panels[1].x0 + t.x0); x < int(f.panels[1].x0 + t.x1); ++x) dark += image.rgb[(std::size_t(y) * 1280 + x) * 3] < 80;
  CHECK(dark > 50);
  CHECK_THROWS(figure_layout(Figure{{falling_chart()}, {1, 2}}, 640, 400));
}

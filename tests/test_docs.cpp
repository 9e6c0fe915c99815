// The documentation against the program: docs/keys.md holds the program's own table of scene keys,
// byte for byte, and every link of the README and docs/ leads to a file (and heading) that exists.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.testing;

namespace fs = std::filesystem;
using lagrain::testing::read;

namespace {

const fs::path source = LAGRAIN_SOURCE_DIR;

// The text between the line that starts with `begin` and the line that starts with `end`.
std::string between(const std::string& text, const std::string& begin, const std::string& end) {
  const auto from = text.find("\n" + begin);
  const auto line = text.find('\n', from + 1);
  const auto to = text.find("\n" + end, line);
  if (from == std::string::npos || line == std::string::npos || to == std::string::npos) return "(no markers)";
  return text.substr(line + 1, to + 1 - (line + 1));
}

// The text of a Markdown file outside fenced code blocks and inline code spans (links there are not links).
std::string prose(const std::string& text) {
  std::istringstream in(text);
  std::string out;
  bool fenced = false;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("```", 0) == 0) fenced = !fenced;
    else if (!fenced) out += std::regex_replace(line, std::regex("`[^`]*`"), "") + "\n";
  }
  return out;
}

// GitHub's anchor of a heading: lower case, spaces to hyphens, other punctuation dropped; repeats get -1, -2.
std::set<std::string> anchors(const std::string& text) {
  std::set<std::string> out;
  std::map<std::string, int> seen;
  std::istringstream in(text);
  bool fenced = false;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("```", 0) == 0) fenced = !fenced;
    if (fenced || line.empty() || line[0] != '#') continue;
    const std::string title = line.substr(line.find_first_not_of('#'));
    std::string slug;
    for (const unsigned char c : title.substr(title.find_first_not_of(' ')))
      if (std::isalnum(c) || c == '-' || c == '_') slug += static_cast<char>(std::tolower(c));
      else if (c == ' ') slug += '-';
    const int n = seen[slug]++;
    out.insert(n == 0 ? slug : slug + "-" + std::to_string(n));
  }
  return out;
}

}  // namespace

TEST_CASE("EveryLinkOfTheReadmeAndTheDocsLeadsToAFileAndHeadingThatExist") {
  std::vector<fs::path> pages{source / "README.md", source / "gallery" / "README.md"};
  for (const auto& e : fs::directory_iterator(source / "docs"))
    if (e.path().extension() == ".md") pages.push_back(e.path());
  std::set<std::string> from_readme;
  int links = 0;
  for (const auto& page : pages) {
    const std::string text = prose(read(page));
    const std::regex link(R"(\]\(([^)\s]+)\))");
    for (auto it = std::sregex_iterator(text.begin(), text.end(), link); it != std::sregex_iterator(); ++it) {
      const std::string target = (*it)[1];
      if (target.rfind("http://", 0) == 0 || target.rfind("https://", 0) == 0) continue;
      ++links;
      INFO(page.filename().string() << ": " << target);
      const auto hash = target.find('#');
      const fs::path file = hash == 0 ? page : (page.parent_path() / target.substr(0, hash)).lexically_normal();
      CHECK(fs::exists(file));
      if (hash != std::string::npos && fs::exists(file)) CHECK(anchors(read(file)).count(target.substr(hash + 1)) == 1);
      if (page.filename() == "README.md" && page.parent_path() == source) from_readme.insert(fs::relative(file, source).string());
    }
  }
  CHECK(links > 50);
  for (const char* doc : {"docs/guide.md", "docs/model.md", "docs/performance.md", "docs/design.md", "docs/keys.md"})
    CHECK(from_readme.count(doc) == 1);
}

TEST_CASE("DocsKeysHoldsTheProgramsTable") {
  INFO("regenerate with tools/update-docs");
  CHECK(between(read(source / "docs" / "keys.md"), "<!-- keys: begin", "<!-- keys: end") ==
        lagrain::scene::keys_text(true));
  // And the command prints that same table.
  const lagrain::testing::TempDir dir;
  const auto r = lagrain::testing::run_binary(dir, "keys --markdown");
  CHECK(r.status == 0);
  CHECK(r.out == lagrain::scene::keys_text(true));
}

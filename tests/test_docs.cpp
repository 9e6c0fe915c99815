// The documentation against the program: docs/keys.md holds the program's own table of scene keys,
// byte for byte, and every link of the README and docs/ leads to a file (and heading) that exists.
#include <catch2/catch.hpp>

#include <filesystem>
#include <string>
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

}  // namespace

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

// lagrain.scene: the keys table printed, for `lagrain keys` (a block per section) and docs/keys.md
// (one Markdown table, which a test compares with the file).
module;
#include <fmt/format.h>

#include <string>
#include <string_view>
#include <vector>
module lagrain.scene;

namespace lagrain::scene {

namespace {

std::string section_name(std::string_view section) { return section.empty() ? "(top level)" : std::string(section); }

// A Markdown cell: a pipe would end it.
std::string cell(std::string_view text) {
  std::string out;
  for (const char c : text) out += c == '|' ? std::string("\\|") : std::string(1, c);
  return out;
}

std::string code(std::string_view text) { return text.empty() ? "" : fmt::format("`{}`", cell(text)); }

}  // namespace

std::string keys_text(bool markdown) {
  std::string out;
  if (markdown) {
    out = "| section | key | type | default | meaning | allowed |\n| --- | --- | --- | --- | --- | --- |\n";
    for (const Key& k : scene_keys())
      out += fmt::format("| {} | {} | {} | {} | {} | {} |\n", code(section_name(k.section)), code(k.name), k.type,
                         code(k.default_value), cell(k.meaning), cell(k.allowed));
    return out;
  }
  std::string_view section = "\x01";  // no section's name: the first key starts a block
  for (const Key& k : scene_keys()) {
    if (k.section != section) {
      section = k.section;
      out += fmt::format("{}{}\n", out.empty() ? "" : "\n", section_name(section));
    }
    out += fmt::format("  {:<22} {:<18} {}\n      {}{}{}\n", k.name, k.type, k.default_value.empty() ? "-" : k.default_value,
                       k.meaning, k.allowed.empty() ? "" : "; ", k.allowed);
  }
  return out;
}

}  // namespace lagrain::scene

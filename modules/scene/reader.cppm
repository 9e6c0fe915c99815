// lagrain.scene:reader — the toml++ tree under validation: a Value or Table knows its dotted key
// name and source line, so every check can say "FILE:LINE: key 'NAME': what is wrong"; unknown keys
// get a suggestion. Internal to lagrain.scene (scene.cpp reads the scene's tables with it).
module;
#include <fmt/format.h>
#include <toml++/toml.h>

#include <algorithm>
#include <concepts>
#include <cstdint>
#include <initializer_list>
#include <iterator>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>
module lagrain.scene:reader;
import lagrain.options;

namespace lagrain::scene::reader {

// Throws SceneError("FILE:LINE: WHAT"); defined in scene.cpp, beside SceneError's interface.
[[noreturn]] void fail_at(std::string_view file, std::uint32_t line, std::string_view what);

using options::above;
using options::at_least;
using options::between;
using options::Range;

// A scene-file spelling and the enum value it stands for.
template <class E>
struct Choice {
  std::string_view name;
  E value;
};

template <class E, std::size_t N>
std::string_view name_of(const Choice<E> (&choices)[N], E value) {
  return std::ranges::find(choices, value, &Choice<E>::value)->name;
}

// "\"a\", \"b\", \"c\"": the spellings of a choice, as messages and the keys table list them.
template <class E, std::size_t N>
std::string quoted_names(const Choice<E> (&choices)[N]) {
  std::string names;
  for (const auto& c : choices) names += fmt::format("{}\"{}\"", names.empty() ? "" : ", ", c.name);
  return names;
}

std::string_view type_name(const toml::node& node) {
  switch (node.type()) {
    case toml::node_type::table: return "a table";
    case toml::node_type::array: return "an array";
    case toml::node_type::string: return "a string";
    case toml::node_type::integer: return "an integer";
    case toml::node_type::floating_point: return "a float";
    case toml::node_type::boolean: return "a boolean";
    case toml::node_type::date: return "a date";
    case toml::node_type::time: return "a time";
    case toml::node_type::date_time: return "a date-time";
    case toml::node_type::none: break;
  }
  return "nothing";
}

std::size_t edit_distance(std::string_view a, std::string_view b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j < row.size(); ++j) row[j] = j;
  for (std::size_t i = 0; i < a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i + 1;
    for (std::size_t j = 0; j < b.size(); ++j)
      row[j + 1] = std::min({row[j + 1] + 1, row[j] + 1, std::exchange(diagonal, row[j + 1]) + (a[i] != b[j])});
  }
  return row.back();
}

class Table;

// One TOML value and its dotted name, so that every check can say "FILE:LINE: key 'NAME': ...".
class Value {
 public:
  Value(const toml::node& node, std::string name, std::string_view file)
      : node_(&node), name_(std::move(name)), file_(file) {}

  std::uint32_t line() const { return node_->source().begin.line; }
  [[noreturn]] void fail(std::string_view what) const {
    fail_at(file_, line(), fmt::format("key '{}': {}", name_, what));
  }

  // Integers are welcome where a float is expected; the reverse would hide a typo.
  double number(Range range = {}) const {
    double v = 0;
    if (const auto* i = node_->as_integer()) v = static_cast<double>(i->get());
    else if (const auto* f = node_->as_floating_point()) v = f->get();
    else wrong_type("a number");
    if (!std::isfinite(v)) fail(fmt::format("must be a finite number, got {}", v));
    if (!range.contains(v)) fail(fmt::format("must be a number {}, got {}", range.text(), v));
    return v;
  }
  std::int64_t integer(Range range) const {
    const std::int64_t i = as<std::int64_t>("an integer");
    if (!range.contains(static_cast<double>(i))) fail(fmt::format("must be an integer {}, got {}", range.text(), i));
    return i;
  }
  bool boolean() const { return as<bool>("a boolean"); }
  std::string string() const { return as<std::string>("a string"); }
  template <class E, std::size_t N>
  E choice(const Choice<E> (&choices)[N]) const {
    const std::string s = string();
    if (const auto* c = std::ranges::find(choices, s, &Choice<E>::name); c != std::end(choices)) return c->value;
    fail(fmt::format("must be one of {}, got \"{}\"", quoted_names(choices), s));
  }
  // Array items, named "KEY[1]", "KEY[2]", ...
  std::vector<Value> elements() const {
    const auto* array = node_->as_array();
    if (!array) wrong_type("an array");
    std::vector<Value> items;
    for (std::size_t k = 0; k < array->size(); ++k)
      items.emplace_back((*array)[k], fmt::format("{}[{}]", name_, k + 1), file_);
    return items;
  }
  Table table() const;

 private:
  [[noreturn]] void wrong_type(std::string_view expected) const {
    fail(fmt::format("expected {}, got {}", expected, type_name(*node_)));
  }
  template <class T>
  const T& as(std::string_view expected) const {
    const auto* v = node_->as<T>();
    if (!v) wrong_type(expected);
    return v->get();
  }
  const toml::node* node_;
  std::string name_;
  std::string_view file_;
};

// A TOML table under validation: its keys are checked against a list, then read one by one.
class Table {
 public:
  Table(const toml::table& table, std::string name, std::string_view file)
      : table_(&table), name_(std::move(name)), file_(file) {}

  std::string qualified(std::string_view key) const {
    return name_.empty() ? std::string(key) : fmt::format("{}.{}", name_, key);
  }
  [[noreturn]] void fail(std::string_view what) const {
    fail_at(file_, table_->source().begin.line, fmt::format("{}: {}", name_, what));
  }

  // Reports the unknown key that comes first in the file, since tables iterate in key order; `valid`
  // are the keys of the table's section in the keys table (scene_keys()), and the message lists them.
  void allow(const std::vector<std::string_view>& valid) const {
    const toml::key* unknown = nullptr;
    for (auto&& [key, node] : *table_)
      if (std::ranges::find(valid, key.str()) == valid.end() &&
          (!unknown || key.source().begin.line < unknown->source().begin.line))
        unknown = &key;
    if (!unknown) return;
    const std::string_view k = unknown->str();
    const auto distance = [&](std::string_view v) { return edit_distance(k, v); };
    const std::string_view nearest = std::ranges::min(valid, {}, distance);
    const std::size_t d = distance(nearest);
    const std::string hint = d <= 2 && d < k.size() ? fmt::format("did you mean '{}'? ", nearest) : "";
    fail_at(file_, unknown->source().begin.line,
            fmt::format("unknown key '{}' ({}valid keys: {})", qualified(k), hint, fmt::join(valid, ", ")));
  }

  std::optional<Value> get(std::string_view key) const {
    const toml::node* node = table_->get(key);
    if (!node) return std::nullopt;
    return Value(*node, qualified(key), file_);
  }
  // `context` says why the key is needed, e.g. `lattice = "file"`; empty when always needed.
  Value require(std::string_view key, std::string_view context) const {
    if (auto v = get(key)) return *v;
    fail_at(file_, table_->source().begin.line,
            fmt::format("key '{}': required{}{}", qualified(key), context.empty() ? "" : " with ", context));
  }
  void forbid(std::string_view key, bool forbidden, std::string_view context) const {
    if (auto v = get(key); v && forbidden) v->fail(fmt::format("has no meaning with {}", context));
  }
  std::optional<Table> table(std::string_view key) const {
    if (auto v = get(key)) return v->table();
    return std::nullopt;
  }
  // The tables of `[[key]]`, named "key[1]", "key[2]", ...
  std::vector<Table> tables(std::string_view key) const {
    std::vector<Table> result;
    if (auto v = get(key))
      for (const Value& item : v->elements()) result.push_back(item.table());
    return result;
  }

  // Typed readers: `out` keeps its default when the key is absent.
  void read(std::string_view key, double& out, Range range = {}) const {
    if (auto v = get(key)) out = v->number(range);
  }
  void read(std::string_view key, std::optional<double>& out) const {
    if (auto v = get(key)) out = v->number();
  }
  template <std::integral T>
  void read(std::string_view key, T& out, Range range) const {
    if (auto v = get(key)) {
      const std::int64_t i = v->integer(range);
      if (std::cmp_greater(i, std::numeric_limits<T>::max()))
        v->fail(fmt::format("must be an integer <= {}, got {}", std::numeric_limits<T>::max(), i));
      if (std::cmp_less(i, std::numeric_limits<T>::min()))
        v->fail(fmt::format("must be an integer >= {}, got {}", std::numeric_limits<T>::min(), i));
      out = static_cast<T>(i);
    }
  }
  void read(std::string_view key, bool& out) const {
    if (auto v = get(key)) out = v->boolean();
  }
  void read(std::string_view key, std::string& out) const {
    if (auto v = get(key)) out = v->string();
  }
  template <class E, std::size_t N>
  void read(std::string_view key, E& out, const Choice<E> (&choices)[N]) const {
    if (auto v = get(key)) out = v->choice(choices);
  }

 private:
  const toml::table* table_;
  std::string name_;
  std::string_view file_;
};

Table Value::table() const {
  const auto* t = node_->as_table();
  if (!t) wrong_type("a table");
  return Table(*t, name_, file_);
}

}  // namespace lagrain::scene::reader

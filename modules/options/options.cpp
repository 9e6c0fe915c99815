// lagrain.options implementation: the messages of a bad option, worded once.
module;
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <string_view>
#include <fmt/format.h>
module lagrain.options;

namespace lagrain::options {

OptionError::OptionError(std::string key, std::string problem)
    : std::invalid_argument(fmt::format("{}: {}", key, problem)), key_(std::move(key)), problem_(std::move(problem)) {}

std::string Range::text() const {
  constexpr double inf = std::numeric_limits<double>::infinity();
  if (hi == inf) return fmt::format("{} {}", lo_open ? ">" : ">=", lo);
  if (lo == -inf) return fmt::format("{} {}", hi_open ? "<" : "<=", hi);
  return fmt::format("in {}{}, {}{}", lo_open ? '(' : '[', lo, hi, hi_open ? ')' : ']');
}

Range at_least(double lo) { return {lo, std::numeric_limits<double>::infinity()}; }
Range above(double lo) { return {lo, std::numeric_limits<double>::infinity(), true}; }
Range between(double lo, double hi, bool lo_open, bool hi_open) { return {lo, hi, lo_open, hi_open}; }

void check_number(std::string_view key, double value, Range range) {
  if (!std::isfinite(value)) throw OptionError(std::string(key), fmt::format("must be a finite number, got {}", value));
  if (!range.contains(value))
    throw OptionError(std::string(key), fmt::format("must be a number {}, got {}", range.text(), value));
}

void check_integer(std::string_view key, std::int64_t value, Range range) {
  if (!range.contains(static_cast<double>(value)))
    throw OptionError(std::string(key), fmt::format("must be an integer {}, got {}", range.text(), value));
}

}  // namespace lagrain::options

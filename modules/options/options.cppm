// lagrain.options — what every options struct's validate() shares: one error type naming the key,
// and range checks whose wording the scene reader repeats verbatim (so a bad value reads the same
// from a scene file, a command or a direct call). Imports nothing.
module;
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <string_view>
export module lagrain.options;

export namespace lagrain::options {

// A bad option: key is its scene spelling ("path.step"), problem what is wrong with its value
// ("must be a number > 0, got -1"); what() is "KEY: PROBLEM".
class OptionError : public std::invalid_argument {
 public:
  OptionError(std::string key, std::string problem);
  const std::string& key() const { return key_; }
  const std::string& problem() const { return problem_; }

 private:
  std::string key_, problem_;
};

// Accepted values of a numeric option; infinite bounds are left out of messages.
struct Range {
  double lo = -std::numeric_limits<double>::infinity(), hi = std::numeric_limits<double>::infinity();
  bool lo_open = false, hi_open = false;
  bool contains(double v) const { return (lo_open ? v > lo : v >= lo) && (hi_open ? v < hi : v <= hi); }
  std::string text() const;  // "> 0", "in [1, 5]", ...
};
Range at_least(double lo);
Range above(double lo);
Range between(double lo, double hi, bool lo_open = false, bool hi_open = false);

// Throws OptionError(key, "must be a finite number, got V" / "must be a number RANGE, got V").
void check_number(std::string_view key, double value, Range range = {});
// Throws OptionError(key, "must be an integer RANGE, got V").
void check_integer(std::string_view key, std::int64_t value, Range range);

}  // namespace lagrain::options

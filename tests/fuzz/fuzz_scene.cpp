// libFuzzer target: any text, read as a scene and, when it parses, built into a model, ends in a
// scene or a SceneError, never in a crash, a sanitizer report, a hang or another exception.
// Built by tools/fuzz (CMake option LAGRAIN_FUZZ); run from a folder holding packing.csv.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <system_error>
import lagrain.scene;
import lagrain.assembly;

namespace {

// Model building is O(n) but not free; a large lattice says nothing a small one does not.
constexpr double max_grains = 2000;
constexpr int max_jammed = 40;

// Packing files only from the fuzzing folder and small: elsewhere the fuzzer could name /proc or a
// huge file, which would be a test of the machine, not of the reader.
bool packing_allowed(const std::filesystem::path& file) {
  std::error_code ec;
  const auto here = std::filesystem::current_path(ec);
  const auto inside = std::filesystem::relative(file, here, ec);
  return !ec && !inside.empty() && *inside.begin() != ".." && std::filesystem::file_size(file, ec) <= 100000 && !ec;
}


}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace lagrain;
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const scene::Scene s = scene::parse_scene(text, "fuzz.toml");
    if (s.grains.lattice == scene::Lattice::file ? !packing_allowed(s.grains.file)
                                                 : static_cast<double>(s.grains.nx) * s.grains.ny > max_grains)
      return 0;
    // The jammed generator minimises dozens of times: a few grains exercise all of it.
    if (s.grains.lattice == scene::Lattice::jammed && s.grains.count > max_jammed) return 0;
    assembly::build_model(s);
  } catch (const scene::SceneError&) {
  }
  return 0;
}

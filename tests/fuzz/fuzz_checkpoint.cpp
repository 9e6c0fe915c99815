// libFuzzer target: any bytes, read as checkpoint.bin of a small membrane with failures, end in a
// Checkpoint that fits the model or a CheckpointError, never in a crash, a sanitizer report, a
// hang or another exception. Bytes that do not start with the checkpoint's magic are framed as a
// payload with a valid header first, so the fuzzer reaches the payload reader past the checksums.
// Built by tools/fuzz (CMake option LAGRAIN_FUZZ); seeds in tests/fuzz/checkpoint/ (a checkpoint
// of kScene written by `lagrain run`, and its payload alone).
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.output;

namespace {

// The model the seeds belong to: keep it the scene of tests/fuzz/checkpoint/scene.toml.
constexpr const char* kScene = R"([grains]
lattice = "hexagonal"
nx = 5
ny = 3
[failure]
stretch = 0.02
[[constraint]]
select = "left"
ux = 0.0
uy = 0.0
rotation = 0.0
[[constraint]]
select = "right"
ux = 0.3
[path]
step = 0.1
[render]
frames = false
)";

const lagrain::assembly::Model& model() {
  static const lagrain::assembly::Model m = lagrain::assembly::build_model(lagrain::scene::parse_scene(kScene, "fuzz.toml"));
  return m;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace lagrain;
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  try {
    if (bytes.starts_with("LGRNCKPT")) output::parse_checkpoint(bytes, model(), "fuzz.bin");
    else output::parse_checkpoint(output::frame_payload(bytes, model()), model(), "fuzz.bin");
  } catch (const output::CheckpointError&) {
  }
  return 0;
}

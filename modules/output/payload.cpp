// The checkpoint's payload is the path state's own versioned serialisation (continuation); output
// frames it (checkpoint.cpp) and keeps these names for its callers and the fuzzer.
module;
#include <string>
#include <string_view>
module lagrain.output;

namespace lagrain::output {

std::string serialize(const continuation::Checkpoint& c) { return continuation::serialize(c); }

continuation::Checkpoint deserialize(std::string_view bytes) { return continuation::deserialize(bytes); }

}  // namespace lagrain::output

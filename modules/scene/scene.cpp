module;
#include <filesystem>
#include <string>
module lagrain.scene;
namespace lagrain::scene {
Scene parse_scene(const std::string&, const std::filesystem::path& file) { throw SceneError(file.string() + ": not implemented"); }
Scene load_scene(const std::filesystem::path& file) { return parse_scene("", file); }
}

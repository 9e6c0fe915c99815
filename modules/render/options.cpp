// lagrain.render.options implementation: the ranges of [render].
module;
module lagrain.render.options;

namespace lagrain::render {

void RenderOptions::validate() const {
  using namespace lagrain::options;
  check_integer("render.width", width, between(16, 16384));
  check_integer("render.height", height, between(16, 16384));
  if (color < ColorField::energy || color > ColorField::rotation)
    throw OptionError("render.color", "unknown colour field");
}

}  // namespace lagrain::render

// lagrain.render.options — what the pictures of a run are, beside the renderer: the scene reader
// fills it from [render], and the reader and the app's drawing both go through its validate().
module;
export module lagrain.render.options;
export import lagrain.options;

export namespace lagrain::render {

enum class ColorField { energy, stretch, bend, slide, rotation };

struct RenderOptions {
  bool frames = true;           // one PNG per converged step
  ColorField color = ColorField::energy;
  int width = 1280;             // pixels, in [16, 16384] (OSMesa's own limit is above)
  int height = 720;             // pixels, in [16, 16384]

  // Throws options::OptionError naming the first bad key ("render.width").
  void validate() const;
};

}  // namespace lagrain::render

// lagrain.render implementation: GL (OSMesa on llvmpipe) draws the discs and line segments;
// text, colour bar, axes and the PNG/APNG encoding are done on the CPU.
module;
#define GL_GLEXT_PROTOTYPES
#include <GL/gl.h>
#include <GL/glext.h>
#include <GL/osmesa.h>
#include <fmt/format.h>
#include <png.h>
#include <zlib.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <csetjmp>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>
module lagrain.render;
import lagrain.io;

namespace lagrain::render {
namespace {

// Viridis (Smith & van der Walt, matplotlib colormaps, CC0), 256 entries.
constexpr float kViridis[256][3] = {
    {0.267004f, 0.004874f, 0.329415f}, {0.268510f, 0.009605f, 0.335427f}, {0.269944f, 0.014625f, 0.341379f},
    {0.271305f, 0.019942f, 0.347269f}, {0.272594f, 0.025563f, 0.353093f}, {0.273809f, 0.031497f, 0.358853f},
    {0.274952f, 0.037752f, 0.364543f}, {0.276022f, 0.044167f, 0.370164f}, {0.277018f, 0.050344f, 0.375715f},
    {0.277941f, 0.056324f, 0.381191f}, {0.278791f, 0.062145f, 0.386592f}, {0.279566f, 0.067836f, 0.391917f},
    {0.280267f, 0.073417f, 0.397163f}, {0.280894f, 0.078907f, 0.402329f}, {0.281446f, 0.084320f, 0.407414f},
    {0.281924f, 0.089666f, 0.412415f}, {0.282327f, 0.094955f, 0.417331f}, {0.282656f, 0.100196f, 0.422160f},
    {0.282910f, 0.105393f, 0.426902f}, {0.283091f, 0.110553f, 0.431554f}, {0.283197f, 0.115680f, 0.436115f},
    {0.283229f, 0.120777f, 0.440584f}, {0.283187f, 0.125848f, 0.444960f}, {0.283072f, 0.130895f, 0.449241f},
    {0.282884f, 0.135920f, 0.453427f}, {0.282623f, 0.140926f, 0.457517f}, {0.282290f, 0.145912f, 0.461510f},
    {0.281887f, 0.150881f, 0.465405f}, {0.281412f, 0.155834f, 0.469201f}, {0.280868f, 0.160771f, 0.472899f},
    {0.280255f, 0.165693f, 0.476498f}, {0.279574f, 0.170599f, 0.479997f}, {0.278826f, 0.175490f, 0.483397f},
    {0.278012f, 0.180367f, 0.486697f}, {0.277134f, 0.185228f, 0.489898f}, {0.276194f, 0.190074f, 0.493001f},
    {0.275191f, 0.194905f, 0.496005f}, {0.274128f, 0.199721f, 0.498911f}, {0.273006f, 0.204520f, 0.501721f},
    {0.271828f, 0.209303f, 0.504434f}, {0.270595f, 0.214069f, 0.507052f}, {0.269308f, 0.218818f, 0.509577f},
    {0.267968f, 0.223549f, 0.512008f}, {0.266580f, 0.228262f, 0.514349f}, {0.265145f, 0.232956f, 0.516599f},
    {0.263663f, 0.237631f, 0.518762f}, {0.262138f, 0.242286f, 0.520837f}, {0.260571f, 0.246922f, 0.522828f},
    {0.258965f, 0.251537f, 0.524736f}, {0.257322f, 0.256130f, 0.526563f}, {0.255645f, 0.260703f, 0.528312f},
    {0.253935f, 0.265254f, 0.529983f}, {0.252194f, 0.269783f, 0.531579f}, {0.250425f, 0.274290f, 0.533103f},
    {0.248629f, 0.278775f, 0.534556f}, {0.246811f, 0.283237f, 0.535941f}, {0.244972f, 0.287675f, 0.537260f},
    {0.243113f, 0.292092f, 0.538516f}, {0.241237f, 0.296485f, 0.539709f}, {0.239346f, 0.300855f, 0.540844f},
    {0.237441f, 0.305202f, 0.541921f}, {0.235526f, 0.309527f, 0.542944f}, {0.233603f, 0.313828f, 0.543914f},
    {0.231674f, 0.318106f, 0.544834f}, {0.229739f, 0.322361f, 0.545706f}, {0.227802f, 0.326594f, 0.546532f},
    {0.225863f, 0.330805f, 0.547314f}, {0.223925f, 0.334994f, 0.548053f}, {0.221989f, 0.339161f, 0.548752f},
    {0.220057f, 0.343307f, 0.549413f}, {0.218130f, 0.347432f, 0.550038f}, {0.216210f, 0.351535f, 0.550627f},
    {0.214298f, 0.355619f, 0.551184f}, {0.212395f, 0.359683f, 0.551710f}, {0.210503f, 0.363727f, 0.552206f},
    {0.208623f, 0.367752f, 0.552675f}, {0.206756f, 0.371758f, 0.553117f}, {0.204903f, 0.375746f, 0.553533f},
    {0.203063f, 0.379716f, 0.553925f}, {0.201239f, 0.383670f, 0.554294f}, {0.199430f, 0.387607f, 0.554642f},
    {0.197636f, 0.391528f, 0.554969f}, {0.195860f, 0.395433f, 0.555276f}, {0.194100f, 0.399323f, 0.555565f},
    {0.192357f, 0.403199f, 0.555836f}, {0.190631f, 0.407061f, 0.556089f}, {0.188923f, 0.410910f, 0.556326f},
    {0.187231f, 0.414746f, 0.556547f}, {0.185556f, 0.418570f, 0.556753f}, {0.183898f, 0.422383f, 0.556944f},
    {0.182256f, 0.426184f, 0.557120f}, {0.180629f, 0.429975f, 0.557282f}, {0.179019f, 0.433756f, 0.557430f},
    {0.177423f, 0.437527f, 0.557565f}, {0.175841f, 0.441290f, 0.557685f}, {0.174274f, 0.445044f, 0.557792f},
    {0.172719f, 0.448791f, 0.557885f}, {0.171176f, 0.452530f, 0.557965f}, {0.169646f, 0.456262f, 0.558030f},
    {0.168126f, 0.459988f, 0.558082f}, {0.166617f, 0.463708f, 0.558119f}, {0.165117f, 0.467423f, 0.558141f},
    {0.163625f, 0.471133f, 0.558148f}, {0.162142f, 0.474838f, 0.558140f}, {0.160665f, 0.478540f, 0.558115f},
    {0.159194f, 0.482237f, 0.558073f}, {0.157729f, 0.485932f, 0.558013f}, {0.156270f, 0.489624f, 0.557936f},
    {0.154815f, 0.493313f, 0.557840f}, {0.153364f, 0.497000f, 0.557724f}, {0.151918f, 0.500685f, 0.557587f},
    {0.150476f, 0.504369f, 0.557430f}, {0.149039f, 0.508051f, 0.557250f}, {0.147607f, 0.511733f, 0.557049f},
    {0.146180f, 0.515413f, 0.556823f}, {0.144759f, 0.519093f, 0.556572f}, {0.143343f, 0.522773f, 0.556295f},
    {0.141935f, 0.526453f, 0.555991f}, {0.140536f, 0.530132f, 0.555659f}, {0.139147f, 0.533812f, 0.555298f},
    {0.137770f, 0.537492f, 0.554906f}, {0.136408f, 0.541173f, 0.554483f}, {0.135066f, 0.544853f, 0.554029f},
    {0.133743f, 0.548535f, 0.553541f}, {0.132444f, 0.552216f, 0.553018f}, {0.131172f, 0.555899f, 0.552459f},
    {0.129933f, 0.559582f, 0.551864f}, {0.128729f, 0.563265f, 0.551229f}, {0.127568f, 0.566949f, 0.550556f},
    {0.126453f, 0.570633f, 0.549841f}, {0.125394f, 0.574318f, 0.549086f}, {0.124395f, 0.578002f, 0.548287f},
    {0.123463f, 0.581687f, 0.547445f}, {0.122606f, 0.585371f, 0.546557f}, {0.121831f, 0.589055f, 0.545623f},
    {0.121148f, 0.592739f, 0.544641f}, {0.120565f, 0.596422f, 0.543611f}, {0.120092f, 0.600104f, 0.542530f},
    {0.119738f, 0.603785f, 0.541400f}, {0.119512f, 0.607464f, 0.540218f}, {0.119423f, 0.611141f, 0.538982f},
    {0.119483f, 0.614817f, 0.537692f}, {0.119699f, 0.618490f, 0.536347f}, {0.120081f, 0.622161f, 0.534946f},
    {0.120638f, 0.625828f, 0.533488f}, {0.121380f, 0.629492f, 0.531973f}, {0.122312f, 0.633153f, 0.530398f},
    {0.123444f, 0.636809f, 0.528763f}, {0.124780f, 0.640461f, 0.527068f}, {0.126326f, 0.644107f, 0.525311f},
    {0.128087f, 0.647749f, 0.523491f}, {0.130067f, 0.651384f, 0.521608f}, {0.132268f, 0.655014f, 0.519661f},
    {0.134692f, 0.658636f, 0.517649f}, {0.137339f, 0.662252f, 0.515571f}, {0.140210f, 0.665859f, 0.513427f},
    {0.143303f, 0.669459f, 0.511215f}, {0.146616f, 0.673050f, 0.508936f}, {0.150148f, 0.676631f, 0.506589f},
    {0.153894f, 0.680203f, 0.504172f}, {0.157851f, 0.683765f, 0.501686f}, {0.162016f, 0.687316f, 0.499129f},
    {0.166383f, 0.690856f, 0.496502f}, {0.170948f, 0.694384f, 0.493803f}, {0.175707f, 0.697900f, 0.491033f},
    {0.180653f, 0.701402f, 0.488189f}, {0.185783f, 0.704891f, 0.485273f}, {0.191090f, 0.708366f, 0.482284f},
    {0.196571f, 0.711827f, 0.479221f}, {0.202219f, 0.715272f, 0.476084f}, {0.208030f, 0.718701f, 0.472873f},
    {0.214000f, 0.722114f, 0.469588f}, {0.220124f, 0.725509f, 0.466226f}, {0.226397f, 0.728888f, 0.462789f},
    {0.232815f, 0.732247f, 0.459277f}, {0.239374f, 0.735588f, 0.455688f}, {0.246070f, 0.738910f, 0.452024f},
    {0.252899f, 0.742211f, 0.448284f}, {0.259857f, 0.745492f, 0.444467f}, {0.266941f, 0.748751f, 0.440573f},
    {0.274149f, 0.751988f, 0.436601f}, {0.281477f, 0.755203f, 0.432552f}, {0.288921f, 0.758394f, 0.428426f},
    {0.296479f, 0.761561f, 0.424223f}, {0.304148f, 0.764704f, 0.419943f}, {0.311925f, 0.767822f, 0.415586f},
    {0.319809f, 0.770914f, 0.411152f}, {0.327796f, 0.773980f, 0.406640f}, {0.335885f, 0.777018f, 0.402049f},
    {0.344074f, 0.780029f, 0.397381f}, {0.352360f, 0.783011f, 0.392636f}, {0.360741f, 0.785964f, 0.387814f},
    {0.369214f, 0.788888f, 0.382914f}, {0.377779f, 0.791781f, 0.377939f}, {0.386433f, 0.794644f, 0.372886f},
    {0.395174f, 0.797475f, 0.367757f}, {0.404001f, 0.800275f, 0.362552f}, {0.412913f, 0.803041f, 0.357269f},
    {0.421908f, 0.805774f, 0.351910f}, {0.430983f, 0.808473f, 0.346476f}, {0.440137f, 0.811138f, 0.340967f},
    {0.449368f, 0.813768f, 0.335384f}, {0.458674f, 0.816363f, 0.329727f}, {0.468053f, 0.818921f, 0.323998f},
    {0.477504f, 0.821444f, 0.318195f}, {0.487026f, 0.823929f, 0.312321f}, {0.496615f, 0.826376f, 0.306377f},
    {0.506271f, 0.828786f, 0.300362f}, {0.515992f, 0.831158f, 0.294279f}, {0.525776f, 0.833491f, 0.288127f},
    {0.535621f, 0.835785f, 0.281908f}, {0.545524f, 0.838039f, 0.275626f}, {0.555484f, 0.840254f, 0.269281f},
    {0.565498f, 0.842430f, 0.262877f}, {0.575563f, 0.844566f, 0.256415f}, {0.585678f, 0.846661f, 0.249897f},
    {0.595839f, 0.848717f, 0.243329f}, {0.606045f, 0.850733f, 0.236712f}, {0.616293f, 0.852709f, 0.230052f},
    {0.626579f, 0.854645f, 0.223353f}, {0.636902f, 0.856542f, 0.216620f}, {0.647257f, 0.858400f, 0.209861f},
    {0.657642f, 0.860219f, 0.203082f}, {0.668054f, 0.861999f, 0.196293f}, {0.678489f, 0.863742f, 0.189503f},
    {0.688944f, 0.865448f, 0.182725f}, {0.699415f, 0.867117f, 0.175971f}, {0.709898f, 0.868751f, 0.169257f},
    {0.720391f, 0.870350f, 0.162603f}, {0.730889f, 0.871916f, 0.156029f}, {0.741388f, 0.873449f, 0.149561f},
    {0.751884f, 0.874951f, 0.143228f}, {0.762373f, 0.876424f, 0.137064f}, {0.772852f, 0.877868f, 0.131109f},
    {0.783315f, 0.879285f, 0.125405f}, {0.793760f, 0.880678f, 0.120005f}, {0.804182f, 0.882046f, 0.114965f},
    {0.814576f, 0.883393f, 0.110347f}, {0.824940f, 0.884720f, 0.106217f}, {0.835270f, 0.886029f, 0.102646f},
    {0.845561f, 0.887322f, 0.099702f}, {0.855810f, 0.888601f, 0.097452f}, {0.866013f, 0.889868f, 0.095953f},
    {0.876168f, 0.891125f, 0.095250f}, {0.886271f, 0.892374f, 0.095374f}, {0.896320f, 0.893616f, 0.096335f},
    {0.906311f, 0.894855f, 0.098125f}, {0.916242f, 0.896091f, 0.100717f}, {0.926106f, 0.897330f, 0.104071f},
    {0.935904f, 0.898570f, 0.108131f}, {0.945636f, 0.899815f, 0.112838f}, {0.955300f, 0.901065f, 0.118128f},
    {0.964894f, 0.902323f, 0.123941f}, {0.974417f, 0.903590f, 0.130215f}, {0.983868f, 0.904867f, 0.136897f},
    {0.993248f, 0.906157f, 0.143936f},
};

// 8x8 glyphs for ASCII 32..126 (IBM VGA font via font8x8, public domain): one byte per row,
// top row first, bit 0 = leftmost pixel.
constexpr std::uint8_t kFont[95][8] = {
    {0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00},  // ' '
    {0x18, 0x3C, 0x3C, 0x18, 0x18, 0x00, 0x18, 0x00},  // !
    {0x36, 0x36, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00},  // "
    {0x36, 0x36, 0x7F, 0x36, 0x7F, 0x36, 0x36, 0x00},  // #
    {0x0C, 0x3E, 0x03, 0x1E, 0x30, 0x1F, 0x0C, 0x00},  // $
    {0x00, 0x63, 0x33, 0x18, 0x0C, 0x66, 0x63, 0x00},  // %
    {0x1C, 0x36, 0x1C, 0x6E, 0x3B, 0x33, 0x6E, 0x00},  // &
    {0x06, 0x06, 0x03, 0x00, 0x00, 0x00, 0x00, 0x00},  // '
    {0x18, 0x0C, 0x06, 0x06, 0x06, 0x0C, 0x18, 0x00},  // (
    {0x06, 0x0C, 0x18, 0x18, 0x18, 0x0C, 0x06, 0x00},  // )
    {0x00, 0x66, 0x3C, 0xFF, 0x3C, 0x66, 0x00, 0x00},  // *
    {0x00, 0x0C, 0x0C, 0x3F, 0x0C, 0x0C, 0x00, 0x00},  // +
    {0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C, 0x06},  // ,
    {0x00, 0x00, 0x00, 0x3F, 0x00, 0x00, 0x00, 0x00},  // -
    {0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C, 0x00},  // .
    {0x60, 0x30, 0x18, 0x0C, 0x06, 0x03, 0x01, 0x00},  // /
    {0x3E, 0x63, 0x73, 0x7B, 0x6F, 0x67, 0x3E, 0x00},  // 0
    {0x0C, 0x0E, 0x0C, 0x0C, 0x0C, 0x0C, 0x3F, 0x00},  // 1
    {0x1E, 0x33, 0x30, 0x1C, 0x06, 0x33, 0x3F, 0x00},  // 2
    {0x1E, 0x33, 0x30, 0x1C, 0x30, 0x33, 0x1E, 0x00},  // 3
    {0x38, 0x3C, 0x36, 0x33, 0x7F, 0x30, 0x78, 0x00},  // 4
    {0x3F, 0x03, 0x1F, 0x30, 0x30, 0x33, 0x1E, 0x00},  // 5
    {0x1C, 0x06, 0x03, 0x1F, 0x33, 0x33, 0x1E, 0x00},  // 6
    {0x3F, 0x33, 0x30, 0x18, 0x0C, 0x0C, 0x0C, 0x00},  // 7
    {0x1E, 0x33, 0x33, 0x1E, 0x33, 0x33, 0x1E, 0x00},  // 8
    {0x1E, 0x33, 0x33, 0x3E, 0x30, 0x18, 0x0E, 0x00},  // 9
    {0x00, 0x0C, 0x0C, 0x00, 0x00, 0x0C, 0x0C, 0x00},  // :
    {0x00, 0x0C, 0x0C, 0x00, 0x00, 0x0C, 0x0C, 0x06},  // ;
    {0x18, 0x0C, 0x06, 0x03, 0x06, 0x0C, 0x18, 0x00},  // <
    {0x00, 0x00, 0x3F, 0x00, 0x00, 0x3F, 0x00, 0x00},  // =
    {0x06, 0x0C, 0x18, 0x30, 0x18, 0x0C, 0x06, 0x00},  // >
    {0x1E, 0x33, 0x30, 0x18, 0x0C, 0x00, 0x0C, 0x00},  // ?
    {0x3E, 0x63, 0x7B, 0x7B, 0x7B, 0x03, 0x1E, 0x00},  // @
    {0x0C, 0x1E, 0x33, 0x33, 0x3F, 0x33, 0x33, 0x00},  // A
    {0x3F, 0x66, 0x66, 0x3E, 0x66, 0x66, 0x3F, 0x00},  // B
    {0x3C, 0x66, 0x03, 0x03, 0x03, 0x66, 0x3C, 0x00},  // C
    {0x1F, 0x36, 0x66, 0x66, 0x66, 0x36, 0x1F, 0x00},  // D
    {0x7F, 0x46, 0x16, 0x1E, 0x16, 0x46, 0x7F, 0x00},  // E
    {0x7F, 0x46, 0x16, 0x1E, 0x16, 0x06, 0x0F, 0x00},  // F
    {0x3C, 0x66, 0x03, 0x03, 0x73, 0x66, 0x7C, 0x00},  // G
    {0x33, 0x33, 0x33, 0x3F, 0x33, 0x33, 0x33, 0x00},  // H
    {0x1E, 0x0C, 0x0C, 0x0C, 0x0C, 0x0C, 0x1E, 0x00},  // I
    {0x78, 0x30, 0x30, 0x30, 0x33, 0x33, 0x1E, 0x00},  // J
    {0x67, 0x66, 0x36, 0x1E, 0x36, 0x66, 0x67, 0x00},  // K
    {0x0F, 0x06, 0x06, 0x06, 0x46, 0x66, 0x7F, 0x00},  // L
    {0x63, 0x77, 0x7F, 0x7F, 0x6B, 0x63, 0x63, 0x00},  // M
    {0x63, 0x67, 0x6F, 0x7B, 0x73, 0x63, 0x63, 0x00},  // N
    {0x1C, 0x36, 0x63, 0x63, 0x63, 0x36, 0x1C, 0x00},  // O
    {0x3F, 0x66, 0x66, 0x3E, 0x06, 0x06, 0x0F, 0x00},  // P
    {0x1E, 0x33, 0x33, 0x33, 0x3B, 0x1E, 0x38, 0x00},  // Q
    {0x3F, 0x66, 0x66, 0x3E, 0x36, 0x66, 0x67, 0x00},  // R
    {0x1E, 0x33, 0x07, 0x0E, 0x38, 0x33, 0x1E, 0x00},  // S
    {0x3F, 0x2D, 0x0C, 0x0C, 0x0C, 0x0C, 0x1E, 0x00},  // T
    {0x33, 0x33, 0x33, 0x33, 0x33, 0x33, 0x3F, 0x00},  // U
    {0x33, 0x33, 0x33, 0x33, 0x33, 0x1E, 0x0C, 0x00},  // V
    {0x63, 0x63, 0x63, 0x6B, 0x7F, 0x77, 0x63, 0x00},  // W
    {0x63, 0x63, 0x36, 0x1C, 0x1C, 0x36, 0x63, 0x00},  // X
    {0x33, 0x33, 0x33, 0x1E, 0x0C, 0x0C, 0x1E, 0x00},  // Y
    {0x7F, 0x63, 0x31, 0x18, 0x4C, 0x66, 0x7F, 0x00},  // Z
    {0x1E, 0x06, 0x06, 0x06, 0x06, 0x06, 0x1E, 0x00},  // [
    {0x03, 0x06, 0x0C, 0x18, 0x30, 0x60, 0x40, 0x00},  // backslash
    {0x1E, 0x18, 0x18, 0x18, 0x18, 0x18, 0x1E, 0x00},  // ]
    {0x08, 0x1C, 0x36, 0x63, 0x00, 0x00, 0x00, 0x00},  // ^
    {0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xFF},  // _
    {0x0C, 0x0C, 0x18, 0x00, 0x00, 0x00, 0x00, 0x00},  // `
    {0x00, 0x00, 0x1E, 0x30, 0x3E, 0x33, 0x6E, 0x00},  // a
    {0x07, 0x06, 0x06, 0x3E, 0x66, 0x66, 0x3B, 0x00},  // b
    {0x00, 0x00, 0x1E, 0x33, 0x03, 0x33, 0x1E, 0x00},  // c
    {0x38, 0x30, 0x30, 0x3E, 0x33, 0x33, 0x6E, 0x00},  // d
    {0x00, 0x00, 0x1E, 0x33, 0x3F, 0x03, 0x1E, 0x00},  // e
    {0x1C, 0x36, 0x06, 0x0F, 0x06, 0x06, 0x0F, 0x00},  // f
    {0x00, 0x00, 0x6E, 0x33, 0x33, 0x3E, 0x30, 0x1F},  // g
    {0x07, 0x06, 0x36, 0x6E, 0x66, 0x66, 0x67, 0x00},  // h
    {0x0C, 0x00, 0x0E, 0x0C, 0x0C, 0x0C, 0x1E, 0x00},  // i
    {0x30, 0x00, 0x30, 0x30, 0x30, 0x33, 0x33, 0x1E},  // j
    {0x07, 0x06, 0x66, 0x36, 0x1E, 0x36, 0x67, 0x00},  // k
    {0x0E, 0x0C, 0x0C, 0x0C, 0x0C, 0x0C, 0x1E, 0x00},  // l
    {0x00, 0x00, 0x33, 0x7F, 0x7F, 0x6B, 0x63, 0x00},  // m
    {0x00, 0x00, 0x1F, 0x33, 0x33, 0x33, 0x33, 0x00},  // n
    {0x00, 0x00, 0x1E, 0x33, 0x33, 0x33, 0x1E, 0x00},  // o
    {0x00, 0x00, 0x3B, 0x66, 0x66, 0x3E, 0x06, 0x0F},  // p
    {0x00, 0x00, 0x6E, 0x33, 0x33, 0x3E, 0x30, 0x78},  // q
    {0x00, 0x00, 0x3B, 0x6E, 0x66, 0x06, 0x0F, 0x00},  // r
    {0x00, 0x00, 0x3E, 0x03, 0x1E, 0x30, 0x1F, 0x00},  // s
    {0x08, 0x0C, 0x3E, 0x0C, 0x0C, 0x2C, 0x18, 0x00},  // t
    {0x00, 0x00, 0x33, 0x33, 0x33, 0x33, 0x6E, 0x00},  // u
    {0x00, 0x00, 0x33, 0x33, 0x33, 0x1E, 0x0C, 0x00},  // v
    {0x00, 0x00, 0x63, 0x6B, 0x7F, 0x7F, 0x36, 0x00},  // w
    {0x00, 0x00, 0x63, 0x36, 0x1C, 0x36, 0x63, 0x00},  // x
    {0x00, 0x00, 0x33, 0x33, 0x33, 0x3E, 0x30, 0x1F},  // y
    {0x00, 0x00, 0x3F, 0x19, 0x0C, 0x26, 0x3F, 0x00},  // z
    {0x38, 0x0C, 0x0C, 0x07, 0x0C, 0x0C, 0x38, 0x00},  // {
    {0x18, 0x18, 0x18, 0x18, 0x18, 0x18, 0x18, 0x00},  // | (solid: the VGA broken bar reads as ':')
    {0x07, 0x0C, 0x0C, 0x38, 0x0C, 0x0C, 0x07, 0x00},  // }
    {0x6E, 0x3B, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00},  // ~
};

using Rgb = std::array<std::uint8_t, 3>;
using Rgba = std::array<std::uint8_t, 4>;
using Point = std::array<double, 2>;

constexpr Rgb kBackground{255, 255, 255};
constexpr Rgb kInk{25, 25, 25};             // text, outlines, rotation marks, axes
constexpr Rgb kNoValue{170, 170, 170};      // grains whose value is NaN
constexpr Rgba kBond{70, 70, 70, 150};
constexpr Rgba kBrokenBond{215, 25, 25, 230};
constexpr Rgba kGrid{225, 225, 225, 255};
constexpr int kGlyph = 8;                   // font cell, pixels at scale 1
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// ---------------------------------------------------------------- CPU drawing into an Image

// Half-open pixel rectangle in image coordinates (y down).
struct Box {
  int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  int width() const { return x1 - x0; }
  int height() const { return y1 - y0; }
};

Box grow(Box box, int by) { return {box.x0 - by, box.y0 - by, box.x1 + by, box.y1 + by}; }

void fill_rect(Image& image, Box box, Rgb color) {
  const int x0 = std::max(box.x0, 0), x1 = std::min(box.x1, image.width);
  const int y0 = std::max(box.y0, 0), y1 = std::min(box.y1, image.height);
  for (int y = y0; y < y1; ++y)
    for (int x = x0; x < x1; ++x) std::copy(color.begin(), color.end(), &image.rgb[3 * (std::size_t(y) * image.width + x)]);
}

// An outline `thickness` pixels wide just outside `box`, so the box's content stays visible.
void frame_rect(Image& image, Box box, int thickness, Rgb color) {
  const int t = thickness;
  fill_rect(image, {box.x0 - t, box.y0 - t, box.x1 + t, box.y0}, color);
  fill_rect(image, {box.x0 - t, box.y1, box.x1 + t, box.y1 + t}, color);
  fill_rect(image, {box.x0 - t, box.y0, box.x0, box.y1}, color);
  fill_rect(image, {box.x1, box.y0, box.x1 + t, box.y1}, color);
}

int text_width(std::string_view text, int scale) { return int(text.size()) * kGlyph * scale; }

enum class Direction { right, up };  // up: turned 90 degrees counter-clockwise, read bottom to top

// Bitmap text whose bounding box has its top-left corner at (x, y).
void draw_text(Image& image, int x, int y, std::string_view text, int scale, Rgb color,
               Direction direction = Direction::right) {
  const int length = text_width(text, scale);
  for (std::size_t i = 0; i < text.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    const std::uint8_t* glyph = kFont[(c >= 32 && c < 127 ? c : '?') - 32];
    for (int row = 0; row < kGlyph; ++row)
      for (int col = 0; col < kGlyph; ++col) {
        if (!((glyph[row] >> col) & 1)) continue;
        const int u = (int(i) * kGlyph + col) * scale, v = row * scale;
        const int px = direction == Direction::right ? x + u : x + v;
        const int py = direction == Direction::right ? y + v : y + length - u - scale;
        fill_rect(image, {px, py, px + scale, py + scale}, color);
      }
  }
}

// Text legible at any size: 8x8 glyphs at 1x up to 360 px, 2x at 720 px, and so on.
int text_scale(int width, int height) { return std::max(1, int(std::lround(std::min(width, height) / 360.0))); }

// ---------------------------------------------------------------- numbers

std::string strip_zeros(std::string s) {
  if (s.find('.') == std::string::npos) return s;
  while (s.back() == '0') s.pop_back();
  if (s.back() == '.') s.pop_back();
  return s;
}

// Three significant digits, plain for 0.01..9999 and "1.2e-3" style outside.
std::string format_number(double v) {
  if (!std::isfinite(v)) return fmt::format("{}", v);
  if (v == 0) return "0";
  int exponent = int(std::floor(std::log10(std::abs(v))));
  if (exponent >= -2 && exponent <= 3) return strip_zeros(fmt::format("{:.{}f}", v, std::max(0, 2 - exponent)));
  std::string mantissa = strip_zeros(fmt::format("{:.2f}", v / std::pow(10.0, exponent)));
  if (mantissa == "10" || mantissa == "-10") {  // rounding carried into the next decade
    mantissa = v < 0 ? "-1" : "1";
    ++exponent;
  }
  return fmt::format("{}e{}", mantissa, exponent);
}

// A tick on an axis with spacing `step`: as many decimals as the step needs.
std::string format_tick(double v, double step) {
  const double magnitude = std::abs(v);
  if (v == 0) return "0";
  if (magnitude < 1e-3 || magnitude >= 1e5) return format_number(v);
  const int decimals = std::max(0, int(-std::floor(std::log10(step) + 1e-9)));
  return fmt::format("{:.{}f}", v, decimals);
}

// ---------------------------------------------------------------- GL

struct DiscInstance {
  float x, y, radius, angle;
  Rgba fill;
};
struct SegmentInstance {
  float x0, y0, x1, y1, half_width;  // half width in pixels, whatever the coordinates
  Rgba color;
};
static_assert(sizeof(DiscInstance) == 20 && sizeof(SegmentInstance) == 24);

// Instance coordinates to GL pixels (origin bottom-left, y up): p * scale + offset.
struct Transform {
  float sx = 1, sy = 1, ox = 0, oy = 0;
};

constexpr const char* kCoverageGlsl = R"(
// Fraction of a pixel inside an edge at signed distance d (positive inside).
float coverage(float d) { return smoothstep(-0.5, 0.5, d); }
// A line of half width hw seen at distance `off` from its axis; thinner than a pixel fades instead.
float line_coverage(float hw, float off) { return hw >= 0.5 ? coverage(hw - off) : 2.0 * hw * coverage(0.5 - off); }
)";

constexpr const char* kDiscVertex = R"(#version 330 core
layout(location = 0) in vec2 corner;
layout(location = 1) in vec4 disc;  // centre x, y, radius, rotation
layout(location = 2) in vec4 fill;
uniform vec2 u_scale, u_offset, u_viewport;
out vec2 v_local;                   // pixels from the centre
flat out float v_radius;
flat out vec2 v_dir;
flat out vec4 v_fill;
void main() {
  v_radius = disc.z * abs(u_scale.x);
  v_local = corner * (v_radius + 1.0);  // one pixel of room for the anti-aliased edge
  v_dir = vec2(cos(disc.w), sin(disc.w));
  v_fill = fill;
  vec2 centre = disc.xy * u_scale + u_offset;
  gl_Position = vec4((centre + v_local) / u_viewport * 2.0 - 1.0, 0.0, 1.0);
}
)";

constexpr const char* kDiscFragment = R"(
in vec2 v_local;
flat in float v_radius;
flat in vec2 v_dir;
flat in vec4 v_fill;
uniform float u_outline_px, u_mark_px;
uniform vec3 u_ink;
out vec4 colour;
void main() {
  float d = length(v_local);
  float alpha = coverage(v_radius - d);
  if (alpha <= 0.0) discard;
  float ink = 0.0;
  float outline = min(u_outline_px, 0.12 * v_radius);  // small discs must not turn all outline
  if (outline > 0.0) ink = min(outline, 1.0) * coverage(d - (v_radius - max(outline, 1.0)));
  float mark = min(u_mark_px, 0.08 * v_radius);
  if (mark > 0.0) {
    float along = clamp(dot(v_local, v_dir), 0.0, v_radius);
    ink = max(ink, line_coverage(mark, length(v_local - v_dir * along)));
  }
  colour = vec4(mix(v_fill.rgb, u_ink, ink), alpha * v_fill.a);
}
)";

constexpr const char* kSegmentVertex = R"(#version 330 core
layout(location = 0) in vec2 corner;
layout(location = 1) in vec4 ends;
layout(location = 2) in float half_width;
layout(location = 3) in vec4 rgba;
uniform vec2 u_scale, u_offset, u_viewport;
out vec2 v_local;  // pixels along the segment from its start, and across it
flat out float v_length, v_half_width;
flat out vec4 v_rgba;
void main() {
  vec2 a = ends.xy * u_scale + u_offset, b = ends.zw * u_scale + u_offset;
  v_length = length(b - a);
  vec2 u = v_length > 0.0 ? (b - a) / v_length : vec2(1.0, 0.0);
  float pad = max(half_width, 0.5) + 1.0;
  v_local = vec2(mix(-pad, v_length + pad, 0.5 * (corner.x + 1.0)), corner.y * pad);
  v_half_width = half_width;
  v_rgba = rgba;
  vec2 p = a + u * v_local.x + vec2(-u.y, u.x) * v_local.y;
  gl_Position = vec4(p / u_viewport * 2.0 - 1.0, 0.0, 1.0);
}
)";

constexpr const char* kSegmentFragment = R"(
in vec2 v_local;
flat in float v_length, v_half_width;
flat in vec4 v_rgba;
out vec4 colour;
void main() {
  float beyond = max(max(-v_local.x, v_local.x - v_length), 0.0);  // round caps
  float a = line_coverage(v_half_width, length(vec2(beyond, v_local.y))) * v_rgba.a;
  if (a <= 0.0) discard;
  colour = vec4(v_rgba.rgb, a);
}
)";

GLuint compile_shader(GLenum type, const std::string& source) {
  const GLuint shader = glCreateShader(type);
  const char* text = source.c_str();
  glShaderSource(shader, 1, &text, nullptr);
  glCompileShader(shader);
  GLint ok = 0;
  glGetShaderiv(shader, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[2048] = "";
    glGetShaderInfoLog(shader, sizeof log, nullptr, log);
    throw std::runtime_error(fmt::format("Renderer: shader does not compile: {}", log));
  }
  return shader;
}

GLuint link_program(const char* vertex, const char* fragment) {
  const GLuint vs = compile_shader(GL_VERTEX_SHADER, vertex);
  const GLuint fs = compile_shader(GL_FRAGMENT_SHADER, std::string("#version 330 core\n") + kCoverageGlsl + fragment);
  const GLuint program = glCreateProgram();
  glAttachShader(program, vs);
  glAttachShader(program, fs);
  glLinkProgram(program);
  glDeleteShader(vs);
  glDeleteShader(fs);
  GLint ok = 0;
  glGetProgramiv(program, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[2048] = "";
    glGetProgramInfoLog(program, sizeof log, nullptr, log);
    throw std::runtime_error(fmt::format("Renderer: shader program does not link: {}", log));
  }
  return program;
}

// Per-instance attribute `location`: `count` components at `offset` in a struct of `stride` bytes.
void instance_attribute(GLuint location, int count, GLenum type, std::size_t offset, int stride) {
  glEnableVertexAttribArray(location);
  glVertexAttribPointer(location, count, type, type == GL_UNSIGNED_BYTE ? GL_TRUE : GL_FALSE, stride,
                        reinterpret_cast<const void*>(offset));
  glVertexAttribDivisor(location, 1);
}

// ---------------------------------------------------------------- frame layout

// Where draw() puts things; depends only on the image size, so frames of a run line up.
struct FrameLayout {
  int scale = 1, pad = 8;
  Box plot, bar;
  int tick_label_x = 0, label_x = 0;  // colour bar tick numbers, rotated label
};

FrameLayout frame_layout(int width, int height) {
  FrameLayout l;
  const int s = l.scale = text_scale(width, height);
  l.pad = 8 * s;
  const int caption_band = l.pad + 10 * s + l.pad;
  l.label_x = width - l.pad - kGlyph * s;
  l.tick_label_x = l.label_x - 6 * s - 7 * kGlyph * s;  // room for "-1.2e-3"
  l.bar = {l.tick_label_x - 8 * s - 14 * s, caption_band + 4 * s, l.tick_label_x - 8 * s, height - l.pad - 4 * s};
  l.plot = {l.pad, caption_band, l.bar.x0 - 12 * s, height - l.pad};
  return l;
}

// World to image pixels: x_image = scale * x + ox, y_image = oy - scale * y.
struct WorldMap {
  double scale = 1, ox = 0, oy = 0;
};

WorldMap world_map(const FrameLayout& layout, const View& view) {
  const double w = view.xmax > view.xmin ? view.xmax - view.xmin : 1.0;
  const double h = view.ymax > view.ymin ? view.ymax - view.ymin : 1.0;
  const double cx = 0.5 * (view.xmin + view.xmax), cy = 0.5 * (view.ymin + view.ymax);
  const Box& p = layout.plot;
  WorldMap m;
  m.scale = std::max(1e-12, std::min(p.width() / w, p.height() / h));
  m.ox = 0.5 * (p.x0 + p.x1) - m.scale * cx;
  m.oy = 0.5 * (p.y0 + p.y1) + m.scale * cy;
  return m;
}

// Image y points down, GL's up: y_gl = height - y_image.
Transform gl_transform(const WorldMap& m, int height) {
  return {float(m.scale), float(m.scale), float(m.ox), float(height - m.oy)};
}

void check_frame(const Frame& f) {
  const std::size_t n = f.x.size();
  auto fits = [n](std::size_t size) { return size == n || size == 0; };
  if (f.y.size() != n || f.radius.size() != n || !fits(f.rotation.size()) || !fits(f.value.size()))
    throw std::invalid_argument(fmt::format(
        "Frame: x, y, radius (and rotation, value unless empty) need one entry per grain: sizes {}, {}, {}, {}, {}",
        n, f.y.size(), f.radius.size(), f.rotation.size(), f.value.size()));
  if (!f.broken.empty() && f.broken.size() != f.bonds.size())
    throw std::invalid_argument(fmt::format("Frame: {} broken flags for {} bonds", f.broken.size(), f.bonds.size()));
  for (const auto& [a, b] : f.bonds)
    if (a < 0 || b < 0 || std::size_t(a) >= n || std::size_t(b) >= n)
      throw std::invalid_argument(fmt::format("Frame: bond ({}, {}) names a grain outside 0..{}", a, b, n - 1));
}

void draw_colour_bar(Image& image, const FrameLayout& l, const View& view) {
  const Box& bar = l.bar;
  const int s = l.scale;
  for (int y = bar.y0; y < bar.y1; ++y) {
    const double t = 1.0 - (y + 0.5 - bar.y0) / bar.height();
    fill_rect(image, {bar.x0, y, bar.x1, y + 1}, colormap(t));
  }
  frame_rect(image, bar, s, kInk);
  for (const double t : {0.0, 0.5, 1.0}) {
    const int y = std::min(bar.y1 - s, int(std::lround(bar.y1 - t * bar.height())));
    fill_rect(image, {bar.x1, y, bar.x1 + 5 * s, y + s}, kInk);
    draw_text(image, l.tick_label_x, y - 4 * s + s / 2, format_number(view.vmin + t * (view.vmax - view.vmin)), s, kInk);
  }
  const int label_height = text_width(view.label, s);
  draw_text(image, l.label_x, (bar.y0 + bar.y1 - label_height) / 2, view.label, s, kInk, Direction::up);
}

// ---------------------------------------------------------------- charts

struct Axis {
  bool log = false;
  double lo = 0, hi = 1;  // in axis coordinates (log10 of the value on a log axis)
  std::vector<double> major, minor;
  std::vector<std::string> labels;
};

double axis_coordinate(double v, bool log) { return log ? (v > 0 ? std::log10(v) : kNaN) : v; }

// 1, 2 or 5 times a power of ten, at least `raw`.
double nice_step(double raw) {
  const double decade = std::pow(10.0, std::floor(std::log10(raw)));
  for (const double f : {1.0, 2.0, 5.0})
    if (raw <= f * decade * (1 + 1e-9)) return f * decade;
  return 10 * decade;
}

Axis make_axis(const std::vector<const std::vector<double>*>& data, bool log) {
  Axis axis;
  axis.log = log;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const auto* values : data)
    for (const double v : *values) {
      const double u = axis_coordinate(v, log);
      if (std::isfinite(u)) lo = std::min(lo, u), hi = std::max(hi, u);
    }
  if (!(lo <= hi)) lo = 0, hi = 1;  // no data
  if (log) {
    axis.lo = std::floor(lo + 1e-9);
    axis.hi = std::max(axis.lo + 1, std::ceil(hi - 1e-9));
    const int step = std::max(1, int(std::ceil((axis.hi - axis.lo) / 8)));
    for (int k = int(axis.lo); k <= int(axis.hi); k += step) {
      axis.major.push_back(k);
      axis.labels.push_back(format_number(std::pow(10.0, k)));
      if (step == 1)
        for (int m = 2; m <= 9 && k < axis.hi; ++m) axis.minor.push_back(k + std::log10(double(m)));
    }
    return axis;
  }
  if (hi - lo <= 1e-12 * std::max(std::abs(lo), std::abs(hi))) {  // one value: give it some room
    const double room = lo == 0 ? 1.0 : 0.1 * std::abs(lo);
    lo -= room, hi += room;
  }
  const double step = nice_step((hi - lo) / 6);  // 4 to 8 ticks
  const long first = long(std::floor(lo / step + 1e-9)), last = long(std::ceil(hi / step - 1e-9));
  axis.lo = first * step;
  axis.hi = last * step;
  for (long k = first; k <= last; ++k) {
    axis.major.push_back(k * step);
    axis.labels.push_back(format_tick(k == 0 ? 0.0 : k * step, step));
  }
  return axis;
}

struct ChartLayout {
  int scale = 1, pad = 8;
  Box plot;
  Axis x, y;
  // Axis coordinate to image pixels.
  double px(double u) const { return plot.x0 + (u - x.lo) / (x.hi - x.lo) * plot.width(); }
  double py(double v) const { return plot.y1 - (v - y.lo) / (y.hi - y.lo) * plot.height(); }
};

ChartLayout chart_layout(const Chart& chart, int width, int height) {
  ChartLayout l;
  std::vector<const std::vector<double>*> xs, ys;
  for (const Series& s : chart.series) xs.push_back(&s.x), ys.push_back(&s.y);
  l.x = make_axis(xs, chart.log_x);
  l.y = make_axis(ys, chart.log_y);
  const int s = l.scale = text_scale(width, height);
  l.pad = 8 * s;
  int ytick_width = 0;
  for (const auto& label : l.y.labels) ytick_width = std::max(ytick_width, text_width(label, s));
  const int tick = 5 * s, gap = 4 * s, text = kGlyph * s;
  const int label_band = text + 6 * s;
  l.plot.x0 = l.pad + (chart.ylabel.empty() ? 0 : label_band) + ytick_width + gap + tick;
  l.plot.y0 = l.pad + (chart.title.empty() ? text / 2 : text + 8 * s);
  l.plot.x1 = width - std::max(l.pad, text_width(l.x.labels.back(), s) / 2 + 2 * s);
  l.plot.y1 = height - (l.pad + (chart.xlabel.empty() ? 0 : label_band) + text + gap + tick);
  l.plot.x1 = std::max(l.plot.x1, l.plot.x0 + 10);
  l.plot.y1 = std::max(l.plot.y1, l.plot.y0 + 10);
  return l;
}

// The finite points of a series in image pixels, split where a NaN (or a non-positive value on a
// log axis) interrupts it.
std::vector<std::vector<Point>> series_runs(const Series& series, const ChartLayout& l) {
  std::vector<std::vector<Point>> runs(1);
  const std::size_t n = std::min(series.x.size(), series.y.size());
  for (std::size_t i = 0; i < n; ++i) {
    const double u = axis_coordinate(series.x[i], l.x.log), v = axis_coordinate(series.y[i], l.y.log);
    if (std::isfinite(u) && std::isfinite(v)) runs.back().push_back({l.px(u), l.py(v)});
    else if (!runs.back().empty()) runs.emplace_back();
  }
  if (runs.back().empty()) runs.pop_back();
  return runs;
}

// Segments along a polyline in image pixels (to GL's y-up pixels), dashed if asked: the dash
// pattern runs on across vertices.
void append_polyline(std::vector<SegmentInstance>& out, const std::vector<Point>& points, bool dashed, int scale,
                     float half_width, Rgba color, int height) {
  const double on = 9.0 * scale, period = on + 6.0 * scale;
  double phase = 0;  // distance travelled along the pattern
  auto add = [&](Point a, Point b) {
    out.push_back({float(a[0]), float(height - a[1]), float(b[0]), float(height - b[1]), half_width, color});
  };
  for (std::size_t i = 1; i < points.size(); ++i) {
    const Point a = points[i - 1], b = points[i];
    const double length = std::hypot(b[0] - a[0], b[1] - a[1]);
    if (!dashed || length == 0) {
      add(a, b);
      continue;
    }
    auto at = [&](double d) { return Point{a[0] + (b[0] - a[0]) * d / length, a[1] + (b[1] - a[1]) * d / length}; };
    for (double d = 0; d < length;) {
      const double in_period = std::fmod(phase, period);
      const double next = std::min(length, d + (in_period < on ? on - in_period : period - in_period));
      if (in_period < on) add(at(d), at(next));
      phase += next - d;
      d = next;
    }
  }
}

// ---------------------------------------------------------------- PNG, APNG

void append_u32(std::vector<std::uint8_t>& out, std::uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8) out.push_back(std::uint8_t(v >> shift));
}

void append_chunk(std::vector<std::uint8_t>& png, const char (&type)[5], const std::vector<std::uint8_t>& data) {
  append_u32(png, std::uint32_t(data.size()));
  const std::size_t start = png.size();
  png.insert(png.end(), type, type + 4);
  png.insert(png.end(), data.begin(), data.end());
  append_u32(png, std::uint32_t(crc32(0, png.data() + start, uInt(png.size() - start))));
}

void check_image(const Image& image, const char* who) {
  if (image.width <= 0 || image.height <= 0 || image.rgb.size() != std::size_t(image.width) * image.height * 3)
    throw std::invalid_argument(fmt::format("{}: image of {}x{} pixels has {} bytes", who, image.width, image.height,
                                            image.rgb.size()));
}

void write_atomically(const std::filesystem::path& file, const std::vector<std::uint8_t>& bytes) {
  io::write_atomic(file, {reinterpret_cast<const char*>(bytes.data()), bytes.size()});  // the one atomic writer
}

// libpng reports errors by longjmp: the message is kept here, in storage without destructors.
struct PngError {
  char message[256] = "";
};

void on_png_error(png_structp png, png_const_charp message) {
  std::snprintf(static_cast<PngError*>(png_get_error_ptr(png))->message, sizeof(PngError::message), "%s", message);
  png_longjmp(png, 1);
}
void on_png_warning(png_structp, png_const_charp) {}
void on_png_write(png_structp png, png_bytep data, png_size_t size) {
  auto* out = static_cast<std::vector<std::uint8_t>*>(png_get_io_ptr(png));
  out->insert(out->end(), data, data + size);
}
void on_png_flush(png_structp) {}

// PNG bytes of an RGB8 image; an empty result and `error` set when libpng fails.
std::vector<std::uint8_t> encode_png(const Image& image, PngError& error) {
  std::vector<std::uint8_t> bytes;
  std::vector<png_bytep> rows(std::size_t(image.height));
  for (int y = 0; y < image.height; ++y)
    rows[y] = const_cast<png_bytep>(&image.rgb[std::size_t(y) * image.width * 3]);
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &error, on_png_error, on_png_warning);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!info) {
    png_destroy_write_struct(&png, nullptr);
    std::snprintf(error.message, sizeof error.message, "out of memory");
    return {};
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    bytes.clear();
    return bytes;
  }
  png_set_write_fn(png, &bytes, on_png_write, on_png_flush);
  png_set_compression_level(png, 3);            // frames are many: speed over the last few percent
  png_set_filter(png, 0, PNG_FILTER_NONE);      // flat-shaded frames: smaller and twice as fast as SUB|UP
  png_set_IHDR(png, info, png_uint_32(image.width), png_uint_32(image.height), 8, PNG_COLOR_TYPE_RGB,
               PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  png_write_image(png, rows.data());
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return bytes;
}

int paeth(int a, int b, int c) {
  const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
  return pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
}

// PNG scanlines of `region`, unfiltered or each with the filter that minimises the sum of
// |residual| (the usual heuristic), ready for zlib.
std::vector<std::uint8_t> filtered_scanlines(const Image& image, Box region, bool adaptive) {
  const std::size_t row_bytes = std::size_t(region.width()) * 3;
  std::vector<std::uint8_t> out, zero(row_bytes, 0);
  out.reserve((row_bytes + 1) * region.height());
  std::array<std::vector<std::uint8_t>, 5> candidate;
  for (auto& c : candidate) c.resize(row_bytes);
  for (int y = region.y0; y < region.y1; ++y) {
    const std::uint8_t* cur = &image.rgb[(std::size_t(y) * image.width + region.x0) * 3];
    const std::uint8_t* up = y > region.y0 ? cur - std::size_t(image.width) * 3 : zero.data();
    long best_sum = -1;
    int best = 0;
    for (int f = 0; f < (adaptive ? 5 : 1); ++f) {
      long sum = 0;
      for (std::size_t i = 0; i < row_bytes; ++i) {
        const int a = i >= 3 ? cur[i - 3] : 0, b = up[i], c = i >= 3 ? up[i - 3] : 0;
        const int predictor = f == 0 ? 0 : f == 1 ? a : f == 2 ? b : f == 3 ? (a + b) / 2 : paeth(a, b, c);
        const std::uint8_t residual = std::uint8_t(cur[i] - predictor);
        candidate[f][i] = residual;
        sum += std::abs(int(std::int8_t(residual)));
      }
      if (best_sum < 0 || sum < best_sum) best_sum = sum, best = f;
    }
    out.push_back(std::uint8_t(best));
    out.insert(out.end(), candidate[best].begin(), candidate[best].end());
  }
  return out;
}

std::vector<std::uint8_t> deflate_bytes(const std::vector<std::uint8_t>& data) {
  uLongf size = compressBound(uLong(data.size()));
  std::vector<std::uint8_t> out(size);
  // Level 6: level 9 saves ~2.5% on rendered frames at six times the time.
  if (compress2(out.data(), &size, data.data(), uLong(data.size()), 6) != Z_OK)
    throw std::runtime_error("write_apng: zlib compression failed");
  out.resize(size);
  return out;
}

// The smallest rectangle holding every pixel that differs between two images of one size
// (one pixel if none does: APNG frames cannot be empty).
Box changed_region(const Image& before, const Image& after) {
  Box box{after.width, after.height, 0, 0};
  for (int y = 0; y < after.height; ++y)
    for (int x = 0; x < after.width; ++x) {
      const std::size_t i = (std::size_t(y) * after.width + x) * 3;
      if (std::equal(&after.rgb[i], &after.rgb[i] + 3, &before.rgb[i])) continue;
      box.x0 = std::min(box.x0, x), box.y0 = std::min(box.y0, y);
      box.x1 = std::max(box.x1, x + 1), box.y1 = std::max(box.y1, y + 1);
    }
  return box.x1 > box.x0 ? box : Box{0, 0, 1, 1};
}

// ---------------------------------------------------------------- benchmark scene

struct Scene {
  Frame frame;
  View view;
};

// A square lattice of about n grains of radius 0.5 touching their neighbours, bonded to them,
// slightly rotated, with a smooth value field and a few broken bonds.
Scene lattice_scene(int n_grains) {
  const int side = std::max(1, int(std::lround(std::sqrt(double(std::max(1, n_grains))))));
  Scene scene;
  Frame& f = scene.frame;
  for (int j = 0; j < side; ++j)
    for (int i = 0; i < side; ++i) {
      f.x.push_back(i);
      f.y.push_back(j);
      f.radius.push_back(0.5);
      f.rotation.push_back(0.6 * std::sin(0.05 * i) * std::cos(0.07 * j));
      f.value.push_back(0.5 + 0.5 * std::sin(0.03 * i + 0.04 * j));
      const int k = j * side + i;
      if (i + 1 < side) f.bonds.push_back({k, k + 1});
      if (j + 1 < side) f.bonds.push_back({k, k + side});
    }
  for (std::size_t b = 0; b < f.bonds.size(); ++b) f.broken.push_back(b % 97 == 0);
  f.caption = fmt::format("benchmark   {} grains   {} bonds", f.x.size(), f.bonds.size());
  scene.view = {-0.5, -0.5, side - 0.5, side - 0.5, 0.0, 1.0, "value"};
  return scene;
}

template <class F>
double median_seconds(int repeats, F&& run) {
  std::vector<double> seconds;
  for (int r = 0; r < std::max(1, repeats); ++r) {
    const auto start = std::chrono::steady_clock::now();
    run();
    seconds.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  return io::median(seconds);
}

}  // namespace

// ---------------------------------------------------------------- Renderer

struct Renderer::Impl {
  using Context = std::unique_ptr<std::remove_pointer_t<OSMesaContext>, decltype(&OSMesaDestroyContext)>;
  int width, height;
  Context context{nullptr, &OSMesaDestroyContext};
  std::vector<std::uint8_t> rgba;  // OSMesa's colour buffer, bottom row first
  GLuint disc_program = 0, segment_program = 0;
  GLuint quad = 0, disc_vao = 0, disc_buffer = 0, segment_vao = 0, segment_buffer = 0;

  Impl(int w, int h) : width(w), height(h) {
    if (w <= 0 || h <= 0) throw std::runtime_error(fmt::format("Renderer: invalid image size {}x{}", w, h));
    const int attributes[] = {OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 0, OSMESA_STENCIL_BITS, 0,
                              OSMESA_ACCUM_BITS, 0, OSMESA_PROFILE, OSMESA_CORE_PROFILE,
                              OSMESA_CONTEXT_MAJOR_VERSION, 3, OSMESA_CONTEXT_MINOR_VERSION, 3, 0};
    context.reset(OSMesaCreateContextAttribs(attributes, nullptr));
    if (!context) throw std::runtime_error("Renderer: cannot create an OSMesa OpenGL 3.3 core-profile context");
    rgba.resize(std::size_t(w) * h * 4);
    make_current();
    disc_program = link_program(kDiscVertex, kDiscFragment);
    segment_program = link_program(kSegmentVertex, kSegmentFragment);
    const float corners[] = {-1, -1, 1, -1, -1, 1, 1, 1};
    glGenBuffers(1, &quad);
    glBindBuffer(GL_ARRAY_BUFFER, quad);
    glBufferData(GL_ARRAY_BUFFER, sizeof corners, corners, GL_STATIC_DRAW);
    disc_vao = instanced_vao(disc_buffer);
    instance_attribute(1, 4, GL_FLOAT, offsetof(DiscInstance, x), sizeof(DiscInstance));
    instance_attribute(2, 4, GL_UNSIGNED_BYTE, offsetof(DiscInstance, fill), sizeof(DiscInstance));
    segment_vao = instanced_vao(segment_buffer);
    instance_attribute(1, 4, GL_FLOAT, offsetof(SegmentInstance, x0), sizeof(SegmentInstance));
    instance_attribute(2, 1, GL_FLOAT, offsetof(SegmentInstance, half_width), sizeof(SegmentInstance));
    instance_attribute(3, 4, GL_UNSIGNED_BYTE, offsetof(SegmentInstance, color), sizeof(SegmentInstance));
    glBindVertexArray(0);
    if (const GLenum error = glGetError(); error != GL_NO_ERROR)
      throw std::runtime_error(fmt::format("Renderer: OpenGL setup failed (error 0x{:x})", error));
  }

  ~Impl() {
    make_current();
    glDeleteVertexArrays(1, &disc_vao);
    glDeleteVertexArrays(1, &segment_vao);
    const GLuint buffers[] = {quad, disc_buffer, segment_buffer};
    glDeleteBuffers(3, buffers);
    glDeleteProgram(disc_program);
    glDeleteProgram(segment_program);
  }

  void make_current() {
    if (!OSMesaMakeCurrent(context.get(), rgba.data(), GL_UNSIGNED_BYTE, width, height))
      throw std::runtime_error(fmt::format("Renderer: cannot bind a {}x{} OSMesa buffer", width, height));
  }

  // A vertex array with the shared unit quad at location 0 and a fresh instance buffer bound.
  GLuint instanced_vao(GLuint& instance_buffer) {
    GLuint vao = 0;
    glGenVertexArrays(1, &vao);
    glBindVertexArray(vao);
    glBindBuffer(GL_ARRAY_BUFFER, quad);
    glEnableVertexAttribArray(0);
    glVertexAttribPointer(0, 2, GL_FLOAT, GL_FALSE, 0, nullptr);
    glGenBuffers(1, &instance_buffer);
    glBindBuffer(GL_ARRAY_BUFFER, instance_buffer);
    return vao;
  }

  // Makes this renderer's context current and clears the whole image.
  void begin() {
    make_current();
    glViewport(0, 0, width, height);
    glDisable(GL_SCISSOR_TEST);
    glDisable(GL_DEPTH_TEST);
    glClearColor(kBackground[0] / 255.f, kBackground[1] / 255.f, kBackground[2] / 255.f, 1.f);
    glClear(GL_COLOR_BUFFER_BIT);
    glEnable(GL_BLEND);
    glBlendFunc(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA);
  }

  // Later drawing (and clear_box) stays inside `box` (image coordinates).
  void clip(Box box) {
    glEnable(GL_SCISSOR_TEST);
    glScissor(box.x0, height - box.y1, std::max(0, box.width()), std::max(0, box.height()));
  }

  void clear_clip() { glClear(GL_COLOR_BUFFER_BIT); }

  void set_view_uniforms(GLuint program, const Transform& t) {
    glUseProgram(program);
    glUniform2f(glGetUniformLocation(program, "u_scale"), t.sx, t.sy);
    glUniform2f(glGetUniformLocation(program, "u_offset"), t.ox, t.oy);
    glUniform2f(glGetUniformLocation(program, "u_viewport"), float(width), float(height));
  }

  template <class Instance>
  void draw_instances(GLuint vao, GLuint buffer, std::span<const Instance> items) {
    if (items.empty()) return;
    glBindVertexArray(vao);
    glBindBuffer(GL_ARRAY_BUFFER, buffer);
    glBufferData(GL_ARRAY_BUFFER, GLsizeiptr(items.size_bytes()), items.data(), GL_STREAM_DRAW);
    glDrawArraysInstanced(GL_TRIANGLE_STRIP, 0, 4, GLsizei(items.size()));
    glBindVertexArray(0);
  }

  void draw_discs(std::span<const DiscInstance> discs, const Transform& t, float outline_px, float mark_px) {
    set_view_uniforms(disc_program, t);
    glUniform1f(glGetUniformLocation(disc_program, "u_outline_px"), outline_px);
    glUniform1f(glGetUniformLocation(disc_program, "u_mark_px"), mark_px);
    glUniform3f(glGetUniformLocation(disc_program, "u_ink"), kInk[0] / 255.f, kInk[1] / 255.f, kInk[2] / 255.f);
    draw_instances(disc_vao, disc_buffer, discs);
  }

  void draw_segments(std::span<const SegmentInstance> segments, const Transform& t) {
    set_view_uniforms(segment_program, t);
    draw_instances(segment_vao, segment_buffer, segments);
  }

  // Waits for GL and returns the image top row first.
  Image read() {
    glFinish();
    Image image{width, height, std::vector<std::uint8_t>(std::size_t(width) * height * 3)};
    for (int y = 0; y < height; ++y) {
      const std::uint8_t* src = &rgba[std::size_t(height - 1 - y) * width * 4];
      std::uint8_t* dst = &image.rgb[std::size_t(y) * width * 3];
      for (int x = 0; x < width; ++x, src += 4, dst += 3) dst[0] = src[0], dst[1] = src[1], dst[2] = src[2];
    }
    return image;
  }
};

Renderer::Renderer(int width, int height) : impl_(std::make_unique<Impl>(width, height)) {}
Renderer::~Renderer() = default;
int Renderer::width() const { return impl_->width; }
int Renderer::height() const { return impl_->height; }

std::array<double, 2> Renderer::world_to_pixel(const View& view, double x, double y) const {
  const WorldMap m = world_map(frame_layout(impl_->width, impl_->height), view);
  return {m.scale * x + m.ox, m.oy - m.scale * y};
}

Image Renderer::draw(const Frame& frame, const View& view) {
  check_frame(frame);
  Impl& gl = *impl_;
  const FrameLayout layout = frame_layout(gl.width, gl.height);
  const WorldMap map = world_map(layout, view);
  const std::size_t n = frame.x.size();
  const double span = view.vmax - view.vmin;

  std::vector<DiscInstance> discs(n);
  double radius_sum = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const double v = frame.value.empty() ? kNaN : frame.value[k];
    const Rgb c = std::isnan(v) ? kNoValue : colormap(span != 0 ? (v - view.vmin) / span : 0.5);
    discs[k] = {float(frame.x[k]), float(frame.y[k]), float(frame.radius[k]),
                frame.rotation.empty() ? 0.f : float(frame.rotation[k]), {c[0], c[1], c[2], 255}};
    radius_sum += frame.radius[k];
  }
  // Bond width follows the typical grain size in pixels, so dense lattices are not buried in lines.
  const double radius_px = n ? map.scale * radius_sum / n : 0;
  const float bond_half_width = float(std::min(0.75 * layout.scale, 0.08 * radius_px));
  std::vector<SegmentInstance> bonds;
  bonds.reserve(frame.bonds.size() + 8);
  for (std::size_t b = 0; b < frame.bonds.size(); ++b) {
    const auto [i, j] = frame.bonds[b];
    const float xi = float(frame.x[i]), yi = float(frame.y[i]), xj = float(frame.x[j]), yj = float(frame.y[j]);
    if (frame.broken.empty() || !frame.broken[b]) {
      bonds.push_back({xi, yi, xj, yj, bond_half_width, kBond});
      continue;
    }
    // A broken bond: two red stubs from the grains towards each other with a gap between.
    const float stub = 0.35f;
    bonds.push_back({xi, yi, xi + stub * (xj - xi), yi + stub * (yj - yi), 1.5f * bond_half_width, kBrokenBond});
    bonds.push_back({xj, yj, xj + stub * (xi - xj), yj + stub * (yi - yj), 1.5f * bond_half_width, kBrokenBond});
  }

  const Transform t = gl_transform(map, gl.height);
  gl.begin();
  gl.clip(layout.plot);
  gl.draw_discs(discs, t, 1.0f * layout.scale, 1.25f * layout.scale);
  gl.draw_segments(bonds, t);
  Image image = gl.read();
  draw_colour_bar(image, layout, view);
  draw_text(image, layout.pad, layout.pad, frame.caption, layout.scale, kInk);
  return image;
}

Image Renderer::chart(const Chart& chart) {
  Impl& gl = *impl_;
  const ChartLayout l = chart_layout(chart, gl.width, gl.height);
  const int s = l.scale, height = gl.height;
  const float line_half_width = 1.25f + 0.25f * s;  // at least 3 px wide
  const float marker_radius = 2.5f + 1.0f * s;
  auto rgba = [](Rgb c) { return Rgba{c[0], c[1], c[2], 255}; };
  auto marker = [&](Point p, Rgb c) { return DiscInstance{float(p[0]), float(height - p[1]), marker_radius, 0, rgba(c)}; };

  std::vector<SegmentInstance> lines;
  std::vector<DiscInstance> markers;
  // Grid lines on pixel centres, so they stay one crisp pixel wide.
  auto grid = [&](double x0, double y0, double x1, double y1) {
    lines.push_back({float(x0), float(height - y0), float(x1), float(height - y1), 0.5f * s, kGrid});
  };
  for (const double u : l.x.major) {
    const double x = std::floor(l.px(u)) + 0.5;
    grid(x, l.plot.y0, x, l.plot.y1);
  }
  for (const double v : l.y.major) {
    const double y = std::floor(l.py(v)) + 0.5;
    grid(l.plot.x0, y, l.plot.x1, y);
  }
  std::vector<std::vector<std::vector<Point>>> runs;
  for (const Series& series : chart.series) {
    runs.push_back(series_runs(series, l));
    for (const auto& run : runs.back()) {
      if (series.lines) append_polyline(lines, run, series.dashed, s, line_half_width, rgba(series.color), height);
      if (series.markers)
        for (const Point& p : run) markers.push_back(marker(p, series.color));
    }
  }
  const Transform pixels;
  gl.begin();
  gl.clip(grow(l.plot, int(marker_radius + 1)));  // points on the axis limits are drawn whole
  gl.draw_segments(lines, pixels);
  gl.draw_discs(markers, pixels, 0, 0);

  // Legend: in the plot corner that covers the fewest data points, cleared to the background.
  std::vector<std::size_t> named;
  int name_width = 0;
  for (std::size_t i = 0; i < chart.series.size(); ++i)
    if (!chart.series[i].name.empty()) named.push_back(i), name_width = std::max(name_width, text_width(chart.series[i].name, s));
  const int row = 12 * s, sample = 24 * s, inset = 6 * s;
  Box legend;
  if (!named.empty()) {
    const int w = 4 * s + sample + 6 * s + name_width + 6 * s, h = int(named.size()) * row + 4 * s;
    const Box corners[] = {{l.plot.x1 - inset - w, l.plot.y0 + inset, l.plot.x1 - inset, l.plot.y0 + inset + h},
                           {l.plot.x0 + inset, l.plot.y0 + inset, l.plot.x0 + inset + w, l.plot.y0 + inset + h},
                           {l.plot.x1 - inset - w, l.plot.y1 - inset - h, l.plot.x1 - inset, l.plot.y1 - inset},
                           {l.plot.x0 + inset, l.plot.y1 - inset - h, l.plot.x0 + inset + w, l.plot.y1 - inset}};
    std::size_t fewest = std::numeric_limits<std::size_t>::max();
    for (const Box& box : corners) {
      std::size_t covered = 0;
      for (const auto& series_runs : runs)
        for (const auto& run : series_runs)
          for (const Point& p : run) covered += p[0] >= box.x0 && p[0] < box.x1 && p[1] >= box.y0 && p[1] < box.y1;
      if (covered < fewest) fewest = covered, legend = box;
    }
    gl.clip(legend);
    gl.clear_clip();
    std::vector<SegmentInstance> samples;
    std::vector<DiscInstance> sample_markers;
    for (std::size_t r = 0; r < named.size(); ++r) {
      const Series& series = chart.series[named[r]];
      const double y = legend.y0 + 2 * s + r * row + row / 2.0, x0 = legend.x0 + 4 * s, x1 = x0 + sample;
      if (series.lines)
        append_polyline(samples, {{x0, y}, {x1, y}}, series.dashed, s, line_half_width, rgba(series.color), height);
      if (series.markers) sample_markers.push_back(marker({(x0 + x1) / 2, y}, series.color));
    }
    gl.draw_segments(samples, pixels);
    gl.draw_discs(sample_markers, pixels, 0, 0);
  }
  Image image = gl.read();

  // Axes, ticks and text on the CPU: crisp and the same on every GL.
  frame_rect(image, l.plot, s, kInk);
  const int tick = 5 * s, text = kGlyph * s;
  auto x_tick = [&](double u, int length) {
    const int x = int(std::floor(l.px(u)));
    fill_rect(image, {x, l.plot.y1 + s, x + s, l.plot.y1 + s + length}, kInk);
    return x;
  };
  auto y_tick = [&](double v, int length) {
    const int y = int(std::floor(l.py(v)));
    fill_rect(image, {l.plot.x0 - s - length, y, l.plot.x0 - s, y + s}, kInk);
    return y;
  };
  for (const double u : l.x.minor) x_tick(u, tick / 2);
  for (const double v : l.y.minor) y_tick(v, tick / 2);
  for (std::size_t i = 0; i < l.x.major.size(); ++i) {
    const int x = x_tick(l.x.major[i], tick);
    draw_text(image, x - text_width(l.x.labels[i], s) / 2, l.plot.y1 + s + tick + 4 * s, l.x.labels[i], s, kInk);
  }
  int ytick_width = 0;
  for (std::size_t i = 0; i < l.y.major.size(); ++i) {
    const int y = y_tick(l.y.major[i], tick);
    const int w = text_width(l.y.labels[i], s);
    ytick_width = std::max(ytick_width, w);
    draw_text(image, l.plot.x0 - s - tick - 4 * s - w, y - text / 2, l.y.labels[i], s, kInk);
  }
  const int plot_cx = (l.plot.x0 + l.plot.x1) / 2, plot_cy = (l.plot.y0 + l.plot.y1) / 2;
  draw_text(image, plot_cx - text_width(chart.xlabel, s) / 2, l.plot.y1 + s + tick + 4 * s + text + 6 * s, chart.xlabel,
            s, kInk);
  draw_text(image, l.pad, plot_cy - text_width(chart.ylabel, s) / 2, chart.ylabel, s, kInk, Direction::up);
  draw_text(image, plot_cx - text_width(chart.title, s) / 2, l.pad, chart.title, s, kInk);
  if (!named.empty()) {
    frame_rect(image, legend, std::max(1, s / 2), {150, 150, 150});
    for (std::size_t r = 0; r < named.size(); ++r)
      draw_text(image, legend.x0 + 4 * s + sample + 6 * s, legend.y0 + 2 * s + int(r) * row + row / 2 - text / 2,
                chart.series[named[r]].name, s, kInk);
  }
  return image;
}

// ---------------------------------------------------------------- free functions

std::array<std::uint8_t, 3> colormap(double t) {
  if (!(t > 0)) t = 0;  // also NaN
  if (t > 1) t = 1;
  const auto& c = kViridis[std::lround(t * 255)];
  return {std::uint8_t(std::lround(c[0] * 255)), std::uint8_t(std::lround(c[1] * 255)),
          std::uint8_t(std::lround(c[2] * 255))};
}

void write_png(const std::filesystem::path& file, const Image& image) {
  check_image(image, "write_png");
  PngError error;
  const std::vector<std::uint8_t> bytes = encode_png(image, error);
  if (bytes.empty()) throw std::runtime_error(fmt::format("cannot write {}: libpng: {}", file.string(), error.message));
  write_atomically(file, bytes);
}

Image read_png(const std::filesystem::path& file) {
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&png, file.c_str()))
    throw std::runtime_error(fmt::format("cannot read {}: {}", file.string(), png.message));
  png.format = PNG_FORMAT_RGB;
  Image image{int(png.width), int(png.height), std::vector<std::uint8_t>(PNG_IMAGE_SIZE(png))};
  if (!png_image_finish_read(&png, nullptr, image.rgb.data(), 0, nullptr)) {
    const std::string message = png.message;
    png_image_free(&png);
    throw std::runtime_error(fmt::format("cannot read {}: {}", file.string(), message));
  }
  return image;
}

void write_apng(const std::filesystem::path& file, const std::vector<Image>& frames, int delay_ms) {
  if (frames.empty()) throw std::invalid_argument(fmt::format("write_apng {}: no frames", file.string()));
  const Image& first = frames.front();
  for (const Image& f : frames) {
    check_image(f, "write_apng");
    if (f.width != first.width || f.height != first.height)
      throw std::invalid_argument(fmt::format("write_apng {}: frames of {}x{} and {}x{} pixels", file.string(),
                                              first.width, first.height, f.width, f.height));
  }
  std::vector<std::uint8_t> png = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'}, data;
  append_u32(data, std::uint32_t(first.width));
  append_u32(data, std::uint32_t(first.height));
  data.insert(data.end(), {8, 2, 0, 0, 0});  // 8-bit RGB, deflate, adaptive filters, no interlace
  append_chunk(png, "IHDR", data);
  data.clear();
  append_u32(data, std::uint32_t(frames.size()));
  append_u32(data, 0);  // loop for ever
  append_chunk(png, "acTL", data);
  std::uint32_t sequence = 0;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    // After the first frame only the changed rectangle is stored; the rest stays on the canvas.
    const Box region = i == 0 ? Box{0, 0, first.width, first.height} : changed_region(frames[i - 1], frames[i]);
    data.clear();
    append_u32(data, sequence++);
    append_u32(data, std::uint32_t(region.width()));
    append_u32(data, std::uint32_t(region.height()));
    append_u32(data, std::uint32_t(region.x0));
    append_u32(data, std::uint32_t(region.y0));
    const int delay = std::clamp(delay_ms, 0, 65535);
    data.insert(data.end(), {std::uint8_t(delay >> 8), std::uint8_t(delay), 0x03, 0xe8});  // delay / 1000 s
    data.insert(data.end(), {0, 0});  // dispose: none; blend: source
    append_chunk(png, "fcTL", data);
    // Flat-shaded frames often compress best unfiltered, photographic ones filtered: keep the smaller.
    std::vector<std::uint8_t> compressed = deflate_bytes(filtered_scanlines(frames[i], region, false));
    if (std::vector<std::uint8_t> filtered = deflate_bytes(filtered_scanlines(frames[i], region, true));
        filtered.size() < compressed.size())
      compressed = std::move(filtered);
    if (i == 0) {
      append_chunk(png, "IDAT", compressed);
      continue;
    }
    data.clear();
    append_u32(data, sequence++);
    data.insert(data.end(), compressed.begin(), compressed.end());
    append_chunk(png, "fdAT", data);
  }
  append_chunk(png, "IEND", {});
  write_atomically(file, png);
}

Image downscale(const Image& image, int factor) {
  check_image(image, "downscale");
  if (factor < 1 || factor > std::min(image.width, image.height))
    throw std::invalid_argument(fmt::format("downscale: factor {} for a {}x{} image", factor, image.width, image.height));
  Image out{image.width / factor, image.height / factor, {}};
  out.rgb.resize(std::size_t(out.width) * out.height * 3);
  const int area = factor * factor;
  for (int y = 0; y < out.height; ++y)
    for (int x = 0; x < out.width; ++x)
      for (int c = 0; c < 3; ++c) {
        int sum = 0;
        for (int dy = 0; dy < factor; ++dy)
          for (int dx = 0; dx < factor; ++dx)
            sum += image.rgb[(std::size_t(y * factor + dy) * image.width + x * factor + dx) * 3 + c];
        out.rgb[(std::size_t(y) * out.width + x) * 3 + c] = std::uint8_t((sum + area / 2) / area);
      }
  return out;
}

double benchmark_frame(int n_grains, int width, int height, int repeats) {
  const Scene scene = lattice_scene(n_grains);
  Renderer renderer(width, height);
  renderer.draw(scene.frame, scene.view);  // warm-up: shader compilation happens on first use
  return median_seconds(repeats, [&] { renderer.draw(scene.frame, scene.view); });
}

double benchmark_png(int n_grains, int width, int height, int repeats) {
  const Scene scene = lattice_scene(n_grains);
  const Image image = Renderer(width, height).draw(scene.frame, scene.view);
  const std::filesystem::path file = std::filesystem::temp_directory_path() /
      fmt::format("lagrain-bench-{}.png", std::chrono::steady_clock::now().time_since_epoch().count());
  const double seconds = median_seconds(repeats, [&] { write_png(file, image); });
  std::error_code ignored;
  std::filesystem::remove(file, ignored);
  return seconds;
}

}  // namespace lagrain::render

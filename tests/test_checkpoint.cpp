// checkpoint.bin is never trusted: a checkpoint that is damaged (any byte flipped, cut short) or
// belongs to another model (the packing file edited under the same scene text) is refused with
// exit 2 and one line naming it and what differs, the run folder left as it was; a sound one
// resumes. Through the binary as a user meets it, and byte by byte through the reader.
#include <cmath>
#include <catch2/catch.hpp>
#include <algorithm>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.output;
import lagrain.testing;

using namespace lagrain;
namespace fs = std::filesystem;
using Catch::Contains;

namespace {

// A 10 x 6 square packing from a file: 60 grains, the top row sheared.
std::string packing(int rows) {
  std::string csv = "x,y,radius\n";
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < 10; ++i) csv += std::to_string(i) + "," + std::to_string(j) + ",0.5\n";
  return csv;
}

const std::string kScene = R"([grains]
lattice = "file"
file = "packing.csv"
)" + lagrain::testing::clamped_bottom + R"([[constraint]]
select = "top"
ux = 0.5
uy = 0.0
rotation = 0.0
[path]
step = 0.1
[render]
frames = false
)";

void flip(std::string& bytes, std::size_t at) { bytes[at] = static_cast<char>(bytes[at] ^ 0x5a); }

}  // namespace

TEST_CASE("ResumeRefusesADamagedOrForeignCheckpointInOneLineAndTouchesNothing") {
  const testing::TempDir dir;
  dir.write("packing.csv", packing(6));
  dir.write("scene.toml", kScene);
  REQUIRE(testing::run_binary(dir, "run scene.toml --out out").status == 0);
  const fs::path out = dir.path / "out", file = out / "checkpoint.bin";  // the binary names it out/checkpoint.bin
  const std::string good = testing::read(file), path_csv = testing::read(out / "path.csv");
  REQUIRE(good.size() > 200);

  struct Damage {
    const char* name;
    std::function<void()> apply;
    const char* says;
  };
  const std::vector<Damage> cases = {
      {"packing file with 30 fewer grains, same scene text", [&] { dir.write("packing.csv", packing(3)); },
       "belongs to another model: grain count 60 in the checkpoint, 30 in the scene"},
      {"one radius changed by 1e-10 in the packing file (the same pairs)", [&] {
         std::string p = packing(6);
         p.replace(p.find("\n3,2,0.5\n"), 9, "\n3,2,0.4999999999\n");
         dir.write("packing.csv", p);
       }, "the grain positions or radii differ"},
      {"bytes flipped in the payload", [&] {
         std::string b = good;
         flip(b, b.size() - 40), flip(b, b.size() / 2);
         dir.write("out/checkpoint.bin", b);
       }, "its payload's checksum does not match"},
      {"bytes flipped in the header", [&] {
         std::string b = good;
         flip(b, 17), flip(b, 90);
         dir.write("out/checkpoint.bin", b);
       }, "its header's checksum does not match"},
      {"truncated", [&] { dir.write("out/checkpoint.bin", good.substr(0, good.size() - 100)); }, "truncated checkpoint"},
      {"truncated inside the header", [&] { dir.write("out/checkpoint.bin", good.substr(0, 50)); }, "truncated checkpoint"},
  };
  for (const Damage& d : cases) {
    INFO(d.name);
    dir.write("packing.csv", packing(6));
    dir.write("out/checkpoint.bin", good);
    d.apply();
    const auto before = testing::snapshot(out);
    const testing::Run r = testing::run_binary(dir, "run scene.toml --out out --resume");
    INFO("stderr: " << r.err);
    CHECK(r.status == 2);
    CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
    CHECK_THAT(r.err, Contains("--resume: out/checkpoint.bin: "));
    CHECK_THAT(r.err, Contains(d.says));
    CHECK(testing::snapshot(out) == before);  // listing, contents and modification times
  }
  // The sound checkpoint still resumes, and rewrites the finished run as it was.
  dir.write("packing.csv", packing(6));
  dir.write("out/checkpoint.bin", good);
  REQUIRE(testing::run_binary(dir, "run scene.toml --out out --resume").status == 0);
  CHECK(testing::read(out / "path.csv") == path_csv);
}

TEST_CASE("AFreshRunRemovesAnOldCheckpointAndRelaxRefusesResume") {
  const testing::TempDir dir;
  dir.write("packing.csv", packing(6));
  dir.write("scene.toml", kScene);
  REQUIRE(testing::run_binary(dir, "run scene.toml --out out").status == 0);
  REQUIRE(fs::exists(dir.path / "out" / "checkpoint.bin"));
  std::string relax = kScene;
  relax.replace(relax.find("[path]\n"), 7, "[path]\nmethod = \"relax\"\n");
  dir.write("relax.toml", relax);
  REQUIRE(testing::run_binary(dir, "run relax.toml --out out").status == 0);  // relax keeps no checkpoint
  CHECK_FALSE(fs::exists(dir.path / "out" / "checkpoint.bin"));
  const auto before = testing::snapshot(dir.path / "out");
  const testing::Run r = testing::run_binary(dir, "run relax.toml --out out --resume");
  CHECK(r.status == 2);
  CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
  CHECK_THAT(r.err, Contains("method = \"relax\" keeps no checkpoint"));
  CHECK(testing::snapshot(dir.path / "out") == before);
}

namespace {

// The last checkpoint of a short traced path on a small membrane with failures (so pins, broken
// pairs and critical points are in it).
struct Saved {
  assembly::Model model;
  continuation::Checkpoint last;
};
Saved small_run() {
  auto sc = testing::stretch_block(4, 2, 0.2);
  sc.failure.stretch = 0.03;
  Saved s{assembly::build_model(sc), {}};
  scene::PathOptions o;
  o.lambda_end = 1, o.step = 0.2, o.max_steps = 12;
  continuation::trace(s.model, o, [](const continuation::Step&) { return true; },
                      [&](const continuation::Checkpoint& c) { s.last = c; });
  return s;
}

}  // namespace

TEST_CASE("EveryFlippedByteAndEveryTruncationOfACheckpointIsRefused") {
  const Saved s = small_run();
  REQUIRE(s.last.step > 1);
  const std::string frame = output::frame_checkpoint(s.last, s.model);
  const auto back = output::parse_checkpoint(frame, s.model, "c.bin");
  CHECK(output::serialize(back) == output::serialize(s.last));  // every field read back as written
  for (std::size_t at = 0; at < frame.size(); ++at)
    for (const unsigned char bit : {0x01, 0x80}) {
      std::string b = frame;
      b[at] = static_cast<char>(b[at] ^ bit);
      INFO("byte " << at << " of " << frame.size() << ", bit " << int(bit));
      REQUIRE_THROWS_AS(output::parse_checkpoint(b, s.model, "c.bin"), output::CheckpointError);
    }
  for (std::size_t n = 0; n < frame.size(); ++n) {
    INFO("first " << n << " bytes");
    REQUIRE_THROWS_WITH(output::parse_checkpoint(std::string_view(frame).substr(0, n), s.model, "c.bin"),
                        Contains("c.bin: truncated checkpoint"));
  }
  REQUIRE_THROWS_WITH(output::parse_checkpoint(frame + "x", s.model, "c.bin"), Contains("damaged checkpoint"));
  // A checkpoint of format 1 (the unframed payload behind "LGCKP1") is named as such.
  REQUIRE_THROWS_WITH(output::parse_checkpoint(std::string("LGCKP1\0\0", 8) + output::serialize(s.last), s.model, "c.bin"),
                      Contains("c.bin: checkpoint format 1, this lagrain reads format 4"));
}

TEST_CASE("ACheckpointOfAnotherModelNamesWhatDiffers") {
  const Saved s = small_run();
  const std::string frame = output::frame_checkpoint(s.last, s.model);
  const std::vector<std::pair<std::function<void(assembly::Model&)>, std::string>> edits = {
      {[](assembly::Model& m) { m.grains[1].radius *= 1.01; }, "grain positions or radii"},
      {[](assembly::Model& m) { std::swap(m.pairs[0].i, m.pairs[0].j); }, "pair list"},
      {[](assembly::Model& m) { m.constants[2].b *= 2; }, "interaction constants"},
      {[](assembly::Model& m) { m.ubar.back() += 0.5; }, "constraints"},
      {[](assembly::Model& m) { m.load[0] = 1; }, "loads"},
      {[](assembly::Model& m) { m.limits[3].stretch = 0.5; }, "failure thresholds"},
      {[](assembly::Model& m) { m.friction = 0.3; }, "contact law or friction"},
      {[](assembly::Model& m) { m.tangential_stiffness *= 2; }, "contact law or friction"},
      {[](assembly::Model& m) { m.grains.pop_back(); }, "grain count 8 in the checkpoint, 7 in the scene"},
  };
  for (const auto& [edit, says] : edits) {
    assembly::Model other = s.model;
    edit(other);
    REQUIRE_THROWS_WITH(output::parse_checkpoint(frame, other, "c.bin"), Contains("c.bin: belongs to another model") && Contains(says));
  }
}

TEST_CASE("TheCheckpointPayloadChecksEverySizeBeforeUse") {
  const Saved s = small_run();
  const std::string payload = output::serialize(s.last);
  // The count of u follows the version, step, arc, ds, neg_ref, lambda_sign, refinements, lambda.
  constexpr std::size_t u_count = 4 + 4 + 8 + 8 + 4 + 4 + 4 + 8;
  std::uint64_t n = 0;
  std::memcpy(&n, payload.data() + u_count, sizeof n);
  REQUIRE(n == s.last.u.size());
  for (const std::uint64_t huge : {std::uint64_t{1} << 61, ~std::uint64_t{0}, n + 1}) {
    std::string b = payload;
    std::memcpy(b.data() + u_count, &huge, sizeof huge);
    REQUIRE_THROWS_AS(output::deserialize(b), std::runtime_error);
    // Framed with valid checksums, it is still refused by the reader, not used.
    REQUIRE_THROWS_AS(output::parse_checkpoint(output::frame_payload(b, s.model), s.model, "c.bin"), output::CheckpointError);
  }
  std::string future = payload;
  future[0] = 99;  // the path state's own version
  REQUIRE_THROWS_WITH(output::deserialize(future), Contains("version 99"));
  // Sizes that fit the bytes but not the model.
  continuation::Checkpoint c = s.last;
  c.tangent.push_back(0);
  REQUIRE_THROWS_WITH(output::parse_checkpoint(output::frame_checkpoint(c, s.model), s.model, "c.bin"),
                      Contains("tangent"));
  c = s.last;
  c.prescribed_dofs.back() = s.model.dofs();
  REQUIRE_THROWS_WITH(output::parse_checkpoint(output::frame_checkpoint(c, s.model), s.model, "c.bin"),
                      Contains("out of range"));
  // Friction's history: only with friction, each contact in range, finite and in order.
  c = s.last;
  c.friction.contacts.push_back({0, 1, 0.1, 1, 0, 0, 0, false});
  REQUIRE_THROWS_WITH(output::parse_checkpoint(output::frame_checkpoint(c, s.model), s.model, "c.bin"),
                      Contains("friction's history in a model without friction"));
  assembly::Model frictional = s.model;
  frictional.friction = 0.5;
  for (const assembly::Friction bad : {assembly::Friction{1, 1, 0, 1, 0, 0, 0, false},
                                      assembly::Friction{0, 99, 0, 1, 0, 0, 0, false},
                                      assembly::Friction{0, 1, NAN, 1, 0, 0, 0, false}}) {
    c.friction.contacts = {bad};
    REQUIRE_THROWS_WITH(output::parse_checkpoint(output::frame_checkpoint(c, frictional), frictional, "c.bin"),
                        Contains("friction contact"));
  }
  c.friction.contacts = {{0, 2, 0, 1, 0, 0, 0, false}, {0, 1, 0, 1, 0, 0, 0, false}};
  REQUIRE_THROWS_WITH(output::parse_checkpoint(output::frame_checkpoint(c, frictional), frictional, "c.bin"),
                      Contains("not in order"));
  c.friction.contacts = {{0, 1, 0.25, 1, 0, 0, 0, true}, {0, 2, 0, 1, 0, 0, 0, false}};
  const auto back = output::parse_checkpoint(output::frame_checkpoint(c, frictional), frictional, "c.bin");
  REQUIRE(back.friction.contacts.size() == 2);
  CHECK(back.friction.contacts[0].ft == 0.25);
  CHECK(back.friction.contacts[0].slipping);
}

TEST_CASE("TheCheckpointFuzzerSeedsAreSoundCheckpointsOfItsScene") {
  // tests/fuzz/checkpoint/: checkpoint.bin as `lagrain run scene.toml` writes it, payload.bin its
  // payload; when the format changes, write them again that way, or the fuzzer starts from noise.
  const fs::path seeds = fs::path(LAGRAIN_SOURCE_DIR) / "tests" / "fuzz" / "checkpoint";
  const auto model = assembly::build_model(scene::load_scene(seeds / "scene.toml"));
  CHECK_NOTHROW(output::read_checkpoint(seeds / "checkpoint.bin", model));
  CHECK_NOTHROW(output::parse_checkpoint(output::frame_payload(testing::read(seeds / "payload.bin"), model), model, "seed"));
}

// The path state is the checkpoint: its serialisation reads back exactly, every damaged or
// inconsistent byte string is refused with a message instead of being read past its end, and a
// path resumed from it (here: with a branch switch pending) goes on exactly as it would have.
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.testing;

using namespace lagrain;

namespace {

continuation::PathState sample() {
  continuation::PathState c;
  c.step = 7, c.arc = 1.25, c.ds = 0.01, c.neg_ref = 1, c.lambda_sign = -1, c.refinements = 2;
  c.lambda = 0.0563, c.u = {0, 0, 0, 0.1, -0.2, 0.3, 0, 0, 0};
  c.tangent_lambda = -0.5, c.tangent = {0.1, 0.2, 0.3};
  c.mode = {1, 0, 0};
  c.active = {1, 0};
  c.prescribed_dofs = {0, 1, 2, 6, 7, 8};
  c.ubar = {0, 0, 0, 0, -1, 0};
  c.u0 = {0, 0, 0, 0, 0, 0};
  c.psi2 = 2, c.s0 = 3, c.steps = 6, c.iterations = 20, c.cutbacks = 1, c.pinned = 0;
  c.critical = {{3, 0.07, continuation::Event::limit, "passed", 0, 1}, {6, 0.056, continuation::Event::bifurcation, "switched", 1, 2}};
  c.broken = {{1, 5, 0.06, "stretch"}};
  c.known_lambda = 0.25, c.known = {0.3, 0.2, 0.1};
  return c;
}

}  // namespace

TEST_CASE("APathStateReadsBackExactly") {
  const auto c = sample();
  const auto r = continuation::deserialize(continuation::serialize(c));
  REQUIRE(r.step == c.step);
  REQUIRE(r.arc == c.arc);
  REQUIRE(r.lambda == c.lambda);
  REQUIRE(r.u == c.u);
  REQUIRE(r.tangent == c.tangent);
  REQUIRE(r.tangent_lambda == c.tangent_lambda);
  REQUIRE(r.active == c.active);
  REQUIRE(r.prescribed_dofs == c.prescribed_dofs);
  REQUIRE(r.critical.size() == 2);
  REQUIRE(r.critical[1].branch == "switched");
  REQUIRE(r.critical[1].after == 2);
  REQUIRE(r.broken.at(0).criterion == "stretch");
  REQUIRE(r.known == c.known);
  REQUIRE(r.known_lambda == c.known_lambda);
  REQUIRE(continuation::serialize(r) == continuation::serialize(c));
}

TEST_CASE("EveryTruncationOfAPathStateIsRefused") {
  const std::string bytes = continuation::serialize(sample());
  for (std::size_t n = 0; n < bytes.size(); ++n) {
    INFO("first " << n << " bytes");
    REQUIRE_THROWS_AS(continuation::deserialize(std::string_view(bytes).substr(0, n)), std::runtime_error);
  }
  REQUIRE_THROWS_WITH(continuation::deserialize(bytes + "x"), Catch::Contains("after its end"));
}

TEST_CASE("AHugeCountIsRefusedBeforeAnythingIsAllocated") {
  std::string bytes = continuation::serialize(sample());
  // The count of u follows version, step, arc, ds, neg_ref, lambda_sign, refinements, lambda.
  const std::size_t at = 4 + 4 + 8 + 8 + 4 + 4 + 4 + 8;
  const std::uint64_t huge = std::uint64_t(1) << 61;
  std::memcpy(bytes.data() + at, &huge, sizeof huge);
  REQUIRE_THROWS_WITH(continuation::deserialize(bytes), Catch::Contains("'u' claims"));
  const std::uint32_t future = 99;
  std::string other = continuation::serialize(sample());
  std::memcpy(other.data(), &future, sizeof future);
  REQUIRE_THROWS_WITH(continuation::deserialize(other), Catch::Contains("version 99"));
}

TEST_CASE("AnInconsistentPathStateIsRefused") {
  auto c = sample();
  c.tangent.push_back(1);  // one component more than there are free unknowns
  REQUIRE_THROWS_WITH(continuation::deserialize(continuation::serialize(c)), Catch::Contains("tangent"));
  c = sample();
  c.prescribed_dofs[0] = 40;
  REQUIRE_THROWS_WITH(continuation::deserialize(continuation::serialize(c)), Catch::Contains("out of range"));
  c = sample();
  c.broken[0].pair = 9;
  REQUIRE_THROWS_WITH(continuation::deserialize(continuation::serialize(c)), Catch::Contains("failed pair 9"));
}

TEST_CASE("APathResumedFromTheCheckpointOfAPendingSwitchWritesTheSameSteps") {
  auto sc = testing::arch(21, 0.5 / std::sin(0.025));
  scene::Load load;
  load.select.kind = scene::SelectKind::ids;
  load.select.ids = {10};
  load.fy = -1.0;
  sc.loads.push_back(load);
  const auto m = assembly::build_model(sc);
  scene::PathOptions o;
  o.step = 0.01;
  o.max_step = 1;
  o.lambda_end = 0.3;
  std::vector<continuation::Step> whole;
  std::vector<std::string> saved;
  continuation::trace(m, o, [&](const continuation::Step& s) { whole.push_back(s); return true; },
                      [&](const continuation::PathState& c) { saved.push_back(continuation::serialize(c)); });
  std::size_t at = 0;
  while (at < saved.size() && continuation::deserialize(saved[at]).known.empty()) ++at;
  REQUIRE(at < saved.size());  // the checkpoint before the switch's first step
  const auto state = continuation::deserialize(saved[at]);
  std::vector<continuation::Step> rest;
  const auto summary = continuation::trace(m, o, [&](const continuation::Step& s) { rest.push_back(s); return true; },
                                           {}, &state);
  REQUIRE(summary.ok());
  REQUIRE(!rest.empty());
  REQUIRE(rest.front().step == state.step);
  for (const auto& s : rest) {
    const auto& w = whole.at(s.step);
    REQUIRE(s.lambda == w.lambda);
    REQUIRE(s.u == w.u);
    REQUIRE(s.event == w.event);
  }
  REQUIRE(rest.back().step == whole.back().step);
  REQUIRE(summary.critical.size() == 4);
  REQUIRE(summary.critical[1].branch == "switched");
}

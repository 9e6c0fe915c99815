#include <catch2/catch.hpp>
TEST_CASE("SkeletonBuilds") { REQUIRE(1 + 1 == 2); }

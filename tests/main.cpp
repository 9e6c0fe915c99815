// Catch2's main, in a translation unit of its own so that test files compile fast.
#define CATCH_CONFIG_MAIN
#include <catch2/catch.hpp>

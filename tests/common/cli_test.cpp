// ArgParser: values, ranges, switches, and the one error path for typos and
// stray arguments that every fwvr program relies on.

#include <catch2/catch.hpp>

#include <vector>

#include "common/cli.h"
#include "common/error.h"

using namespace fwvr;
using Catch::Matchers::Contains;

namespace {

ArgParser parse(std::vector<const char*> argv, std::vector<std::string> switches = {"help"}) {
  argv.insert(argv.begin(), "prog");
  return ArgParser(static_cast<int>(argv.size()), argv.data(), std::move(switches));
}

}  // namespace

TEST_CASE("values, switches and ranges", "[cli]") {
  const ArgParser a = parse({"--size", "256", "--pad=0.5", "--help", "--name", "x"});
  CHECK(a.integer("size", 0, 2, 4096) == 256);
  CHECK(a.number("pad", 0.2, 0, 10) == 0.5);
  CHECK(a.has("help"));
  CHECK(a.text("name", "") == "x");
  CHECK(a.integer("levels", 3, 0, 16) == 3);  // absent: the fallback
  CHECK_NOTHROW(a.reject_unknown());
  CHECK_THROWS_WITH(a.integer("size", 0, 2, 128), Contains("--size must be in [2, 128]"));
  CHECK_THROWS_WITH(parse({"--size", "2x"}).integer("size", 0, 0, 9), Contains("expected an integer"));
  CHECK_THROWS_WITH(parse({"--size"}), Contains("--size needs a value"));
}

TEST_CASE("reject_unknown: options nobody asked for and stray arguments", "[cli]") {
  const ArgParser typo = parse({"--szie", "256"});
  CHECK_THROWS_WITH(typo.reject_unknown(), Contains("unknown option --szie"));
  const ArgParser stray = parse({"--size", "256", "phantom"});
  CHECK(stray.integer("size", 0, 2, 4096) == 256);
  CHECK_THROWS_WITH(stray.reject_unknown(), Contains("unexpected argument 'phantom'"));
  CHECK_NOTHROW(stray.reject_unknown(1));  // a program taking one positional
  const ArgParser three = parse({"a", "b", "c"});
  CHECK_THROWS_WITH(three.reject_unknown(2), Contains("unexpected argument 'c'"));
  CHECK_NOTHROW(three.reject_unknown(3));
}

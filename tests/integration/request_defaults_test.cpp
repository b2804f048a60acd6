// The defaults of a view request (protocol version 4): an empty wavelet is
// cdf97 for a version-4 client and haar for older ones, and levels_at_most
// turns a J too deep for the wavelet at M into the deepest one it allows
// instead of an error (cdf97 at M = 32: J <= 1, common/wavelet_filters.h).

#include <catch2/catch.hpp>

#include "client/stream_client.h"
#include "common/wavelet_filters.h"
#include "tests/support/stream_fixture.h"

using namespace fwvr;
using namespace std::chrono_literals;
using Server = fwvr::testing::TestServer;

namespace {

// Sends `request` as is (id 1) on a fresh connection speaking at most
// `version` and returns the header, or the error, that answers it.
v1::ServerMessage answer(Server& s, v1::ViewRequest request, uint32_t version) {
  StreamClientOptions o = s.client();
  o.max_version = version;
  StreamClient c(o);
  c.connect();
  c.open_dataset("phantom");
  request.set_request_id(1);
  v1::ClientMessage m;
  *m.mutable_view_request() = request;
  c.send(m);
  for (int i = 0; i < 200; ++i) {
    auto r = c.read_message(50ms);
    if (r && (r->has_view_header() || r->has_error())) return *r;
  }
  FAIL("no answer to the view request");
  return {};
}

v1::ViewRequest request(int size, int levels, Wavelet w, bool at_most, const std::string& coding = "") {
  ViewParams p = fwvr::testing::fit_view({1, 0.3, 0.2}, size, levels, wavelet_name(w), coding);
  p.levels_at_most = at_most;
  return make_view_request(p, 1);
}

}  // namespace

TEST_CASE("an empty wavelet is cdf97 from protocol version 4 on and haar before", "[stream][compat]") {
  Server s;
  v1::ViewRequest r = request(64, 1, Wavelet::kHaar, false);
  r.set_wavelet("");
  const v1::ServerMessage v4 = answer(s, r, kProtocolVersion);
  REQUIRE(v4.has_view_header());
  CHECK(v4.view_header().wavelet() == "cdf97");
  const v1::ServerMessage v3 = answer(s, r, 3);
  REQUIRE(v3.has_view_header());
  CHECK(v3.view_header().wavelet() == "haar");
  const v1::ServerMessage v2 = answer(s, r, 2);  // raw bands
  REQUIRE(v2.has_view_header());
  CHECK(v2.view_header().wavelet() == "haar");
}

TEST_CASE("levels_at_most gives the deepest J the wavelet allows at M, never an error", "[stream][compat]") {
  Server s;
  REQUIRE(max_levels(Wavelet::kCdf97, 32) == 1);
  SECTION("the server clamps") {
    for (const std::string coding : {"", "raw"}) {
      v1::ViewRequest r = request(32, 3, Wavelet::kCdf97, true, coding);
      r.set_levels(3);  // as a client that does not clamp sends it
      const v1::ServerMessage m = answer(s, r, kProtocolVersion);
      REQUIRE(m.has_view_header());
      CHECK(m.view_header().levels() == 1);
      CHECK(m.view_header().wavelet() == "cdf97");
    }
    // Haar allows J = 3 at M = 32: kept.
    const v1::ServerMessage haar = answer(s, request(32, 3, Wavelet::kHaar, true), kProtocolVersion);
    REQUIRE(haar.has_view_header());
    CHECK(haar.view_header().levels() == 3);
  }
  SECTION("without levels_at_most a J too deep is refused, as before") {
    v1::ViewRequest r = request(32, 3, Wavelet::kCdf97, false);
    const v1::ServerMessage m = answer(s, r, kProtocolVersion);
    REQUIRE(m.has_error());
    CHECK(m.error().code() == v1::ERROR_BAD_REQUEST);
    CHECK_FALSE(m.error().fatal());
  }
  SECTION("the client applies the same rule when it names M (for servers that ignore the field)") {
    CHECK(request(32, 3, Wavelet::kCdf97, true).levels() == 1);
    CHECK(request(256, 3, Wavelet::kCdf97, true).levels() == 3);
    CHECK(request(256, 5, Wavelet::kCdf97, true).levels() == static_cast<uint32_t>(max_levels(Wavelet::kCdf97, 256)));
    CHECK(request(32, 3, Wavelet::kCdf97, false).levels() == 3);
  }
  SECTION("a whole default-style view at M = 32 streams and completes") {
    StreamClient c(s.client());
    c.connect();
    c.open_dataset("phantom");
    ViewParams p = fwvr::testing::fit_view({1, 0.3, 0.2}, 32, 3, "cdf97");
    p.levels_at_most = true;
    const ViewSummary v = c.render(p);
    CHECK(v.header.levels() == 1);
    CHECK_FALSE(v.stages.empty());
    CHECK(v.final_image.width == 32);
  }
}

// StreamViewSource (client/viewer/stream_view_source.h), the viewer's link,
// against an in-process server on the 32^3 phantom: a refused view ends its
// ticket with a note and leaves the link usable, so the viewer's next request
// is served (issue: "after any refusal the viewer recovers on the next
// request").

#include <catch2/catch.hpp>

#include <chrono>
#include <thread>

#include "client/viewer/stream_view_source.h"
#include "tests/support/stream_fixture.h"

using fwvr::testing::TestServer;

namespace {

struct Outcome {
  bool final_stage = false;    // the ticket's final stage arrived
  std::string notes;           // every note seen, one per line
};

// Polls until `ticket` is no longer the source's open request (busy() false)
// and its final stage or a note arrived; 20 s at most.
Outcome wait_for(fwvr::StreamViewSource& source, uint64_t ticket) {
  Outcome out;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (std::chrono::steady_clock::now() < deadline) {
    const fwvr::SourceUpdate u = source.poll();
    for (const std::string& n : u.notes) out.notes += n + "\n";
    for (const fwvr::StageImage& s : u.stages)
      if (s.ticket == ticket && s.stats.final) out.final_stage = true;
    if (!source.busy() && (out.final_stage || !out.notes.empty())) return out;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  FAIL("ticket " << ticket << " neither finished nor was refused in 20 s; notes: " << out.notes);
  return out;
}

fwvr::ViewParams good_view() {
  fwvr::ViewParams p;
  p.direction = {1, 0.3, 0.2};
  p.size = 32;
  p.levels = 2;
  return p;
}

}  // namespace

TEST_CASE("viewer link: after a refused view the next request is served", "[viewer]") {
  TestServer server;
  fwvr::StreamSourceOptions o;
  o.port = server.server->port();
  fwvr::StreamViewSource source(o);

  fwvr::ViewParams too_big = good_view();
  too_big.size = 1 << 14;  // past the server's max_image_size (2048)
  fwvr::ViewParams bad_kernel = good_view();
  bad_kernel.kernel = "no-such-kernel";

  for (const fwvr::ViewParams& refused : {too_big, bad_kernel}) {
    const uint64_t t = source.request(refused);
    const Outcome r = wait_for(source, t);
    INFO(r.notes);
    CHECK_FALSE(r.final_stage);
    CHECK(r.notes.find("server refused the view") != std::string::npos);

    const uint64_t next = source.request(good_view());
    CHECK(next == t + 1);
    const Outcome g = wait_for(source, next);
    INFO(g.notes);
    CHECK(g.final_stage);
  }
}

// A view's tolerance over the wire (docs/protocol.md, ViewRequest.tolerance):
// the server serves it from the spectrum it holds when that spectrum's
// predicted error meets it, and refuses it (BAD_REQUEST, not fatal) naming
// what the dataset reaches otherwise; the dataset info and the view header
// carry the predicted error; a request without a tolerance is served as before.

#include <catch2/catch.hpp>

#include <regex>

#include "client/stream_client.h"
#include "common/log.h"
#include "common/wire.h"
#include "server/method_choice.h"
#include "server/phantom.h"
#include "server/stream_server.h"

using namespace fwvr;
using namespace std::chrono_literals;
using Catch::Matchers::Contains;

namespace {

std::shared_ptr<const DatasetRegistry> registry() {
  static const std::shared_ptr<const DatasetRegistry> r = [] {
    init_fft();
    auto reg = std::make_shared<DatasetRegistry>();
    SpectrumOptions o;
    o.threads = 1;
    MethodOptions m;
    m.tolerance = 1e-3;  // the rule picks the method for the phantom
    reg->add("phantom", voxelise_phantom({32, 32, 32}), o, m);
    return reg;
  }();
  return r;
}

ViewParams view(double tolerance, const std::string& kernel = "") {
  ViewParams p;
  p.direction = {1, 0.7, 0.4};
  p.levels = 1;
  p.fit = true;
  p.kernel = kernel;
  p.tolerance = tolerance;
  return p;
}

}  // namespace

TEST_CASE("a view's tolerance: served when the spectrum meets it, refused with what it reaches", "[stream][tolerance]") {
  StreamServerOptions so;
  so.port = 0;
  so.workers = 1;
  so.log_level = LogLevel::off;  // the refused views would log warnings
  StreamServer server(registry(), so);
  server.start();
  StreamClientOptions co;
  co.port = server.port();
  co.timeout = 10s;
  StreamClient client(co);
  client.connect();
  const v1::DatasetInfo info = client.open_dataset("phantom");
  const Dataset& d = *registry()->find("phantom");
  REQUIRE(info.predicted_error() > 0);
  CHECK(info.predicted_error() == d.method.predicted_error);
  CHECK(info.predicted_error() <= 1e-3);
  CHECK(info.tolerance() == 1e-3);
  CHECK(info.kernels(0) == kernel_name(d.method.kernel));

  // Met: served, the header names the predicted error.
  const ViewSummary ok = client.render(view(2 * info.predicted_error()));
  CHECK(ok.header.predicted_error() == info.predicted_error());
  CHECK_FALSE(ok.final_image.pixels.empty());
  // No tolerance: served as before, the header still carries the prediction.
  CHECK(client.render(view(0)).header.predicted_error() == info.predicted_error());

  // Not met: refused, not fatal, with the reachable error in the message.
  std::string msg;
  try {
    client.render(view(info.predicted_error() / 10));
  } catch (const ProtocolError& e) {
    msg = e.what();
    CHECK(e.code() == v1::ERROR_BAD_REQUEST);
  }
  INFO(msg);
  CHECK_THAT(msg, Contains("cannot be met on dataset phantom"));
  std::smatch m;
  REQUIRE(std::regex_search(msg, m, std::regex("reaches ([0-9.e+-]+)")));
  CHECK(std::stod(m[1]) == Approx(info.predicted_error()).epsilon(0.01));
  // Out of range: refused.
  CHECK_THROWS_AS(client.render(view(1.5)), ProtocolError);
  // The session survives the refusals.
  CHECK(client.render(view(0.5)).header.predicted_error() == info.predicted_error());
  server.stop(500);
}

// fwvr-server and fwvr-client with TLS as an operator runs them (issue #11):
// the TLS flags on the command line and in a --config file, the token rule
// (a token without TLS is refused at start, exit code 2, unless
// --allow-plaintext-token) and the client's --tls / --tls-ca / --tls-name.
// Certificates are made at test time (tests/support/test_certificates.h).

#include <catch2/catch.hpp>

#include <signal.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>

#include "tests/support/program_run.h"
#include "tests/support/test_certificates.h"

using fwvr::testing::run_program;

namespace {

std::string bin(const std::string& path) { return std::string(FWVR_BINARY_DIR) + "/" + path; }

const fwvr::testing::TestCertificates& certs() {
  static const auto c =
      fwvr::testing::make_test_certificates(fwvr::testing::temp_path("fwvr_server_tls_test", "certs"));
  return c;
}

bool contains(const std::string& text, const std::string& what) { return text.find(what) != std::string::npos; }

// fwvr-server ARGS in the background (tests/support/program_run.h), and the
// command line of a --list client of it.
struct Server : fwvr::testing::ServerProcess {
  using ServerProcess::ServerProcess;
  std::string client(const std::string& args) const {
    return bin("client/fwvr-client") + " --headless --list --timeout-ms 10000 --port " + std::to_string(port) + " " + args;
  }
};

}  // namespace

TEST_CASE("fwvr-server: --token without TLS exits 2 naming --allow-plaintext-token", "[cmd][tls]") {
  const auto r = run_program(bin("server/fwvr-server") + " --port 0 --phantom-size 8 --token s3cret");
  INFO(r.output);
  CHECK(r.status == 2);
  CHECK(contains(r.output, "--allow-plaintext-token"));
  CHECK_FALSE(contains(r.output, "voxelising"));  // refused before any work

  const auto bad = run_program(bin("server/fwvr-server") + " --port 0 --phantom-size 8 --tls-cert /nonexistent.pem --tls-key " +
                               certs().server_key);
  INFO(bad.output);
  CHECK(bad.status == 2);
  CHECK(contains(bad.output, "/nonexistent.pem"));
}

TEST_CASE("fwvr-server --tls-cert/--tls-key (flags or config file) and fwvr-client --tls-ca, --tls-name", "[cmd][tls]") {
  const std::string config = fwvr::testing::temp_path("fwvr_server_tls_test", "server.toml");
  std::ofstream(config) << "tls-cert = \"" << certs().server_cert << "\"\ntls-key = \"" << certs().server_key
                        << "\"\ntoken = \"s3cret\"\n";
  for (const std::string& args : {"--tls-cert " + certs().server_cert + " --tls-key " + certs().server_key +
                                     " --token s3cret",
                                 "--config " + config}) {
    INFO(args);
    Server s("--port 0 --phantom-size 16 --quiet " + args);
    const auto ok = run_program(s.client("--tls-ca " + certs().ca_cert + " --token s3cret"));
    INFO(ok.output);
    CHECK(ok.status == 0);
    CHECK(contains(ok.output, "phantom 16x16x16"));
    const auto named = run_program(s.client("--tls-ca " + certs().ca_cert + " --tls-name fwvr.test --token s3cret"));
    CHECK(named.status == 0);
    const auto wrong_name = run_program(s.client("--tls-ca " + certs().ca_cert + " --tls-name other.test --token s3cret"));
    INFO(wrong_name.output);
    CHECK(wrong_name.status == 2);
    CHECK(contains(wrong_name.output, "hostname mismatch"));
    const auto wrong_ca = run_program(s.client("--tls-ca " + certs().other_ca_cert + " --token s3cret"));
    CHECK(wrong_ca.status == 2);
    CHECK(contains(wrong_ca.output, "certificate verify failed"));
    const auto plain = run_program(s.client("--token s3cret"));
    INFO(plain.output);
    CHECK(plain.status == 2);
    CHECK(contains(plain.output, "this port speaks TLS"));
  }
}

TEST_CASE("fwvr-server --allow-plaintext-token serves a token in clear text", "[cmd][tls]") {
  Server s("--port 0 --phantom-size 16 --quiet --token s3cret --allow-plaintext-token");
  CHECK(run_program(s.client("--token s3cret")).status == 0);
  CHECK(run_program(s.client("--token wrong")).status == 2);
}

// The HEALTHCHECK of docker/Dockerfile as the container runs it (sh -c with
// the FWVR_* environment) against a TLS server with a token: it verifies
// the certificate's name (FWVR_TLS_NAME) against the CA in FWVR_TLS_CA.
TEST_CASE("the Docker health check speaks TLS when FWVR_TLS_CERT is set", "[cmd][tls]") {
  std::ifstream in(std::string(FWVR_SOURCE_DIR) + "/docker/Dockerfile");
  const std::string dockerfile((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string marker = "CMD [\"sh\", \"-c\", \"";
  const size_t at = dockerfile.find(marker);
  REQUIRE(at != std::string::npos);
  const size_t end = dockerfile.find("\"]", at);
  std::string script = dockerfile.substr(at + marker.size(), end - at - marker.size());
  for (size_t p; (p = script.find("\\\"")) != std::string::npos;) script.replace(p, 2, "\"");  // JSON \" -> "
  const std::string file = fwvr::testing::temp_path("fwvr_server_tls_test", "health.sh");
  std::ofstream(file) << script << "\n";

  Server s("--port 0 --phantom-size 16 --quiet --token s3cret --tls-cert " + certs().server_cert + " --tls-key " +
           certs().server_key);
  const auto check = [&](const std::string& env) {
    const std::string cmd = "PATH=" + bin("client") + ":$PATH FWVR_PORT=" + std::to_string(s.port) +
                            " FWVR_TOKEN=s3cret FWVR_TLS_CERT=" + certs().server_cert + " " + env + " sh " + file;
    return run_program(cmd);
  };
  const auto ok = check("FWVR_TLS_NAME=fwvr.test FWVR_TLS_CA=" + certs().ca_cert);
  INFO(ok.output);
  CHECK(ok.status == 0);
  const auto wrong_name = check("FWVR_TLS_NAME=other.test FWVR_TLS_CA=" + certs().ca_cert);
  CHECK(wrong_name.status != 0);
  CHECK(contains(wrong_name.output, "hostname mismatch"));
  const auto no_ca = check("FWVR_TLS_NAME=fwvr.test");  // the system store does not hold the test CA
  CHECK(no_ca.status != 0);
  CHECK(contains(no_ca.output, "certificate verify failed"));
}

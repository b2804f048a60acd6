#pragma once
// Certificates made at test time (nothing secret in git): a CA, a server
// certificate it signed for the names "fwvr.test", "localhost" and the
// address 127.0.0.1, and a second, unrelated CA, written by the `openssl`
// command (Debian's openssl package, scripts/install_deps.sh) into a folder
// of this process. Keys: ECDSA P-256 (default) or RSA 2048.

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "common/error.h"

namespace fwvr::testing {

struct TestCertificates {
  std::string ca_cert;        // PEM, the CA that signed server_cert
  std::string other_ca_cert;  // PEM, a CA that signed nothing here
  std::string server_cert;    // PEM, SAN DNS:fwvr.test, DNS:localhost, IP:127.0.0.1
  std::string server_key;     // PEM, unencrypted
};

// `dir` is created; throws fwvr::Error naming the command that failed.
inline TestCertificates make_test_certificates(const std::string& dir, bool rsa = false) {
  std::filesystem::create_directories(dir);
  const std::string key = rsa ? "-newkey rsa:2048" : "-newkey ec -pkeyopt ec_paramgen_curve:P-256";
  const auto run = [](const std::string& command) {
    const std::string full = command + " >/dev/null 2>&1";
    require(std::system(full.c_str()) == 0, "test certificates: failed: " + command);
  };
  const std::string d = "'" + dir + "'/";
  const std::string ca_ext = " -addext basicConstraints=critical,CA:TRUE -addext keyUsage=critical,keyCertSign,cRLSign";
  run("openssl req -x509 " + key + " -nodes -days 2 -subj /CN=fwvr-test-ca -keyout " + d + "ca.key -out " + d +
      "ca.pem" + ca_ext);
  run("openssl req -x509 " + key + " -nodes -days 2 -subj /CN=fwvr-other-ca -keyout " + d + "other_ca.key -out " + d +
      "other_ca.pem" + ca_ext);
  std::ofstream(dir + "/server.ext") << "subjectAltName=DNS:fwvr.test,DNS:localhost,IP:127.0.0.1\n"
                                        "basicConstraints=CA:FALSE\n"
                                        "keyUsage=critical,digitalSignature,keyEncipherment\n"
                                        "extendedKeyUsage=serverAuth\n";
  run("openssl req " + key + " -nodes -subj /CN=fwvr.test -keyout " + d + "server.key -out " + d + "server.csr");
  run("openssl x509 -req -days 2 -set_serial 2 -in " + d + "server.csr -CA " + d + "ca.pem -CAkey " + d +
      "ca.key -extfile " + d + "server.ext -out " + d + "server.pem");
  return {dir + "/ca.pem", dir + "/other_ca.pem", dir + "/server.pem", dir + "/server.key"};
}

}  // namespace fwvr::testing

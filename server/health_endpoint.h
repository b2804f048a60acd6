#pragma once
// HealthEndpoint: a plain-HTTP readiness port for load balancers and
// orchestrators (HAProxy `option httpchk` with `check port`, a Kubernetes
// httpGet probe), apart from the fwvr port so that a probe never takes a
// session slot or speaks the framed protocol. Any request (the first line
// and headers, up to 4 KiB, read within 2 s) gets
//   HTTP/1.0 200 OK, body "ready <datasets> <sessions>\n"
// and the connection is closed; a request that does not arrive in time or is
// larger is closed without a reply. The program opens it only once every
// dataset's spectrum is served (fwvr-server --health-port), so a replica
// still preprocessing is "down" to the balancer, and it closes with the
// server, so a stopping replica is taken out before its sessions end.

#include <boost/asio/io_context.hpp>

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

namespace fwvr {

class HealthEndpoint {
 public:
  // Listens on bind:port (port 0: ephemeral) on `io`, whose thread runs the
  // replies; `status` gives the body after "ready " (called on that thread).
  // Throws fwvr::Error when the address cannot be bound.
  HealthEndpoint(boost::asio::io_context& io, const std::string& bind, uint16_t port,
                 std::function<std::string()> status);
  ~HealthEndpoint();
  HealthEndpoint(const HealthEndpoint&) = delete;
  HealthEndpoint& operator=(const HealthEndpoint&) = delete;

  uint16_t port() const;
  // Stops accepting (from the io thread or before it runs).
  void close();

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

}  // namespace fwvr

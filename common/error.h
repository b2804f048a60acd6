#pragma once
// The one exception type of fwvr. Untrusted input (files, flags, network
// messages) that is wrong raises fwvr::Error with a message a user can act on
// ("CThead.nhdr: data file CThead.raw.gz is 1200 bytes, expected 14811136");
// the edge that received the input (a main(), a session) catches it once and
// turns it into an exit code or an error reply. A broken invariant of our own
// code is an assert, not an Error.

#include <stdexcept>
#include <string>

namespace fwvr {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Throws Error(message) when `condition` is false.
inline void require(bool condition, const std::string& message) {
  if (!condition) throw Error(message);
}

}  // namespace fwvr

#pragma once
// One exception type for every user-facing failure. Messages name the file, key, tensor or
// shape at fault, so the caller can print e.what() and stop.
#include <sstream>
#include <stdexcept>
#include <string>

namespace vkdba {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

// fail("tensor ", name, " has ", n, " bytes") builds the message from its pieces.
template <class... Args>
[[noreturn]] void fail(const Args&... args) {
  std::ostringstream os;
  (os << ... << args);
  throw Error(os.str());
}

#define VKDBA_CHECK(cond, ...)          \
  do {                                  \
    if (!(cond)) ::vkdba::fail(__VA_ARGS__); \
  } while (0)

}  // namespace vkdba

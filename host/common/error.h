#pragma once
// One exception type for every user-facing failure. Messages name the file, key, tensor or
// shape at fault, so the caller can print e.what() and stop.
#include <cstddef>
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

// The index of `value` among `names` (a list of const char*), or an error naming the option and
// its choices: choice("--ba", "of", {off, on, prior}) fails with "--ba takes off, on or prior,
// not 'of'".
template <class Names>
size_t choice(const std::string& option, const std::string& value, const Names& names) {
  size_t i = 0;
  for (const char* n : names) {
    if (value == n) return i;
    ++i;
  }
  std::string list;
  for (size_t k = 0; k < i; ++k) {
    if (k > 0) list += k + 1 == i ? " or " : ", ";
    list += names[k];
  }
  fail(option, " takes ", list, ", not '", value, "'");
}

#define VKDBA_CHECK(cond, ...)          \
  do {                                  \
    if (!(cond)) ::vkdba::fail(__VA_ARGS__); \
  } while (0)

}  // namespace vkdba

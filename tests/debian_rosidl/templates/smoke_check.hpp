// Shared by the generated smoke test sources (tests/debian_rosidl/gen_smoke.py).
// A failed check prints what was expected and the test goes on, so one run lists every
// mismatch; main() exits non-zero if any check failed.
#ifndef INTERFACES_SMOKE__SMOKE_CHECK_HPP_
#define INTERFACES_SMOKE__SMOKE_CHECK_HPP_

#include <cstdio>
#include <cstring>
#include <string>

namespace smoke
{

struct Tally
{
  unsigned long checks = 0;
  unsigned long failures = 0;
  unsigned long types = 0;
};

Tally & tally();

inline bool record(bool ok, const char * type, const char * what, int line)
{
  ++tally().checks;
  if (!ok) {
    ++tally().failures;
    std::fprintf(stderr, "FAIL %s: %s (smoke source line %d)\n", type, what, line);
  }
  return ok;
}

inline bool same(const char * a, const char * b)
{
  return a != nullptr && b != nullptr && std::strcmp(a, b) == 0;
}

}  // namespace smoke

// TYPE is a string literal naming the interface type under test in each generated function.
#define CHECK(expr) smoke::record(static_cast<bool>(expr), TYPE, #expr, __LINE__)

#endif  // INTERFACES_SMOKE__SMOKE_CHECK_HPP_

#pragma once
// Argument parsing shared by the profiling tools (profile_filter, profile_qp, clock_probe).
#include <cstdlib>

namespace rangeguard::bench {

/// A whole decimal integer in [lo, hi] into out; false otherwise (atoi would read "abc" as 0 and
/// "12x" as 12).
inline bool parse_int(const char* text, long lo, long hi, long& out) {
  char* end = nullptr;
  const long v = std::strtol(text, &end, 10);
  if (end == text || *end != '\0' || v < lo || v > hi) return false;
  out = v;
  return true;
}

}  // namespace rangeguard::bench

#pragma once
// Internal to src/robot: the list of names that the robot layer's error messages show.

#include <string>
#include <vector>

namespace rangeguard::robot::detail {

/// "['a', 'b']": names as an error message lists them (what exists, what is allowed).
inline std::string join_names(const std::vector<std::string>& names) {
  std::string s = "[";
  for (std::size_t i = 0; i < names.size(); ++i) s += (i ? ", '" : "'") + names[i] + "'";
  return s + "]";
}

}  // namespace rangeguard::robot::detail

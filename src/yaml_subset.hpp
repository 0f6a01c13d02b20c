#pragma once
// The YAML subset of configuration files such as MoveIt's joint_limits.yaml (private to the core):
// block mappings by indentation, `key: value` scalars (plain, 'single' or "double" quoted), `#`
// comments and a leading `---`. Anything else is refused with its line number, never guessed at.
#include <string>
#include <vector>

namespace rangeguard::detail {

struct YamlEntry;

struct YamlNode {
  enum class Kind { Null, Scalar, Map };
  Kind kind = Kind::Null;
  std::string scalar;  // Scalar: its text (quotes removed, escapes applied)
  bool quoted = false;  // Scalar: written in quotes (a string, never a number or a bool)
  int line = 0;         // where the node starts (the line of its key for a map or a null)
  std::vector<YamlEntry> entries;  // Map: in file order, keys unique
};

struct YamlEntry {
  std::string key;
  int line = 0;
  YamlNode value;
};

// Throws std::invalid_argument "<source>:<line>: <what is wrong>". An empty document is an empty map.
// Mappings nest at most 32 levels.
YamlNode parse_yaml_subset(const std::string& text, const std::string& source);

// "<source>:<line>: " (or "<source>: " for line 0).
std::string yaml_where(const std::string& source, int line);

}  // namespace rangeguard::detail

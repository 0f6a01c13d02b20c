// libFuzzer harness of the joint_limits.yaml reader (fuzz/README.md): arbitrary bytes as the file's text.
// The reader must return limits that validate for the joints asked for, or throw std::invalid_argument whose
// message starts with the source name; any other exception, a crash or a sanitizer report is a finding.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <vector>

#include "rangeguard/joint_command_limits.hpp"

namespace {
void check(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "fuzz_joint_limits_yaml: %s\n", what);
    std::abort();
  }
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  // First byte: options and which joint names are asked for; the rest: the text.
  const std::uint8_t flags = data[0];
  const std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  static const std::vector<std::string> all = {"a", "b", "panda_joint1", "j"};
  std::vector<std::string> names;
  for (int i = 0; i < 4; ++i)
    if (flags & (1u << i)) names.push_back(all[static_cast<std::size_t>(i)]);
  if (names.empty()) names.push_back("a");
  rangeguard::JointLimitsFileOptions options;
  options.allow_unlisted_joints = (flags & 0x10u) != 0;
  try {
    const rangeguard::JointCommandLimits l = rangeguard::parse_joint_limits_yaml(text, names, "fuzz.yaml", options);
    l.validate(static_cast<int>(names.size()));  // what the reader returns is valid
    for (const Eigen::VectorXd* v : {&l.velocity, &l.acceleration, &l.jerk})
      check(v->size() == 0 || v->size() == static_cast<Eigen::Index>(names.size()), "a limit of the wrong size");
  } catch (const std::invalid_argument& e) {
    check(std::string(e.what()).rfind("fuzz.yaml", 0) == 0, "an error message without the source name");
  }
  return 0;
}

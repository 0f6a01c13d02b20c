// JointCommandLimits::validate and the MoveIt joint_limits.yaml reader (rangeguard/joint_command_limits.hpp).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "rangeguard/joint_command_limits.hpp"

using rangeguard::JointCommandLimits;
using rangeguard::JointLimitsFileOptions;
using rangeguard::load_joint_limits_yaml;
using rangeguard::parse_joint_limits_yaml;

namespace {

const double kInf = std::numeric_limits<double>::infinity();
const std::vector<std::string> kTwo = {"a", "b"};

// The message of the std::invalid_argument parsing text throws ("" if none).
std::string error_of(const std::string& text, const std::vector<std::string>& names = kTwo,
                     JointLimitsFileOptions options = {}) {
  try {
    parse_joint_limits_yaml(text, names, "f.yaml", options);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

std::string validate_error(const JointCommandLimits& l, int n) {
  try {
    l.validate(n);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

const char* kTwoJoints = R"(# two joints
default_velocity_scaling_factor: 0.1
default_acceleration_scaling_factor: 0.1
joint_limits:
  a:
    has_velocity_limits: true
    max_velocity: 2.0   # rad/s
    has_acceleration_limits: true
    max_acceleration: 10
    has_jerk_limits: false
    max_jerk: 0
    has_position_limits: true
    min_position: -2.9
    max_position: 2.9
  "b":
    has_velocity_limits: True
    max_velocity: 3.5e0
    has_acceleration_limits: false
    max_acceleration: 0
)";

}  // namespace

TEST(JointCommandLimits, ValidateAcceptsEmptyPositiveAndInfinite) {
  JointCommandLimits l;
  EXPECT_NO_THROW(l.validate(3));
  EXPECT_TRUE(l.empty());
  l.velocity = Eigen::Vector3d(1.0, kInf, 2.0);
  l.jerk = Eigen::Vector3d(1e4, 1e4, 1e4);
  EXPECT_NO_THROW(l.validate(3));
  EXPECT_FALSE(l.empty());
}

TEST(JointCommandLimits, ValidateNamesFieldEntryAndWhatIsAllowed) {
  JointCommandLimits l;
  l.acceleration = Eigen::Vector2d(1.0, 2.0);
  std::string e = validate_error(l, 3);
  EXPECT_NE(e.find("acceleration has 2 entries, expected 3"), std::string::npos) << e;
  for (double bad : {0.0, -1.0, std::nan(""), -kInf}) {
    l.acceleration = Eigen::Vector3d(1.0, bad, 2.0);
    e = validate_error(l, 3);
    EXPECT_NE(e.find("acceleration[1]"), std::string::npos) << e;
    EXPECT_NE(e.find("allowed are numbers > 0, or +inf"), std::string::npos) << e;
  }
  EXPECT_NE(validate_error(JointCommandLimits{}, 0).find("n = 0"), std::string::npos);
}

TEST(JointLimitsYaml, ReadsTheMoveItLayout) {
  const JointCommandLimits l = parse_joint_limits_yaml(kTwoJoints, kTwo);
  ASSERT_EQ(l.velocity.size(), 2);
  EXPECT_EQ(l.velocity[0], 2.0);
  EXPECT_EQ(l.velocity[1], 3.5);
  ASSERT_EQ(l.acceleration.size(), 2);  // limited on a: +inf on b
  EXPECT_EQ(l.acceleration[0], 10.0);
  EXPECT_EQ(l.acceleration[1], kInf);
  EXPECT_EQ(l.jerk.size(), 0);  // no joint limits jerk: not checked
}

TEST(JointLimitsYaml, FollowsTheOrderOfTheNamesGiven) {
  const JointCommandLimits l = parse_joint_limits_yaml(kTwoJoints, {"b", "a"});
  EXPECT_EQ(l.velocity[0], 3.5);
  EXPECT_EQ(l.velocity[1], 2.0);
}

TEST(JointLimitsYaml, ScalarsCommentsQuotingAndInfinity) {
  const char* text =
      "---  # a document marker first\n"
      "joint_limits:   # comment after a key\n"
      "\n"
      "    'a':\n"
      "        has_velocity_limits: true\n"
      "        max_velocity: .inf\n"
      "        has_jerk_limits: TRUE\n"
      "        max_jerk: +1.5E3 # units rad/s^3\n"
      "    b :\n"
      "        has_velocity_limits: true\r\n"
      "        max_velocity: .5\n"
      "        has_jerk_limits: false\n";
  const JointCommandLimits l = parse_joint_limits_yaml(text, kTwo);
  EXPECT_EQ(l.velocity[0], kInf);
  EXPECT_EQ(l.velocity[1], 0.5);
  EXPECT_EQ(l.acceleration.size(), 0);
  EXPECT_EQ(l.jerk[0], 1500.0);
  EXPECT_EQ(l.jerk[1], kInf);
}

TEST(JointLimitsYaml, NamesAndLineNumbersInErrors) {
  struct Case {
    std::string text, expected;
  };
  const std::string head = "joint_limits:\n  a:\n    has_velocity_limits: true\n    max_velocity: 1\n  b:\n";
  const std::vector<Case> cases = {
      {head + "    has_velocity_limits: true\n    max_velocity: fast\n",
       "f.yaml:7: max_velocity of joint 'b' must be a number, got 'fast'"},
      {head + "    has_velocity_limits: true\n    max_velocity: \"2.0\"\n", "f.yaml:7: max_velocity of joint 'b' must be a number"},
      {head + "    has_velocity_limits: true\n    max_velocity: 0x10\n", "f.yaml:7: max_velocity of joint 'b' must be a number"},
      {head + "    has_velocity_limits: true\n    max_velocity: inf\n", "f.yaml:7:"},
      {head + "    has_velocity_limits: true\n    max_velocity: -1\n", "f.yaml:7: max_velocity of joint 'b' = -1: allowed are numbers > 0"},
      {head + "    has_velocity_limits: true\n    max_velocity: 0\n", "f.yaml:7: max_velocity of joint 'b' = 0"},
      {head + "    has_velocity_limits: true\n    max_velocity: .nan\n", "f.yaml:7: max_velocity of joint 'b' = nan"},
      {head + "    has_velocity_limits: true\n    max_velocity: -.inf\n", "f.yaml:7: max_velocity of joint 'b' = -inf"},
      {head + "    has_velocity_limits: true\n    max_velocity: 1e999\n", "f.yaml:7: max_velocity of joint 'b' must be a number"},
      {head + "    has_velocity_limits: yes\n    max_velocity: 1\n", "f.yaml:6: has_velocity_limits of joint 'b' must be true or false, got 'yes'"},
      {head + "    has_velocity_limits: true\n", "f.yaml:6: joint 'b' has has_velocity_limits: true but no max_velocity"},
      {head + "    max_velocity: 1\n", "f.yaml:6: joint 'b' has max_velocity but no has_velocity_limits"},
      {head + "    has_velocity_limits: true\n    max_velocty: 1\n", "f.yaml:7: unknown key 'max_velocty' for joint 'b'"},
      {head + "    has_velocity_limits: true\n    max_velocity: 1\n    has_velocity_limits: true\n",
       "f.yaml:8: duplicate key 'has_velocity_limits' (first on line 6)"},
      {head + "    has_deceleration_limits: true\n", "f.yaml:6: joint 'b': deceleration limits are not supported"},
      {head, "f.yaml:5: joint 'b' needs a mapping of limits"},
      {"joint_limits:\n  a:\n    has_velocity_limits: true\n    max_velocity: 1\n",
       "f.yaml:1: no limits for joint 'b' under joint_limits"},
      {head + "    has_velocity_limits: false\n  c:\n    has_velocity_limits: false\n  d:\n    has_jerk_limits: false\n",
       "f.yaml:7: joints 'c', 'd' in the file are not among the joints 'a', 'b'"},
      {"limits:\n  a: 1\n", "f.yaml:1: unknown top-level key 'limits'"},
      {"default_velocity_scaling_factor: 0.1\n", "f.yaml: no 'joint_limits:' mapping"},
      {"", "f.yaml: no 'joint_limits:' mapping"},
      {"joint_limits: 3\n", "f.yaml:1: joint_limits must be a mapping"},
      // the YAML subset
      {"joint_limits:\n\t a:\n", "f.yaml:2: a tab in the indentation"},
      {"joint_limits:\n  - a\n", "f.yaml:2: the key is a sequence"},
      {"joint_limits: {a: 1}\n", "f.yaml:1: the value is a flow collection"},
      {"joint_limits:\n  a: [1, 2]\n", "f.yaml:2: the value is a flow collection"},
      {"joint_limits: &x\n", "f.yaml:1: the value is an anchor or alias"},
      {"joint_limits: !!map\n", "f.yaml:1: the value is a tag"},
      {"joint_limits: |\n  a\n", "f.yaml:1: the value is a block scalar"},
      {"joint_limits:\n  a:\n    has_velocity_limits: true\n      max_velocity: 1\n",
       "f.yaml:4: unexpected indentation: the key above already has a value"},
      {"joint_limits:\n    a:\n      has_velocity_limits: true\n  b:\n", "f.yaml:4: the indentation matches no enclosing mapping"},
      {"joint_limits:\n  a:\n    has_velocity_limits: true\n    max_velocity\n", "f.yaml:4: expected 'key: value' or 'key:'"},
      {"joint_limits:\n  a: b: c\n", "f.yaml:2: a second ': ' on the line"},
      {"joint_limits:\n  \"a:\n", "f.yaml:2: unterminated double-quoted string"},
      {"joint_limits:\n  \"a\\q\": 1\n", "f.yaml:2: unsupported escape '\\q'"},
      {"joint_limits:\n  a: 'x' y\n", "f.yaml:2: unexpected text after the quoted value"},
      {"joint_limits:\n---\n", "f.yaml:2: '---'"},
      {"joint_limits:\n...\n", "f.yaml:2: '...'"},
      {"  joint_limits:\nx: 1\n", "f.yaml:2: this line is indented less than the first key"},
      {"joint_limits:\njoint_limits:\n", "f.yaml:2: duplicate key 'joint_limits' (first on line 1)"},
  };
  for (const Case& c : cases) {
    const std::string e = error_of(c.text);
    EXPECT_EQ(e.rfind(c.expected, 0), 0u) << "text:\n" << c.text << "\nerror: " << e << "\nexpected: " << c.expected;
  }
}

TEST(JointLimitsYaml, DeepNestingAndLongFilesAreRefusedOrReadQuickly) {
  std::string deep;
  for (int i = 0; i < 40; ++i) deep += std::string(static_cast<std::size_t>(i), ' ') + "k" + std::to_string(i) + ":\n";
  EXPECT_EQ(error_of(deep).rfind("f.yaml:33: mappings nested deeper than 32 levels", 0), 0u) << error_of(deep);
  // 20000 joints, the last one duplicated: found at once (no quadratic search).
  std::string many = "joint_limits:\n";
  for (int i = 0; i < 20000; ++i) many += "  j" + std::to_string(i) + ":\n    has_velocity_limits: false\n";
  many += "  j7:\n";
  EXPECT_EQ(error_of(many).rfind("f.yaml:40002: duplicate key 'j7' (first on line 16)", 0), 0u) << error_of(many);
}

TEST(JointLimitsYaml, UnlistedJointsCanBeSkippedButAreStillChecked) {
  const std::string text = std::string(kTwoJoints) + "  finger:\n    has_velocity_limits: true\n    max_velocity: 0.2\n";
  EXPECT_NE(error_of(text).find("joint 'finger' in the file is not among the joints"), std::string::npos);
  JointLimitsFileOptions skip;
  skip.allow_unlisted_joints = true;
  const JointCommandLimits l = parse_joint_limits_yaml(text, kTwo, "f.yaml", skip);
  EXPECT_EQ(l.velocity.size(), 2);
  const std::string bad = std::string(kTwoJoints) + "  finger:\n    has_velocity_limits: maybe\n";
  EXPECT_EQ(error_of(bad, kTwo, skip).rfind("f.yaml:21: has_velocity_limits of joint 'finger'", 0), 0u)
      << error_of(bad, kTwo, skip);
}

TEST(JointLimitsYaml, JointNamesMustBeGivenOnceEach) {
  EXPECT_NE(error_of(kTwoJoints, {}).find("no joint names given"), std::string::npos);
  EXPECT_NE(error_of(kTwoJoints, {"a", "a"}).find("joint name 'a' is given twice"), std::string::npos);
}

TEST(JointLimitsYaml, LoadsThePandaFile) {
  const char* env = std::getenv("RANGEGUARD_PANDA_JOINT_LIMITS");
  const std::string path = env && *env ? env : RANGEGUARD_PANDA_JOINT_LIMITS_DEFAULT;
  std::vector<std::string> names;
  for (int i = 1; i <= 7; ++i) names.push_back("panda_joint" + std::to_string(i));
  const JointCommandLimits l = load_joint_limits_yaml(path, names);
  Eigen::VectorXd v(7), a(7), j(7);
  v << 2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61;
  a << 15, 7.5, 10, 12.5, 15, 20, 20;
  j << 7500, 3750, 5000, 6250, 7500, 10000, 10000;
  EXPECT_EQ(l.velocity, v);
  EXPECT_EQ(l.acceleration, a);
  EXPECT_EQ(l.jerk, j);
  try {
    load_joint_limits_yaml(path + ".missing", names);
    FAIL() << "no error for a missing file";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("cannot open the joint limits file"), std::string::npos);
  }
}

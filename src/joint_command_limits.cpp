#include "rangeguard/joint_command_limits.hpp"

#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "yaml_subset.hpp"

namespace rangeguard {

namespace {

std::string number_text(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

void validate_vector(const Eigen::VectorXd& v, const char* field, int n) {
  if (v.size() == 0) return;
  if (v.size() != n)
    throw std::invalid_argument(std::string("JointCommandLimits.") + field + " has " + std::to_string(v.size()) +
                                " entries, expected " + std::to_string(n) + " (one per joint) or 0 (no " + field +
                                " limit)");
  for (int i = 0; i < n; ++i) {
    const double x = v[i];
    if (!(x > 0.0))  // NaN, 0, negative, -inf
      throw std::invalid_argument(std::string("JointCommandLimits.") + field + "[" + std::to_string(i) + "] = " +
                                  number_text(x) + ": allowed are numbers > 0, or +inf for no limit on that joint");
  }
}

}  // namespace

void JointCommandLimits::validate(int n) const {
  if (n < 1) throw std::invalid_argument("JointCommandLimits.validate: n = " + std::to_string(n) + " joints, expected >= 1");
  validate_vector(velocity, "velocity", n);
  validate_vector(acceleration, "acceleration", n);
  validate_vector(jerk, "jerk", n);
}

// ---------------------------------------------------------------- MoveIt joint_limits.yaml

namespace {

using detail::YamlEntry;
using detail::YamlNode;

constexpr const char* kKinds[3] = {"velocity", "acceleration", "jerk"};

// MoveIt's (and ros_control's) other per-joint keys: read by MoveIt, not by the command checker.
const std::set<std::string>& ignored_joint_keys() {
  static const std::set<std::string> keys = {
      "has_position_limits", "min_position",     "max_position",     "has_effort_limits", "max_effort",
      "angle_wraparound",    "has_soft_limits",  "k_position",       "k_velocity",        "soft_lower_limit",
      "soft_upper_limit"};
  return keys;
}

// Top-level keys of MoveIt's joint_limits.yaml beside joint_limits: accepted and ignored.
const std::vector<std::string>& ignored_top_keys() {
  static const std::vector<std::string> keys = {"default_velocity_scaling_factor",
                                                "default_acceleration_scaling_factor",
                                                "default_jerk_scaling_factor", "cartesian_limits"};
  return keys;
}

std::string quoted_list(const std::vector<std::string>& v) {
  std::string s;
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", '" : "'") + v[i] + "'";
  return s;
}

class Reader {
 public:
  explicit Reader(const std::string& source) : source_(source) {}

  [[noreturn]] void fail(int line, const std::string& what) const {
    throw std::invalid_argument(detail::yaml_where(source_, line) + what);
  }

  bool boolean(const YamlEntry& e, const std::string& joint) const {
    const YamlNode& v = e.value;
    const std::string& t = v.scalar;
    if (v.kind == YamlNode::Kind::Scalar && !v.quoted) {
      if (t == "true" || t == "True" || t == "TRUE") return true;
      if (t == "false" || t == "False" || t == "FALSE") return false;
    }
    fail(e.line, e.key + " of joint '" + joint + "' must be true or false, got " + shown(v));
  }

  double number(const YamlEntry& e, const std::string& joint) const {
    const YamlNode& v = e.value;
    if (v.kind == YamlNode::Kind::Scalar && !v.quoted) {
      double x = 0.0;
      if (parse_number(v.scalar, x)) return x;
    }
    fail(e.line, e.key + " of joint '" + joint + "' must be a number, got " + shown(v) +
                     (v.quoted ? " (a quoted string; write the number without quotes)" : ""));
  }

 private:
  static std::string shown(const YamlNode& v) {
    if (v.kind == YamlNode::Kind::Map) return "a mapping";
    if (v.kind == YamlNode::Kind::Null) return "no value";
    return v.quoted ? "\"" + v.scalar + "\"" : "'" + v.scalar + "'";
  }

  // YAML 1.2 core-schema floats and decimal integers: [-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?
  // and [-+]?.inf (any case of .inf/.Inf/.INF), .nan.
  static bool parse_number(const std::string& t, double& x) {
    std::size_t i = 0;
    const bool neg = !t.empty() && t[0] == '-';
    if (!t.empty() && (t[0] == '+' || t[0] == '-')) i = 1;
    const std::string body = t.substr(i);
    if (body == ".inf" || body == ".Inf" || body == ".INF") {
      x = neg ? -std::numeric_limits<double>::infinity() : std::numeric_limits<double>::infinity();
      return true;
    }
    if (i == 0 && (t == ".nan" || t == ".NaN" || t == ".NAN")) {
      x = std::numeric_limits<double>::quiet_NaN();
      return true;
    }
    auto digits = [&](std::size_t& k) {
      const std::size_t s = k;
      while (k < t.size() && t[k] >= '0' && t[k] <= '9') ++k;
      return k > s;
    };
    std::size_t k = i;
    bool mantissa = digits(k);
    if (k < t.size() && t[k] == '.') {
      ++k;
      mantissa = digits(k) || mantissa;
    }
    if (!mantissa) return false;
    if (k < t.size() && (t[k] == 'e' || t[k] == 'E')) {
      ++k;
      if (k < t.size() && (t[k] == '+' || t[k] == '-')) ++k;
      if (!digits(k)) return false;
    }
    if (k != t.size()) return false;
    std::istringstream s(t);
    s.imbue(std::locale::classic());
    s >> x;
    return !s.fail();  // overflow (1e999) fails: not a limit anyone means
  }

  const std::string& source_;
};

struct JointEntry {
  int line = 0;
  double limit[3];
  bool limited[3] = {false, false, false};
};

JointEntry read_joint(const Reader& r, const YamlEntry& joint) {
  const std::string& name = joint.key;
  if (joint.value.kind != YamlNode::Kind::Map)
    r.fail(joint.line, "joint '" + name + "' needs a mapping of limits (has_velocity_limits: true, max_velocity: ..., "
                       "...), got " + (joint.value.kind == YamlNode::Kind::Null ? "nothing" : "a scalar"));
  JointEntry out;
  out.line = joint.line;
  const YamlEntry* has[3] = {nullptr, nullptr, nullptr};
  const YamlEntry* max[3] = {nullptr, nullptr, nullptr};
  for (const YamlEntry& e : joint.value.entries) {
    bool known = false;
    for (int k = 0; k < 3; ++k) {
      if (e.key == std::string("has_") + kKinds[k] + "_limits") {
        has[k] = &e;
        known = true;
      } else if (e.key == std::string("max_") + kKinds[k]) {
        max[k] = &e;
        known = true;
      }
    }
    if (e.key == "has_deceleration_limits") {
      if (r.boolean(e, name))
        r.fail(e.line, "joint '" + name + "': deceleration limits are not supported (the acceleration limit applies "
                       "to both signs); set has_deceleration_limits: false or remove it");
      known = true;
    }
    if (e.key == "max_deceleration") known = true;  // only with has_deceleration_limits: false (checked above)
    if (known || ignored_joint_keys().count(e.key)) continue;
    r.fail(e.line, "unknown key '" + e.key + "' for joint '" + name + "'; allowed: has_velocity_limits, max_velocity, "
                   "has_acceleration_limits, max_acceleration, has_jerk_limits, max_jerk, and MoveIt's position, "
                   "effort and soft-limit keys (not used here)");
  }
  for (int k = 0; k < 3; ++k) {
    const std::string has_key = std::string("has_") + kKinds[k] + "_limits";
    const std::string max_key = std::string("max_") + kKinds[k];
    out.limit[k] = std::numeric_limits<double>::infinity();
    if (has[k] == nullptr) {
      if (max[k] != nullptr)
        r.fail(max[k]->line, "joint '" + name + "' has " + max_key + " but no " + has_key +
                                 ": add '" + has_key + ": true' to use it (or false to say there is no limit)");
      continue;
    }
    if (!r.boolean(*has[k], name)) continue;  // no limit of this kind: max_<kind> is not used
    if (max[k] == nullptr)
      r.fail(has[k]->line, "joint '" + name + "' has " + has_key + ": true but no " + max_key);
    const double v = r.number(*max[k], name);
    if (!(v > 0.0))
      r.fail(max[k]->line, max_key + " of joint '" + name + "' = " + number_text(v) +
                               ": allowed are numbers > 0, or .inf for no limit");
    out.limit[k] = v;
    out.limited[k] = true;
  }
  return out;
}

}  // namespace

JointCommandLimits parse_joint_limits_yaml(const std::string& text, const std::vector<std::string>& joint_names,
                                           const std::string& source, const JointLimitsFileOptions& options) {
  Reader r(source);
  if (joint_names.empty()) throw std::invalid_argument(source + ": no joint names given (the joints the limits are for)");
  {
    std::set<std::string> seen;
    for (const std::string& n : joint_names)
      if (!seen.insert(n).second) throw std::invalid_argument(source + ": joint name '" + n + "' is given twice");
  }
  const YamlNode root = detail::parse_yaml_subset(text, source);
  const YamlEntry* limits = nullptr;
  for (const YamlEntry& e : root.entries) {
    if (e.key == "joint_limits") {
      limits = &e;
      continue;
    }
    bool ignored = false;
    for (const std::string& k : ignored_top_keys()) ignored = ignored || e.key == k;
    if (!ignored) {
      r.fail(e.line, "unknown top-level key '" + e.key + "'; a joint_limits.yaml has joint_limits: (and MoveIt's " +
                         quoted_list(ignored_top_keys()) + ", which are not used here)");
    }
  }
  if (limits == nullptr) r.fail(0, "no 'joint_limits:' mapping (MoveIt's joint_limits.yaml layout, docs/command_limits.md)");
  if (limits->value.kind != YamlNode::Kind::Map)
    r.fail(limits->line, "joint_limits must be a mapping of joint names to their limits");

  std::map<std::string, JointEntry> found;
  std::vector<std::string> unlisted;
  const std::set<std::string> wanted(joint_names.begin(), joint_names.end());
  for (const YamlEntry& j : limits->value.entries) {
    JointEntry entry = read_joint(r, j);  // every joint's entries are checked, listed or not
    if (wanted.count(j.key))
      found.emplace(j.key, entry);
    else
      unlisted.push_back(j.key);
  }
  if (!unlisted.empty() && !options.allow_unlisted_joints) {
    const YamlEntry* first = nullptr;
    for (const YamlEntry& j : limits->value.entries)
      if (j.key == unlisted.front()) first = &j;
    r.fail(first->line, "joint" + std::string(unlisted.size() > 1 ? "s " : " ") + quoted_list(unlisted) +
                            " in the file " + (unlisted.size() > 1 ? "are" : "is") + " not among the joints " +
                            quoted_list(joint_names) + " (allow_unlisted_joints skips them)");
  }
  std::vector<std::string> missing;
  for (const std::string& n : joint_names)
    if (!found.count(n)) missing.push_back(n);
  if (!missing.empty())
    r.fail(limits->line, "no limits for joint" + std::string(missing.size() > 1 ? "s " : " ") + quoted_list(missing) +
                             " under joint_limits");

  const int n = static_cast<int>(joint_names.size());
  JointCommandLimits out;
  Eigen::VectorXd* fields[3] = {&out.velocity, &out.acceleration, &out.jerk};
  for (int k = 0; k < 3; ++k) {
    bool any = false;
    for (const std::string& name : joint_names) any = any || found.at(name).limited[k];
    if (!any) continue;  // no joint limits this kind: not checked
    fields[k]->resize(n);
    for (int i = 0; i < n; ++i) (*fields[k])[i] = found.at(joint_names[i]).limit[k];
  }
  out.validate(n);
  return out;
}

JointCommandLimits load_joint_limits_yaml(const std::string& path, const std::vector<std::string>& joint_names,
                                          const JointLimitsFileOptions& options) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(path + ": cannot open the joint limits file");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw std::invalid_argument(path + ": cannot read the joint limits file");
  return parse_joint_limits_yaml(text.str(), joint_names, path, options);
}

}  // namespace rangeguard

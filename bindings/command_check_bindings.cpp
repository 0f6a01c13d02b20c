// nanobind bindings of the joint command limits and the command checker (rangeguard/joint_command_limits.hpp,
// rangeguard/command_check.hpp) in rangeguard._core. C++ names; numpy in and out; std::invalid_argument is
// ValueError. Results are read-only; what their properties return are copies.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "rangeguard/command_check.hpp"
#include "rangeguard/joint_command_limits.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using Eigen::MatrixXd;
using Eigen::VectorXd;
namespace rg = rangeguard;

namespace {

// A dict {kind name: value} over the three kinds, in kAllCommandLimitKinds order.
template <class T>
nb::dict per_kind(const std::array<T, 3>& values) {
  nb::dict d;
  for (rg::CommandLimitKind k : rg::kAllCommandLimitKinds) d[rg::to_string(k)] = values[static_cast<int>(k)];
  return d;
}

std::string vector_text(const VectorXd& v) {
  if (v.size() == 0) return "None";
  std::ostringstream s;
  s << "[";
  for (Eigen::Index i = 0; i < v.size(); ++i) s << (i ? ", " : "") << v[i];
  s << "]";
  return s.str();
}

VectorXd or_empty(const std::optional<VectorXd>& v) { return v ? *v : VectorXd(); }

// The getter of a limit vector: a copy, None when empty (no limit of that kind).
auto limit_getter(VectorXd rg::JointCommandLimits::*member) {
  return [member](const rg::JointCommandLimits& l) -> std::optional<VectorXd> {
    if ((l.*member).size() == 0) return std::nullopt;
    return VectorXd(l.*member);
  };
}
auto limit_setter(VectorXd rg::JointCommandLimits::*member) {
  return [member](rg::JointCommandLimits& l, const std::optional<VectorXd>& v) { l.*member = or_empty(v); };
}

}  // namespace

void bind_command_check(nb::module_& m) {
  nb::class_<rg::JointCommandLimits>(
      m, "JointCommandLimits",
      "Per-joint limits of a joint-velocity command stream (docs/command_limits.md): velocity (rad/s),\n"
      "acceleration (rad/s^2), jerk (rad/s^3), each (n,) with entries > 0 or +inf (that joint unlimited), or None\n"
      "for no limit of that kind. Plain data: validate(n) checks it, check_commands() validates it too.")
      .def(
          "__init__",
          [](rg::JointCommandLimits* l, std::optional<VectorXd> velocity, std::optional<VectorXd> acceleration,
             std::optional<VectorXd> jerk) {
            new (l) rg::JointCommandLimits{or_empty(velocity), or_empty(acceleration), or_empty(jerk)};
          },
          "velocity"_a = nb::none(), "acceleration"_a = nb::none(), "jerk"_a = nb::none())
      .def_prop_rw("velocity", limit_getter(&rg::JointCommandLimits::velocity),
                   limit_setter(&rg::JointCommandLimits::velocity), nb::rv_policy::move,
                   "``|qdot_i| <= velocity_i`` (n,), rad/s; None = not checked")
      .def_prop_rw("acceleration", limit_getter(&rg::JointCommandLimits::acceleration),
                   limit_setter(&rg::JointCommandLimits::acceleration), nb::rv_policy::move,
                   "``|qddot_i| <= acceleration_i`` (n,), rad/s^2; None = not checked")
      .def_prop_rw("jerk", limit_getter(&rg::JointCommandLimits::jerk), limit_setter(&rg::JointCommandLimits::jerk),
                   nb::rv_policy::move, "``|d3q_i/dt3| <= jerk_i`` (n,), rad/s^3; None = not checked")
      .def("validate", &rg::JointCommandLimits::validate, "n"_a,
           "ValueError naming the field and entry unless every limit given has n entries, each > 0 or +inf")
      .def("empty", &rg::JointCommandLimits::empty, "True when no kind is limited")
      .def("__repr__", [](const rg::JointCommandLimits& l) {
        return "JointCommandLimits(velocity=" + vector_text(l.velocity) + ", acceleration=" +
               vector_text(l.acceleration) + ", jerk=" + vector_text(l.jerk) + ")";
      });

  m.def(
      "parse_joint_limits_yaml",
      [](const std::string& text, const std::vector<std::string>& joint_names, const std::string& source,
         bool allow_unlisted_joints) {
        rg::JointLimitsFileOptions o;
        o.allow_unlisted_joints = allow_unlisted_joints;
        return rg::parse_joint_limits_yaml(text, joint_names, source, o);
      },
      "text"_a, "joint_names"_a, "source"_a = "<string>", "allow_unlisted_joints"_a = false,
      "JointCommandLimits from YAML text in MoveIt's joint_limits.yaml layout, in the order of joint_names\n"
      "(docs/command_limits.md). ValueError '<source>:<line>: ...' for anything it does not read: a joint\n"
      "missing or not in joint_names (unless allow_unlisted_joints), a value that is not a number, YAML\n"
      "outside the subset read.");
  m.def(
      "load_joint_limits_yaml",
      [](const std::string& path, const std::vector<std::string>& joint_names, bool allow_unlisted_joints) {
        rg::JointLimitsFileOptions o;
        o.allow_unlisted_joints = allow_unlisted_joints;
        return rg::load_joint_limits_yaml(path, joint_names, o);
      },
      "path"_a, "joint_names"_a, "allow_unlisted_joints"_a = false,
      "parse_joint_limits_yaml() of a file (ValueError also when it cannot be read)");

  nb::enum_<rg::CommandLimitKind>(m, "CommandLimitKind", "What a command violation is about", nb::is_arithmetic())
      .value("Velocity", rg::CommandLimitKind::Velocity, "qdot_k")
      .value("Acceleration", rg::CommandLimitKind::Acceleration, "(qdot_k - qdot_{k-1}) / dt")
      .value("Jerk", rg::CommandLimitKind::Jerk, "(a_k - a_{k-1}) / dt");
  m.def("all_command_limit_kinds",
        [] { return std::vector<rg::CommandLimitKind>(rg::kAllCommandLimitKinds.begin(), rg::kAllCommandLimitKinds.end()); },
        "Every CommandLimitKind in C++ declaration order (for consistency checks).");
  m.def("command_limit_kind", &rg::command_limit_kind_from_string, "name"_a,
        "CommandLimitKind from 'velocity', 'acceleration' or 'jerk'.");
  m.def("command_limit_kind_name", [](rg::CommandLimitKind k) { return std::string(rg::to_string(k)); }, "kind"_a);
  m.attr("COMMAND_CHECK_TOLERANCE") = rg::kCommandCheckTolerance;

  nb::class_<rg::CommandCheckSettings>(m, "CommandCheckSettings",
                                       "Options of check_commands (plain data, validated when used).")
      .def(
          "__init__",
          [](rg::CommandCheckSettings* s, double relative_tolerance, std::int64_t max_listed) {
            new (s) rg::CommandCheckSettings{relative_tolerance, max_listed};
          },
          "relative_tolerance"_a = rg::kCommandCheckTolerance, "max_listed"_a = -1)
      .def_rw("relative_tolerance", &rg::CommandCheckSettings::relative_tolerance,
              "eps >= 0: a value exceeds its limit L when ``|value| > L (1 + eps)``; default 1e-9")
      .def_rw("max_listed", &rg::CommandCheckSettings::max_listed,
              "at most this many violations listed (-1 = all); the counts cover every sample")
      .def("validate", &rg::CommandCheckSettings::validate)
      .def("__repr__", [](const rg::CommandCheckSettings& s) {
        std::ostringstream o;
        o << "CommandCheckSettings(relative_tolerance=" << s.relative_tolerance << ", max_listed=" << s.max_listed
          << ")";
        return o.str();
      });

  nb::class_<rg::CommandViolation>(m, "CommandViolation", "One sample and joint over one limit (read-only)")
      .def_prop_ro("sample", [](const rg::CommandViolation& v) { return v.sample; }, "k, 0-based row of the stream")
      .def_prop_ro("joint", [](const rg::CommandViolation& v) { return v.joint; }, "i, 0-based column")
      .def_prop_ro("kind", [](const rg::CommandViolation& v) { return v.kind; })
      .def_prop_ro("value", [](const rg::CommandViolation& v) { return v.value; },
                   "the signed velocity (rad/s), acceleration (rad/s^2) or jerk (rad/s^3)")
      .def_prop_ro("limit", [](const rg::CommandViolation& v) { return v.limit; }, "its limit (> 0)")
      .def("__repr__", [](const rg::CommandViolation& v) {
        std::ostringstream o;
        o.precision(10);
        o << "CommandViolation(sample=" << v.sample << ", joint=" << v.joint << ", kind='" << rg::to_string(v.kind)
          << "', value=" << v.value << ", limit=" << v.limit << ")";
        return o.str();
      });

  nb::class_<rg::CommandCheckResult>(
      m, "CommandCheckResult",
      "What check_commands found (read-only). Per-kind values are dicts keyed 'velocity', 'acceleration', 'jerk'.")
      .def_prop_ro("samples", [](const rg::CommandCheckResult& r) { return r.samples; }, "T")
      .def_prop_ro("joints", [](const rg::CommandCheckResult& r) { return r.joints; }, "n")
      .def_prop_ro("violations", [](const rg::CommandCheckResult& r) { return r.violations; },
                   "list of CommandViolation in sample, joint, kind order (at most settings.max_listed)")
      .def_prop_ro("counts", [](const rg::CommandCheckResult& r) { return per_kind(r.counts); },
                   "violations per kind, every sample counted")
      .def_prop_ro("max_ratio", [](const rg::CommandCheckResult& r) { return per_kind(r.max_ratio); },
                   "``max |value| / limit`` per kind (0 when not checked)")
      .def_prop_ro("max_ratio_sample", [](const rg::CommandCheckResult& r) { return per_kind(r.max_ratio_sample); },
                   "sample of max_ratio per kind (-1 when 0)")
      .def_prop_ro("max_ratio_joint", [](const rg::CommandCheckResult& r) { return per_kind(r.max_ratio_joint); },
                   "joint of max_ratio per kind (-1 when 0)")
      .def_prop_ro("checked", [](const rg::CommandCheckResult& r) { return per_kind(r.checked); },
                   "whether the kind had limits")
      .def_prop_ro("ok", &rg::CommandCheckResult::ok, "no violation of any kind")
      .def_prop_ro("total", &rg::CommandCheckResult::total, "violations of every kind")
      .def_prop_ro("truncated", &rg::CommandCheckResult::truncated, "violations were left out of the list")
      .def("count", &rg::CommandCheckResult::count, "kind"_a)
      .def("__repr__", [](const rg::CommandCheckResult& r) {
        std::ostringstream o;
        o << "CommandCheckResult(samples=" << r.samples << ", joints=" << r.joints << ", ok=" << (r.ok() ? "True" : "False");
        for (rg::CommandLimitKind k : rg::kAllCommandLimitKinds)
          o << ", " << rg::to_string(k) << "=" << r.count(k);
        o << ")";
        return o.str();
      });

  m.def(
      "check_commands",
      [](const Eigen::Ref<const MatrixXd>& qdot, double dt, const rg::JointCommandLimits& limits,
         const std::optional<VectorXd>& initial_velocity, const std::optional<rg::CommandCheckSettings>& settings) {
        // The GIL stays held: the limits and the array are Python objects another thread could change.
        return rg::check_commands(qdot, dt, limits, or_empty(initial_velocity),
                                  settings.value_or(rg::CommandCheckSettings{}));
      },
      "qdot"_a, "dt"_a, "limits"_a, "initial_velocity"_a = nb::none(), "settings"_a = nb::none(),
      "Every sample and joint of the command stream qdot (T, n) (rad/s, period dt in s) whose velocity,\n"
      "acceleration (qdot_k - qdot_{k-1}) / dt or jerk (a_k - a_{k-1}) / dt exceeds limits (JointCommandLimits),\n"
      "with qdot_{-1} = initial_velocity (n,) (None: 0, the arm at rest) and a_{-1} = 0; a value exceeds its\n"
      "limit L when ``|value| > L (1 + settings.relative_tolerance)``. ValueError for non-finite or mis-sized input.");
}

// SafeVelocityController with joint acceleration and jerk limits (ControllerSettings::command_limits,
// docs/command_limits.md "In the controller"): a closed loop on the Panda at 1 kHz with its published limits
// whose command stream check_commands passes (the same loop without them does not); every command inside
// the step's box, the box inside an independent computation of the brief form and viable (braking at the
// jerk limit keeps |q̇| ≤ v); the first step from rest and from a given history; the braking command after
// a failure; the sampled-data box intersected; validation; 0 allocations per step.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "rangeguard/command_check.hpp"
#include "rangeguard/joint_command_limits.hpp"
#include "rangeguard/robot/controller.hpp"
#include "rangeguard/robot/tasks.hpp"
#include "robot_test_support.hpp"
#include "test_support.hpp"

using namespace rangeguard;
using namespace rangeguard::robot;
using rangeguard_test::load_panda;

namespace {
constexpr double kDt = 0.001;

Eigen::VectorXd panda_q0() {
  Eigen::VectorXd q(7);
  q << 0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8;
  return q;
}

JointCommandLimits panda_limits(const RobotModel& robot) {
  return load_joint_limits_yaml(std::string(RANGEGUARD_SOURCE_DIR) + "/python/rangeguard/data/panda_joint_limits.yaml",
                                active_joint_names(robot));
}

ControllerSettings loop_settings(const RobotModel& robot, bool limited) {
  ControllerSettings s;
  s.filter.dt = kDt;
  s.gains = {{"position", 8.0}};
  s.saturation = {{"position", 1.0}};
  if (limited) s.command_limits = panda_limits(robot);
  return s;
}

struct Loop {
  Eigen::MatrixXd qdot;  // T × 7, the commands sent
  std::vector<Eigen::VectorXd> lower, upper;
  std::vector<Status> status;
};

// A target jump: 0.25 m away after 50 steps at rest, then back at 700.
Loop run_loop(SafeVelocityController& c, int steps) {
  ControllerOutput out = c.make_output();
  Eigen::VectorXd q = panda_q0();
  c.step(q, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), out);
  const Eigen::Vector3d x0 = out.x;
  c.reset();
  Loop loop;
  loop.qdot.setZero(steps, 7);
  for (int k = 0; k < steps; ++k) {
    const Eigen::Vector3d target = k < 50 || k >= 700 ? x0 : Eigen::Vector3d(x0 + Eigen::Vector3d(0.15, -0.2, -0.1));
    loop.status.push_back(c.step(q, target, Eigen::Vector3d::Zero(), out));
    loop.qdot.row(k) = out.qdot.transpose();
    loop.lower.push_back(out.command_lower);
    loop.upper.push_back(out.command_upper);
    q += kDt * out.qdot;
  }
  return loop;
}

// The brief's box, per joint, computed here on its own: lo = max(−v, w + Δt max(−A, a − JΔt)),
// hi = min(v, w + Δt min(A, a + JΔt)).
void brief_box(const Eigen::VectorXd& w, const Eigen::VectorXd& a, const Eigen::VectorXd& v,
               const JointCommandLimits& l, Eigen::VectorXd& lo, Eigen::VectorXd& hi) {
  lo.resize(w.size());
  hi.resize(w.size());
  for (int i = 0; i < w.size(); ++i) {
    lo(i) = std::max(-v(i), w(i) + kDt * std::max(-l.acceleration(i), a(i) - l.jerk(i) * kDt));
    hi(i) = std::min(v(i), w(i) + kDt * std::min(l.acceleration(i), a(i) + l.jerk(i) * kDt));
  }
}

// Viability, by simulation: from (w, a) the acceleration falls by JΔt per step to 0 and the velocity
// stays within ±v (rounding allowance tol).
bool viable(double w, double a, double v, double J, double tol) {
  double vel = w, acc = a;
  for (int k = 0; k < 100000 && acc != 0.0; ++k) {
    acc = acc > 0 ? std::max(0.0, acc - J * kDt) : std::min(0.0, acc + J * kDt);
    vel += kDt * acc;
    if (std::abs(vel) > v + tol) return false;
  }
  return std::abs(vel) <= v + tol;
}
}  // namespace

TEST(CommandLimits, PandaLoopMeetsItsPublishedLimitsAndTheLoopWithoutThemDoesNot) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  const JointCommandLimits limits = panda_limits(robot);
  std::vector<ConfigurationBarrierPtr> cb{make_joint_position_limits(robot, 0.05, 50.0)};
  SafeVelocityController limited(robot, task, loop_settings(robot, true), {}, {}, cb);
  SafeVelocityController free(robot, task, loop_settings(robot, false), {}, {}, cb);
  const int T = 1400;
  const Loop a = run_loop(limited, T), b = run_loop(free, T);
  for (int k = 0; k < T; ++k) ASSERT_TRUE(is_success(a.status[k])) << k;
  const CommandCheckResult ra = check_commands(a.qdot, kDt, limits), rb = check_commands(b.qdot, kDt, limits);
  EXPECT_TRUE(ra.ok()) << ra.count(CommandLimitKind::Velocity) << " " << ra.count(CommandLimitKind::Acceleration)
                       << " " << ra.count(CommandLimitKind::Jerk) << " worst jerk ratio " << ra.max_ratio[2];
  EXPECT_GT(rb.count(CommandLimitKind::Acceleration), 0);
  EXPECT_GT(rb.count(CommandLimitKind::Jerk), 0);
  // The limited arm still gets there: it moved at a good fraction of its speed.
  EXPECT_GT(a.qdot.cwiseAbs().maxCoeff(), 0.2);

  // Every command in its box; the box inside the brief form (computed here) and viable.
  Eigen::VectorXd w = Eigen::VectorXd::Zero(7), acc = Eigen::VectorXd::Zero(7), lo, hi;
  const Eigen::VectorXd v = limited.velocity_limit();
  int tight = 0;
  for (int k = 0; k < T; ++k) {
    brief_box(w, acc, v, limits, lo, hi);
    const Eigen::VectorXd qd = a.qdot.row(k).transpose();
    for (int i = 0; i < 7; ++i) {
      const double tol = 1e-12 * (1.0 + v(i));
      ASSERT_LE(a.lower[k](i), a.upper[k](i)) << k << " " << i;
      ASSERT_GE(a.lower[k](i), lo(i) - tol) << k << " " << i;
      ASSERT_LE(a.upper[k](i), hi(i) + tol) << k << " " << i;
      ASSERT_GE(qd(i), a.lower[k](i) - 1e-9 * kDt) << k << " " << i;
      ASSERT_LE(qd(i), a.upper[k](i) + 1e-9 * kDt) << k << " " << i;
      const double ak = (qd(i) - w(i)) / kDt;
      ASSERT_TRUE(viable(qd(i), ak, v(i), limits.jerk(i), 1e-9)) << k << " " << i;
      tight += a.upper[k](i) < hi(i) - 1e-9 || a.lower[k](i) > lo(i) + 1e-9;
    }
    acc = (qd - w) / kDt;
    w = qd;
  }
  std::printf("[command limits] max |qdot| %.3f rad/s, steps x joints where viability tightened the box: %d\n",
              a.qdot.cwiseAbs().maxCoeff(), tight);
}

TEST(CommandLimits, AtTheVelocityLimitTheBoxStaysNonEmpty) {
  // Full acceleration toward the velocity limit: the brief form alone would leave no command one step
  // before v (the jerk limit cannot stop the acceleration at once); the viable box brakes in time.
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  ControllerSettings s = loop_settings(robot, true);
  s.strict.enabled = false;
  s.velocity_limits = VelocityLimitSource::Custom;
  s.custom_velocity_limit = Eigen::VectorXd::Constant(7, 0.05);
  SafeVelocityController c(robot, task, s, {});
  ControllerOutput out = c.make_output();
  Eigen::VectorXd q = panda_q0();
  Eigen::MatrixXd qd(400, 7);
  int failed = 0;
  for (int k = 0; k < 400; ++k) {
    // At the velocity limit the box of some joints is a point; q̇ = J†u lies in the 3-D row space of J,
    // which need not meet it: such a step is Infeasible and commands the braking point (still in the box).
    failed += !is_success(c.step_nominal(q, Eigen::Vector3d(1.0, 0.5, -0.5), out));
    ASSERT_TRUE(((out.command_upper - out.command_lower).array() >= 0.0).all()) << k;
    qd.row(k) = out.qdot.transpose();
    q += kDt * out.qdot;
  }
  JointCommandLimits l = s.command_limits;
  l.velocity = s.custom_velocity_limit;
  const CommandCheckResult r = check_commands(qd, kDt, l);
  EXPECT_TRUE(r.ok()) << r.count(CommandLimitKind::Velocity) << " " << r.count(CommandLimitKind::Acceleration) << " "
                      << r.count(CommandLimitKind::Jerk);
  EXPECT_GT(qd.cwiseAbs().maxCoeff(), 0.05 * 0.99);  // it reached the velocity limit
  EXPECT_LT(failed, 400);
  std::printf("[command limits at v] %d of 400 steps infeasible (braking command sent)\n", failed);
}

TEST(CommandLimits, FirstStepFromRestOrFromTheGivenHistory) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  const ControllerSettings s = loop_settings(robot, true);
  SafeVelocityController c(robot, task, s, {});
  ControllerOutput out = c.make_output();
  ASSERT_TRUE(is_success(c.step_nominal(panda_q0(), Eigen::Vector3d(0.5, 0.5, 0.5), out)));
  const JointCommandLimits& l = s.command_limits;
  for (int i = 0; i < 7; ++i) {  // from rest: |q̇_0| ≤ Δt min(A, JΔt)
    const double bound = kDt * std::min(l.acceleration(i), l.jerk(i) * kDt);
    EXPECT_NEAR(out.command_upper(i), bound, 1e-15);
    EXPECT_NEAR(out.command_lower(i), -bound, 1e-15);
  }
  Eigen::VectorXd w = Eigen::VectorXd::Zero(7), a = Eigen::VectorXd::Zero(7);
  w(0) = 0.3;
  a(0) = 2.0;
  EXPECT_EQ(c.reset_command_history(w, a), Status::Solved);
  EXPECT_EQ(c.previous_command(), w);
  EXPECT_EQ(c.reset_command_history(w.head(6), a), Status::InvalidInput);
  // q̇ = (0.3, 0, ..., 0) is not in the row space of J: the step may be Infeasible; its box is the history's.
  c.step_nominal(panda_q0(), Eigen::Vector3d::Zero(), out);
  EXPECT_NEAR(out.command_lower(0), 0.3 + kDt * (2.0 - 7.5), 1e-12);
  EXPECT_NEAR(out.command_upper(0), 0.3 + kDt * (2.0 + 7.5), 1e-12);
  c.reset();
  EXPECT_EQ(c.previous_command().norm() + c.previous_acceleration().norm(), 0.0);
}

TEST(CommandLimits, FailedStepsBrakeAtTheLimits) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  const ControllerSettings s = loop_settings(robot, true);
  SafeVelocityController c(robot, task, s, {});
  ControllerOutput out = c.make_output();
  Eigen::VectorXd q = panda_q0(), qn = panda_q0();
  qn(2) = std::nan("");
  std::vector<Eigen::VectorXd> stream;
  for (int k = 0; k < 300; ++k) {
    ASSERT_TRUE(is_success(c.step_nominal(q, Eigen::Vector3d(0.3, -0.3, 0.2), out)));
    stream.push_back(out.qdot);
    q += kDt * out.qdot;
  }
  const double moving = out.qdot.cwiseAbs().maxCoeff();
  ASSERT_GT(moving, 0.1);
  int stopped_at = -1;
  for (int k = 0; k < 2000 && stopped_at < 0; ++k) {
    ASSERT_EQ(c.step_nominal(qn, Eigen::Vector3d::Zero(), out), Status::InvalidInput);
    EXPECT_EQ(out.filter.status, Status::InvalidInput);
    EXPECT_TRUE(out.x.array().isNaN().all());
    EXPECT_EQ(out.filter.qdot.norm(), 0.0);  // the filter produced nothing: the braking command is the controller's
    for (int i = 0; i < 7; ++i) {
      EXPECT_LE(out.command_lower(i), out.qdot(i));
      EXPECT_GE(out.command_upper(i), out.qdot(i));
      EXPECT_EQ(out.qdot(i), std::min(std::max(0.0, out.command_lower(i)), out.command_upper(i)));
    }
    if (k == 0) {
      EXPECT_GT(out.qdot.cwiseAbs().maxCoeff(), 0.9 * moving);  // no jump to 0
      EXPECT_EQ(out.max_abs_qdot, out.qdot.cwiseAbs().maxCoeff());
    }
    stream.push_back(out.qdot);
    if (out.qdot.isZero(0.0)) stopped_at = k;
  }
  EXPECT_GT(stopped_at, 5);  // it stops, within the limits, in a few tens of milliseconds
  Eigen::MatrixXd m(stream.size(), 7);
  for (std::size_t k = 0; k < stream.size(); ++k) m.row(static_cast<Eigen::Index>(k)) = stream[k].transpose();
  const CommandCheckResult r = check_commands(m, kDt, s.command_limits);
  EXPECT_TRUE(r.ok()) << r.count(CommandLimitKind::Acceleration) << " " << r.count(CommandLimitKind::Jerk);
  // A wrong output is not a step: nothing commanded, history untouched.
  ControllerOutput wrong = c.make_output();
  wrong.command_lower.resize(3);
  const Eigen::VectorXd before = c.previous_command();
  EXPECT_EQ(c.step_nominal(q, Eigen::Vector3d::Zero(), wrong), Status::InvalidInput);
  EXPECT_EQ(wrong.qdot.norm(), 0.0);
  EXPECT_EQ(c.previous_command(), before);
}

TEST(CommandLimits, SampledDataBoxIsIntersectedAndUnlimitedGetsRows) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  for (int variant = 0; variant < 2; ++variant) {
    ControllerSettings s = loop_settings(robot, true);
    if (variant == 0) {
      s.strict.enabled = false;
      s.sampled_data.enabled = true;
    } else {
      s.velocity_limits = VelocityLimitSource::Unlimited;
    }
    auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(-1, 0, 0), -0.62, 20.0, 0, "wall");
    SafeVelocityController c(robot, task, s, {wall});
    ControllerOutput out = c.make_output();
    Eigen::VectorXd q = panda_q0();
    Eigen::MatrixXd qd(600, 7);
    for (int k = 0; k < 600; ++k) {
      ASSERT_TRUE(is_success(c.step(q, Eigen::Vector3d(0.5, 0.1, 0.45), Eigen::Vector3d::Zero(), out))) << k;
      if (variant == 0)
        for (int i = 0; i < 7; ++i) {
          ASSERT_LE(out.command_upper(i), out.speed_box(i)) << k;
          ASSERT_GE(out.command_lower(i), -out.speed_box(i)) << k;
        }
      qd.row(k) = out.qdot.transpose();
      q += kDt * out.qdot;
    }
    const CommandCheckResult r = check_commands(qd, kDt, s.command_limits);
    EXPECT_TRUE(r.ok()) << variant << ": " << r.count(CommandLimitKind::Acceleration) << " "
                        << r.count(CommandLimitKind::Jerk);
    EXPECT_GT(qd.cwiseAbs().maxCoeff(), 0.05) << variant;
  }
}

TEST(CommandLimits, SettingsAreValidated) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  auto expect_error = [&](ControllerSettings s, const std::string& what) {
    try {
      SafeVelocityController c(robot, task, s, {});
      ADD_FAILURE() << "no error for " << what;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  ControllerSettings s = loop_settings(robot, true);
  s.command_limits.acceleration = Eigen::VectorXd::Constant(6, 1.0);
  expect_error(s, "ControllerSettings.command_limits");
  s = loop_settings(robot, true);
  s.command_limits.jerk(3) = 0.0;
  expect_error(s, "jerk[3]");
  s = loop_settings(robot, true);
  s.command_limits.acceleration(0) = std::nan("");
  expect_error(s, "acceleration[0]");
  s = loop_settings(robot, true);
  s.filter.dt = 0.0;
  s.strict.enabled = false;
  expect_error(s, "command_limits needs filter.dt > 0");
  // +inf entries and a single kind are allowed.
  s = loop_settings(robot, false);
  s.command_limits.acceleration = Eigen::VectorXd::Constant(7, std::numeric_limits<double>::infinity());
  s.command_limits.acceleration(1) = 5.0;
  EXPECT_NO_THROW(SafeVelocityController(robot, task, s, {}));
  EXPECT_EQ(active_joint_names(robot).size(), 7u);
  EXPECT_EQ(active_joint_names(robot)[0], "panda_joint1");
}

TEST(CommandLimits, StepAllocatesNothing) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  std::vector<ConfigurationBarrierPtr> cb{make_joint_position_limits(robot, 0.05, 50.0)};
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(-1, 0, 0), -0.62, 20.0, 0, "wall");
  SafeVelocityController c(robot, task, loop_settings(robot, true), {wall}, {}, cb);
  ControllerOutput out = c.make_output();
  Eigen::VectorXd q = panda_q0(), qn = panda_q0();
  qn(0) = std::nan("");
  const Eigen::Vector3d xd(0.5, 0.1, 0.45), v = Eigen::Vector3d::Zero();
  c.step(q, xd, v, out);
  rangeguard_test::AllocationCounter counter;
  for (int k = 0; k < 500; ++k) {
    c.step(k % 97 == 50 ? qn : q, xd, v, out);  // a few failures: the braking command
    q += kDt * out.qdot;
  }
  EXPECT_EQ(counter.count(), 0);
}

TEST(CommandLimits, TowardAWallTheStreamKeepsItsLimits) {
  // Target beyond a wall: the velocity-level barrier asks for a stop the box cannot give (braking is not
  // in the barriers yet); recovery relaxes the barrier rows and the strict step scales back toward the
  // braking command. Every command stays in its box, the stream within the limits, no allocations.
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  ControllerSettings s = loop_settings(robot, true);
  ControllerOutput probe;
  Eigen::VectorXd q = panda_q0();
  {
    SafeVelocityController c0(robot, task, s, {});
    probe = c0.make_output();
    c0.step_nominal(q, Eigen::Vector3d::Zero(), probe);
  }
  const double wall_x = probe.x(0) + 0.03;
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(-1, 0, 0), -wall_x, 200.0, 0, "wall");
  std::vector<ConfigurationBarrierPtr> cb{make_joint_position_limits(robot, 0.05, 50.0)};
  SafeVelocityController c(robot, task, s, {wall}, {}, cb);
  ControllerOutput out = c.make_output();
  const Eigen::Vector3d target(probe.x(0) + 0.3, probe.x(1), probe.x(2));
  Eigen::MatrixXd qd(800, 7);
  int scaled = 0, failed = 0, relaxed = 0, predictions = 0;
  double min_h = 1e9;
  c.step(q, target, Eigen::Vector3d::Zero(), out);
  c.reset();
  long allocations = 0;
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  {
    for (int k = 0; k < 800; ++k) {
      Status st;
      {
        rangeguard_test::AllocationCounter counter;
        st = c.step(q, target, zero, out);  // a vector, not an expression: Ref would evaluate it into a temporary
        allocations += counter.count();
      }
      failed += !is_success(st);
      relaxed += st == Status::Relaxed;
      scaled += out.strict_scale < 1.0;
      predictions += out.strict_predictions;
      for (int i = 0; i < 7; ++i) {
        ASSERT_GE(out.qdot(i), out.command_lower(i) - 1e-12) << k;
        ASSERT_LE(out.qdot(i), out.command_upper(i) + 1e-12) << k;
      }
      if (is_success(st)) min_h = std::min(min_h, out.filter.h(0));
      qd.row(k) = out.qdot.transpose();
      q += kDt * out.qdot;
    }
  }
  EXPECT_EQ(allocations, 0);
  const CommandCheckResult r = check_commands(qd, kDt, s.command_limits);
  EXPECT_TRUE(r.ok()) << r.count(CommandLimitKind::Acceleration) << " " << r.count(CommandLimitKind::Jerk);
  std::printf("[command limits toward a wall] failed %d, relaxed %d, scaled back %d of 800; min h %.2e m; "
              "%d predictions, %ld allocations\n", failed, relaxed, scaled, min_h, predictions, allocations);
}

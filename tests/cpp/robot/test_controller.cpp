// SafeVelocityController on the Panda: equal to the pipeline composed by hand, URDF velocity limits
// by default, the explicit unlimited choice and its warning, locked joints, a closed loop against
// joint limits / link spheres, configuration and per-step errors, 0 allocations, step time (printed);
// the strict step (default) and recovery on a constant-Jacobian gantry against the wall analysis; the
// filter's contract kept by the controller (Busy for concurrent and re-entrant calls, every output field
// invalidated on a failure, an overflow-free nominal law, one kappa rule for every barrier kind).
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <functional>
#include <thread>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <memory>
#include <vector>

#include "rangeguard/robot/controller.hpp"
#include "rangeguard/robot/link_points.hpp"
#include "rangeguard/robot/tasks.hpp"
#include "robot_test_support.hpp"
#include "test_reference.hpp"

using namespace rangeguard;
using namespace rangeguard::robot;
using rangeguard_test::load_panda;
using rangeguard_test::panda_settings;

namespace {
Eigen::VectorXd panda_q0() {
  Eigen::VectorXd q(7);
  q << 0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8;
  return q;
}

ControllerSettings position_settings(double gain = 2.0, double sat = 0.3) {
  ControllerSettings s;
  s.filter.dt = 0.01;
  s.gains = {{"position", gain}};
  s.saturation = {{"position", sat}};
  return s;
}
}  // namespace

TEST(SafeVelocityController, EqualsThePipelineComposedByHand) {
  RobotModelSettings rs = panda_settings();
  rs.locked_joints = {"panda_joint3", "panda_joint5"};
  const RobotModel robot = load_panda(rs);
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(-1, 0, 0), -0.62, 20.0, 0, "wall");
  ControllerSettings cs = position_settings();
  cs.strict.enabled = false;  // the paper's pipeline (the strict step: SampledDataGuaranteeKeepsEveryRowNonNegative)
  SafeVelocityController c(robot, task, cs, {wall});
  EXPECT_TRUE(c.warnings().empty());
  ASSERT_EQ(c.velocity_limit().size(), 5);
  const auto& active = robot.joint_selection().active();
  for (int i = 0; i < 5; ++i) EXPECT_EQ(c.velocity_limit()(i), robot.velocity_limits()(active[i]));

  // The same step by hand: kinematics, u_nom = ẋ_d + sat(K (x_d − x)), a filter of the same settings.
  SafetyFilterSettings fs;
  fs.task_dim = 3;
  fs.joint_dim = 5;
  fs.dt = 0.01;
  fs.joint_velocity_limit = c.velocity_limit();
  fs.singularity.damping = kDefaultSingularityDamping;  // the controller's default damping
  fs.singularity.damping_region = kDefaultSingularityDampingRegion;
  fs.infeasible = InfeasibleResponse::LeastViolation;  // the controller's default recovery
  SafetyFilter f(fs, {wall});
  FilterOutput fo = f.make_output();
  RobotData data = robot.make_data();
  ControllerOutput out = c.make_output();
  std::mt19937_64 rng(3);
  for (int k = 0; k < 50; ++k) {
    const Eigen::VectorXd q = panda_q0() + 0.3 * rangeguard_test::random_vector(rng, 7);
    const Eigen::Vector3d xd = Eigen::Vector3d(0.7, 0.1, 0.4) + 0.1 * rangeguard_test::random_vector(rng, 3);
    const Eigen::Vector3d xdd = 0.05 * rangeguard_test::random_vector(rng, 3);
    ASSERT_EQ(c.step(q, xd, xdd, out), Status::Solved);
    ASSERT_EQ(robot.update(data, q), Status::Solved);
    Eigen::VectorXd x(3);
    Eigen::MatrixXd J(3, 7), Ja(3, 5);
    ASSERT_EQ(task->evaluate(robot, data, x, J), Status::Solved);
    robot.joint_selection().reduce(J, Ja);
    Eigen::Vector3d v = 2.0 * (xd - x);
    if (v.norm() > 0.3) v *= 0.3 / v.norm();
    const Eigen::Vector3d u_nom = xdd + v;
    ASSERT_EQ(f.filter(Ja, x, u_nom, fo), Status::Solved);
    EXPECT_LE((out.u_nom - u_nom).lpNorm<Eigen::Infinity>(), 1e-15);
    EXPECT_LE((out.filter.qdot - fo.qdot).lpNorm<Eigen::Infinity>(), 1e-12);
    EXPECT_EQ(out.qdot(2), 0.0);
    EXPECT_EQ(out.qdot(4), 0.0);
    EXPECT_EQ(out.qdot(0), out.filter.qdot(0));
    EXPECT_EQ(out.qdot(6), out.filter.qdot(4));
    EXPECT_EQ(out.max_abs_qdot, out.filter.qdot.cwiseAbs().maxCoeff());
    EXPECT_NEAR(out.max_abs_qdot, fo.qdot.cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_DOUBLE_EQ(out.filter.h(0), fo.h(0));
    // step_nominal with that u_nom gives the same command.
    ControllerOutput o2 = c.make_output();
    ASSERT_EQ(c.step_nominal(q, u_nom, o2), Status::Solved);
    EXPECT_LE((o2.qdot - out.qdot).lpNorm<Eigen::Infinity>(), 1e-12);
  }
}

TEST(SafeVelocityController, UnlimitedIsAnExplicitChoiceThatWarns) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  ControllerSettings cs = position_settings();
  cs.velocity_limits = VelocityLimitSource::Unlimited;
  SafeVelocityController c(robot, task, cs);
  ASSERT_EQ(c.warnings().size(), 1u);
  EXPECT_NE(c.warnings()[0].find("unlimited"), std::string::npos);
  EXPECT_EQ(c.velocity_limit().size(), 0);
  cs.velocity_limits = VelocityLimitSource::Custom;
  cs.custom_velocity_limit = Eigen::VectorXd::Constant(7, 0.5);
  SafeVelocityController c2(robot, task, cs);
  EXPECT_TRUE(c2.warnings().empty());
  EXPECT_EQ(c2.velocity_limit(), cs.custom_velocity_limit);
  EXPECT_EQ(velocity_limit_source_from_string("urdf"), VelocityLimitSource::Urdf);
  EXPECT_INVALID(velocity_limit_source_from_string("off"), "allowed: urdf, custom, unlimited");
}

TEST(SafeVelocityController, ConfigurationErrorsNameWhatIsWrong) {
  const RobotModel robot = load_panda();
  const RobotModel other = load_panda();
  auto task = std::make_shared<PoseTask>(robot, "panda_grasptarget");
  ControllerSettings cs;
  cs.gains = {{"position", 1.0}};
  EXPECT_INVALID(SafeVelocityController(robot, task, cs), "no gain for block 'orientation'");
  cs.gains = {{"position", 1.0}, {"orientation", 1.0}, {"elbow", 1.0}};
  EXPECT_INVALID(SafeVelocityController(robot, task, cs), "unknown block 'elbow'; allowed: position, orientation");
  cs.gains = {{"position", 1.0}, {"orientation", -1.0}};
  EXPECT_INVALID(SafeVelocityController(robot, task, cs), "allowed: finite, >= 0");
  cs.gains = {{"position", 1.0}, {"orientation", 1.0}};
  cs.saturation = {{"position", 0.0}};
  EXPECT_INVALID(SafeVelocityController(robot, task, cs), "saturation['position']");
  cs.saturation = {};
  cs.velocity_limits = VelocityLimitSource::Custom;
  EXPECT_INVALID(SafeVelocityController(robot, task, cs), "custom_velocity_limit has 0 entries");
  cs.velocity_limits = VelocityLimitSource::Urdf;
  cs.filter.joint_velocity_limit = Eigen::VectorXd::Ones(7);
  EXPECT_INVALID(SafeVelocityController(robot, task, cs), "joint_velocity_limit must be empty");
  cs.filter.joint_velocity_limit.resize(0);
  cs.filter.task_dim = 3;
  EXPECT_INVALID(SafeVelocityController(robot, task, cs), "task's dimension 6");
  cs.filter.task_dim = 0;
  EXPECT_INVALID(SafeVelocityController(other, task, cs), "built on another robot model");
  EXPECT_INVALID(SafeVelocityController(robot, nullptr, cs), "task is null");
  EXPECT_INVALID(SafeVelocityController(robot, task, cs, {}, {{"no_such_frame", Eigen::Vector3d::Zero(), "p"}}),
                 "no_such_frame");
  // κ of a configuration barrier above 1/dt.
  cs.filter.dt = 0.01;
  EXPECT_INVALID(SafeVelocityController(robot, task, cs, {}, {}, {make_joint_position_limits(robot, 0.05, 200.0)}),
                 "1/dt");
  EXPECT_NO_THROW(SafeVelocityController(robot, task, cs, {}, {}, {make_joint_position_limits(robot, 0.05, 100.0)}));
}

TEST(SafeVelocityController, PerStepErrorsReturnInvalidInputWithZeroVelocity) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  SafeVelocityController c(robot, task, position_settings());
  ControllerOutput out = c.make_output();
  const Eigen::VectorXd q = panda_q0();
  const Eigen::Vector3d xd(0.5, 0, 0.5), v = Eigen::Vector3d::Zero();
  ASSERT_EQ(c.step(q, xd, v, out), Status::Solved);
  EXPECT_GT(out.qdot.norm(), 0.0);
  EXPECT_EQ(c.step(q.head(6), xd, v, out), Status::InvalidInput);
  EXPECT_NE(std::string(out.reason).find("nq entries"), std::string::npos);
  EXPECT_EQ(out.qdot.norm(), 0.0);
  Eigen::VectorXd qn = q;
  qn(3) = std::nan("");
  EXPECT_EQ(c.step(qn, xd, v, out), Status::InvalidInput);
  EXPECT_EQ(c.step(q, Eigen::Vector2d::Zero(), v, out), Status::InvalidInput);
  EXPECT_EQ(c.step(q, xd, Eigen::Vector3d(0, std::nan(""), 0), out), Status::InvalidInput);
  EXPECT_EQ(c.step_nominal(q, Eigen::Vector3d(0, 1e300 * 1e300, 0), out), Status::InvalidInput);
  ControllerOutput bad;
  EXPECT_EQ(c.step(q, xd, v, bad), Status::InvalidInput);
  EXPECT_NE(std::string(bad.reason).find("make_output"), std::string::npos);
  ASSERT_EQ(c.step(q, xd, v, out), Status::Solved);
  EXPECT_STREQ(out.reason, "");
}

// Closed loop (q ← q + Δt q̇) toward a target the arm can reach only through its joint limits and a
// table: joint limits with a margin, an elbow sphere above the table, a self-collision pair. Every
// configuration row stays ≥ −1e-4 and |q̇| ≤ the URDF limits on every step.
TEST(SafeVelocityController, ClosedLoopKeepsEveryConfigurationRowAndTheVelocityLimits) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  ControllerSettings cs = position_settings(3.0, 0.5);
  const double dt = cs.filter.dt;
  std::vector<LinkPoint> pts{{"panda_link4", Eigen::Vector3d::Zero(), "elbow"},
                             {"panda_link7", Eigen::Vector3d::Zero(), "wrist"},
                             {"panda_link0", Eigen::Vector3d(0, 0, 0.2), "base"}};
  std::vector<ConfigurationBarrierPtr> cb{
      make_joint_position_limits(robot, 0.05, 10.0),
      std::make_shared<LinkSphereHalfSpace>(LinkSphere{0, 0.08}, Eigen::Vector3d(0, 0, 1), 0.35, 10.0, "elbow_table"),
      std::make_shared<LinkSphereHalfSpace>(LinkSphere{1, 0.08}, Eigen::Vector3d(0, 0, 1), 0.15, 10.0, "wrist_table"),
      std::make_shared<LinkSpherePair>(LinkSphere{1, 0.08}, LinkSphere{2, 0.12}, 10.0, "wrist_base")};
  SafeVelocityController c(robot, task, cs, {}, pts, cb);
  ControllerOutput out = c.make_output();
  Eigen::VectorXd q = panda_q0();
  const Eigen::Vector3d target(0.1, 0.2, 0.05);  // low, near the base: below what the wrist may reach
  double min_h = 1e9;
  int active = 0;
  for (int k = 0; k < 400; ++k) {
    ASSERT_TRUE(is_success(c.step(q, target, Eigen::Vector3d::Zero(), out))) << k;
    min_h = std::min(min_h, out.filter.configuration_h.minCoeff());
    active += out.filter.configuration_active.sum() > 0;
    for (int i = 0; i < 7; ++i) ASSERT_LE(std::abs(out.qdot(i)), robot.velocity_limits()(i) * (1 + 1e-9));
    q += dt * out.qdot;
  }
  Eigen::VectorXd hc = out.filter.configuration_h;
  EXPECT_GT(min_h, -1e-4);
  EXPECT_GT(active, 10);  // the loop pushes against the rows
}

TEST(SafeVelocityController, StepAllocatesNothingAndPrintsItsTime) {
  // S3 size: 6-D pose + link-4 position (m = 9), joints 3 and 5 locked... here all 7 active, joint
  // limits and 10 link spheres against a table.
  const RobotModel robot = load_panda();
  auto pose = std::make_shared<PoseTask>(robot, "panda_grasptarget", Eigen::Matrix3d::Identity(), "ee");
  auto elbow = std::make_shared<PositionTask>(robot, "panda_link4", "elbow");
  auto task = std::make_shared<StackedTask>(std::vector<TaskPtr>{pose, elbow});
  ControllerSettings cs;
  cs.filter.dt = 0.01;
  cs.gains = {{"ee.position", 2.0}, {"ee.orientation", 2.0}, {"elbow.position", 1.0}};
  std::vector<LinkPoint> pts;
  std::vector<ConfigurationBarrierPtr> cb{make_joint_position_limits(robot, 0.05, 10.0)};
  for (int i = 0; i < 10; ++i) {
    pts.push_back({"panda_link" + std::to_string(1 + i % 7), Eigen::Vector3d(0, 0, 0.01 * i), "s" + std::to_string(i)});
    cb.push_back(std::make_shared<LinkSphereHalfSpace>(LinkSphere{i, 0.05}, Eigen::Vector3d(0, 0, 1), -0.5, 10.0));
  }
  SafeVelocityController c(robot, task, cs, {}, pts, cb);
  ControllerOutput out = c.make_output();
  const Eigen::VectorXd q = panda_q0();
  Eigen::VectorXd xd(9), v = Eigen::VectorXd::Zero(9);
  ASSERT_EQ(c.step(q, Eigen::VectorXd::Zero(9), v, out), Status::Solved);
  xd = out.x;
  xd(0) += 0.05;
  std::vector<double> t;
  {
    rangeguard_test::AllocationCounter counter;
    for (int k = 0; k < 2000; ++k) {
      const auto t0 = std::chrono::steady_clock::now();
      c.step(q, xd, v, out);
      t.push_back(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count());
      if (k == 0) t.reserve(2000);
    }
    // t.push_back allocated when growing: count only what the controller did.
    EXPECT_LE(counter.count(), 1 + 12);
  }
  Eigen::VectorXd qk = q;
  rangeguard_test::AllocationCounter counter;
  for (int k = 0; k < 300; ++k) {  // a closed loop: q changes every step, rows become active
    c.step(qk, xd, v, out);
    qk += 0.01 * out.qdot;
  }
  EXPECT_EQ(counter.count(), 0);
  ASSERT_EQ(out.status, Status::Solved);
  std::sort(t.begin(), t.end());
  std::printf("[controller step, S3 size + joint limits + 10 spheres] median %.2f us, p99 %.2f us (%d config rows)\n",
              t[t.size() / 2], t[t.size() * 99 / 100], c.filter().num_configuration_rows());
}

// Sampled-data guarantee (docs/sampled_data.md) and the strict step (docs/strict.md, the default): the
// closed loop above against a wall on the end-effector, link spheres on tables and a self-collision pair,
// on the kinematic model: every row stays >= 0 at every sample with either on (the paper's first-order
// rows alone dip); the step still allocates nothing.
TEST(SafeVelocityController, SampledDataGuaranteeKeepsEveryRowNonNegative) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  std::vector<LinkPoint> pts{{"panda_link4", Eigen::Vector3d::Zero(), "elbow"},
                             {"panda_link7", Eigen::Vector3d::Zero(), "wrist"},
                             {"panda_link0", Eigen::Vector3d(0, 0, 0.2), "base"}};
  std::vector<ConfigurationBarrierPtr> cb{
      make_joint_position_limits(robot, 0.05, 10.0),
      std::make_shared<LinkSphereHalfSpace>(LinkSphere{0, 0.08}, Eigen::Vector3d(0, 0, 1), 0.35, 10.0, "elbow_table"),
      std::make_shared<LinkSphereHalfSpace>(LinkSphere{1, 0.08}, Eigen::Vector3d(0, 0, 1), 0.15, 10.0, "wrist_table"),
      std::make_shared<LinkSpherePair>(LinkSphere{1, 0.08}, LinkSphere{2, 0.12}, 10.0, "wrist_base")};
  const Eigen::Vector3d target(0.1, 0.2, 0.05);
  // mode 0: the paper's first-order rows; 1: the sampled-data margin; 2: the strict step (the default).
  double min_h[3] = {1e9, 1e9, 1e9};
  for (const int mode : {0, 1, 2}) {
    const bool sampled = mode == 1;
    ControllerSettings cs = position_settings(3.0, 0.5);
    cs.strict.enabled = mode == 2;
    cs.sampled_data.enabled = sampled;
    const double dt = cs.filter.dt;
    // a wall in front of the start, hit at an angle (the arm slides along it toward the target)
    auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(-0.8, -0.6, 0.0), -0.45, 20.0, 0, "wall");
    SafeVelocityController c(robot, task, cs, {wall}, pts, cb);
    ControllerOutput out = c.make_output();
    Eigen::VectorXd q = panda_q0();
    for (int k = 0; k < 400; ++k) {
      ASSERT_TRUE(is_success(c.step(q, target, Eigen::Vector3d::Zero(), out))) << k;
      min_h[mode] = std::min({min_h[mode], out.filter.configuration_h.minCoeff(), out.filter.h.minCoeff()});
      if (mode == 2) {  // the reported next-sample values are the forward kinematics' lower bounds, and >= 0
        ASSERT_GE(std::min(out.h_next.minCoeff(), out.configuration_h_next.minCoeff()), 0.0) << k;
      }
      if (sampled) {
        ASSERT_EQ(out.barrier_margin.size(), 1);
        EXPECT_GE(out.barrier_margin.minCoeff(), 0.0);
        for (int i = 0; i < 7; ++i) ASSERT_LE(std::abs(out.qdot(i)), out.speed_box(i) * (1 + 1e-9));
      }
      q += dt * out.qdot;
    }
    if (mode > 0) {
      const Eigen::VectorXd x_d = target, zero = Eigen::VectorXd::Zero(3);  // no temporaries in the loop
      rangeguard_test::AllocationCounter counter;
      for (int k = 0; k < 20; ++k) c.step(q, x_d, zero, out);
      EXPECT_EQ(counter.count(), 0);
    }
  }
  std::printf("[sampled data] min h first-order %.3e, sampled-data margin %.3e, strict step %.3e\n", min_h[0],
              min_h[1], min_h[2]);
  EXPECT_GE(min_h[1], 0.0);
  EXPECT_GE(min_h[2], 0.0);
}

// Sampled-data guarantee at a row whose margin for the growth rule's box leaves no command: the end
// effector 1 µm from a wall with κ = 1, a 10 rad/s box (custom limits and speed floor) and Δt = 0.02 s
// give μ, which grows with the box squared, above any escape the box allows. The controller halves the box until the QP is Solved (docs/sampled_data.md, "When
// the margin leaves no command"): the reported box is a power-of-two fraction of the growth rule's,
// the row holds with its margin, and h at the next sample (forward kinematics) is ≥ 0. Between two
// opposite walls, 1 cm inside both, no box helps (the rows ask nᵀṗ ≥ 0.01 and −nᵀṗ ≥ 0.01): the full box's result is restored (Stop: Infeasible and q̇ = 0; LeastViolation:
// Relaxed).
TEST(SafeVelocityController, SampledDataHalvesTheBoxWhenTheMarginLeavesNoCommand) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  RobotData data = robot.make_data();
  Eigen::VectorXd p(3);
  Eigen::MatrixXd Jp(3, 7);
  const Eigen::VectorXd q0 = panda_q0();
  ASSERT_EQ(robot.update(data, q0), Status::Solved);
  ASSERT_EQ(task->evaluate(robot, data, p, Jp), Status::Solved);
  const Eigen::Vector3d n(0.0, 0.6, 0.8);  // wall normal (into the free side)
  const auto h_at = [&](const Eigen::VectorXd& q, double d) {
    EXPECT_EQ(robot.update(data, q), Status::Solved);
    EXPECT_EQ(task->evaluate(robot, data, p, Jp), Status::Solved);
    return n.dot(p) - d;
  };
  const Eigen::Vector3d u_nom = -0.3 * n;  // straight into the wall
  for (const double h0 : {1e-6, -0.01}) {
    for (const InfeasibleResponse response : {InfeasibleResponse::Stop, InfeasibleResponse::LeastViolation}) {
      ControllerSettings cs = position_settings();
      cs.filter.dt = 0.02;
      cs.filter.infeasible = response;
      cs.strict.enabled = false;
      cs.sampled_data.enabled = true;
      cs.velocity_limits = VelocityLimitSource::Custom;
      cs.custom_velocity_limit = Eigen::VectorXd::Constant(7, 10.0);
      cs.sampled_data.speed_floor = 10.0;
      ASSERT_EQ(robot.update(data, q0), Status::Solved);
      ASSERT_EQ(task->evaluate(robot, data, p, Jp), Status::Solved);
      const double wall_d = n.dot(p) - h0;
      std::vector<BarrierPtr> walls{std::make_shared<HalfSpace>(n, wall_d, 1.0, 0, "wall")};
      if (h0 < 0)  // the opposite wall, −nᵀp ≥ −nᵀp₀ − h0: also h0 inside
        walls.push_back(std::make_shared<HalfSpace>(-n, -n.dot(p) - h0, 1.0, 0, "opposite_wall"));
      SafeVelocityController c(robot, task, cs, walls);
      ControllerOutput out = c.make_output();
      const Status status = c.step_nominal(q0, u_nom, out);
      const Eigen::VectorXd full_box = Eigen::VectorXd::Constant(7, 10.0);  // the growth rule's box at the first step
      const std::string what = std::string(to_string(response)) + " h0 " + std::to_string(h0);
      if (h0 > 0) {
        ASSERT_EQ(status, Status::Solved) << what;
        const double ratio = out.speed_box(0) / full_box(0);
        EXPECT_LT(ratio, 1.0) << what << ": the box was not shrunk, so the case does not exercise the retry";
        EXPECT_EQ(ratio, std::exp2(std::round(std::log2(ratio)))) << what;  // a power of two
        EXPECT_GE(ratio, std::exp2(-kSampledDataRetries)) << what;
        for (int i = 0; i < 7; ++i) {
          EXPECT_NEAR(out.speed_box(i), ratio * full_box(i), 1e-15) << what;
          EXPECT_LE(std::abs(out.qdot(i)), out.speed_box(i) * (1 + 1e-9)) << what;
        }
        // The row with its margin: −ḣ ≤ κh − μ, i.e. ḣ ≥ μ − κh.
        EXPECT_GE(out.filter.hdot(0), out.barrier_margin(0) - out.filter.h(0) - 1e-9) << what;
        EXPECT_GE(h_at(q0 + cs.filter.dt * out.qdot, wall_d), 0.0) << what;
      } else if (response == InfeasibleResponse::Stop) {
        EXPECT_EQ(status, Status::Infeasible) << what;
        EXPECT_EQ(out.qdot.norm(), 0.0) << what;
        for (int i = 0; i < 7; ++i) EXPECT_EQ(out.speed_box(i), full_box(i)) << what;
      } else {
        EXPECT_EQ(status, Status::Relaxed) << what;
        for (int i = 0; i < 7; ++i) EXPECT_EQ(out.speed_box(i), full_box(i)) << what;
        EXPECT_GT(out.filter.slack.maxCoeff(), 0.0) << what;  // a reported, bounded violation
        EXPECT_TRUE(out.qdot.allFinite()) << what;
      }
    }
  }
}

// Strict step and recovery by default on an arm whose task Jacobian is constant (two prismatic joints,
// x and y, under a 3-D position task: underactuated, rank 2), where docs/recovery.md's wall analysis is
// exact: with the nominal leaving the wall at ḣ_nom, each step executes ḣ_k = min(ḣ_max, max(−κh_k, ḣ_nom))
// (least violation at the rate limits while −κh > ḣ_max, the barrier row while −κh > ḣ_nom, then the
// nominal). The default controller (strict, least violation) follows that recurrence step by step and
// leaves the wall at the step it predicts, with no failed step; infeasible = Stop stays inside.
TEST(SafeVelocityController, StrictRecoveryLeavesAWallWhenTheAnalysisSays) {
  const char* gantry = R"(<?xml version="1.0"?>
<robot name="gantry">
  <link name="base"/> <link name="carriage"/> <link name="tool"/>
  <joint name="px" type="prismatic"><parent link="base"/><child link="carriage"/>
    <origin xyz="0 0 0.5"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" velocity="0.05" effort="10"/></joint>
  <joint name="py" type="prismatic"><parent link="carriage"/><child link="tool"/>
    <origin xyz="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="0.05" effort="10"/></joint>
</robot>
)";
  const RobotModel robot = RobotModel::from_urdf_string(gantry);
  auto task = std::make_shared<PositionTask>(robot, "tool");
  const double dt = 0.01, kappa = 20.0, h0 = -0.01, hdot_nom = 0.01, hdot_max = 0.05;
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(1, 0, 0), -h0, kappa, 0, "wall");  // x >= 0.01
  // The analysis: the first step with h >= 0 under the recurrence.
  int predicted = -1;
  {
    double h = h0;
    for (int k = 0; k < 1000 && predicted < 0; ++k) {
      if (h >= 0.0) predicted = k;
      h += dt * std::min(hdot_max, std::max(-kappa * h, hdot_nom));
    }
  }
  ASSERT_GT(predicted, 20);
  for (const InfeasibleResponse response : {InfeasibleResponse::LeastViolation, InfeasibleResponse::Stop}) {
    ControllerSettings cs = position_settings();
    cs.filter.dt = dt;
    cs.filter.infeasible = response;
    ASSERT_TRUE(cs.strict.enabled);
    SafeVelocityController c(robot, task, cs, {wall});
    ControllerOutput out = c.make_output();
    Eigen::VectorXd q = Eigen::VectorXd::Zero(2);
    const Eigen::Vector3d u_nom(hdot_nom, 0.0, 0.0);
    int left = -1, failed = 0;
    double h_model = h0;
    for (int k = 0; k < predicted + 10; ++k) {
      const Status st = c.step_nominal(q, u_nom, out);
      if (!is_success(st)) ++failed;
      const double h = out.filter.h(0);
      if (left < 0 && h >= 0.0) left = k;
      if (response == InfeasibleResponse::LeastViolation) {
        // One step of the recurrence from the previous h (the QP holds rates to its tolerance, 1e-9 relative).
        ASSERT_NEAR(h, h_model, 1e-10) << k;
        if (std::abs(-kappa * h - hdot_max) > 1e-9)  // away from the phase boundary, where rounding decides
          EXPECT_EQ(st, -kappa * h > hdot_max ? Status::Relaxed : Status::Solved) << k;
        EXPECT_GE(out.h_next(0), h) << k;  // h never falls
        h_model = h + dt * std::min(hdot_max, std::max(-kappa * h, hdot_nom));
      }
      q += dt * out.qdot;
    }
    if (response == InfeasibleResponse::LeastViolation) {
      EXPECT_EQ(failed, 0);
      EXPECT_EQ(left, predicted);
    } else {
      EXPECT_GT(failed, 0);  // Stop: Infeasible and q̇ = 0 while the wall asks more than the limits give
      EXPECT_EQ(left, -1);
    }
  }
}

// The strict step's settings are validated, and it excludes the sampled-data margin.
TEST(SafeVelocityController, StrictSettingsAreValidated) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  auto expect_refused = [&](ControllerSettings cs, const char* field) {
    try {
      SafeVelocityController c(robot, task, cs);
      ADD_FAILURE() << "accepted " << field;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  ControllerSettings cs = position_settings();
  cs.strict.max_iterations = kStrictMaxIterations + 1;
  expect_refused(cs, "max_iterations");
  cs = position_settings();
  cs.strict.tracking_error = -1.0;
  expect_refused(cs, "tracking_error");
  cs = position_settings();
  cs.strict.tolerance = std::numeric_limits<double>::infinity();
  expect_refused(cs, "tolerance");
  cs = position_settings();
  cs.sampled_data.enabled = true;
  expect_refused(cs, "exclude each other");
  cs = position_settings();
  cs.filter.dt = 0.0;
  expect_refused(cs, "dt > 0");
  // A tracking-error bound beside κΔt > 0.5 is warned about.
  cs = position_settings();
  cs.strict.tracking_error = 0.01;
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(-1, 0, 0), -0.62, 80.0, 0, "fast_wall");
  SafeVelocityController c(robot, task, cs, {wall});
  ASSERT_EQ(c.warnings().size(), 1u);
  EXPECT_NE(c.warnings()[0].find("fast_wall"), std::string::npos);
}

// ---- the filter's contract, kept by the controller ------------------------------------------------

namespace {
// A task barrier that always holds (h = z + 1 on the position task) and runs `hook` inside the step.
BarrierPtr hook_barrier(std::function<void()> hook) {
  return std::make_shared<GeneralInequality>(
      [hook](const Eigen::Ref<const Eigen::VectorXd>& x, GradientRef g) {
        if (hook) hook();
        g.setZero();
        g(2) = 1.0;
        return x(2) + 1.0;
      },
      3, 5.0, "hook");
}

void expect_invalidated(const ControllerOutput& out, Status status) {
  EXPECT_EQ(out.status, status);
  EXPECT_NE(std::string(out.reason), "");
  EXPECT_EQ(out.qdot.norm(), 0.0);
  EXPECT_TRUE(out.x.array().isNaN().all());
  EXPECT_TRUE(out.error.array().isNaN().all());
  EXPECT_TRUE(out.u_nom.array().isNaN().all());
  EXPECT_TRUE(out.J.array().isNaN().all());
  EXPECT_TRUE(out.h_next.array().isNaN().all());
  EXPECT_TRUE(out.configuration_h_next.array().isNaN().all());
  EXPECT_EQ(out.strict_margin.norm() + out.strict_configuration_margin.norm(), 0.0);
  EXPECT_EQ(out.strict_iterations + out.strict_predictions, 0);
  EXPECT_EQ(out.strict_scale, 0.0);
  EXPECT_EQ(out.max_abs_qdot, 0.0);
  EXPECT_EQ(out.warnings, 0u);
  const FilterOutput& f = out.filter;
  EXPECT_EQ(f.status, status);
  EXPECT_TRUE(f.h.array().isNaN().all());
  EXPECT_TRUE(f.configuration_h.array().isNaN().all());
  EXPECT_EQ(f.qdot.norm() + f.u.norm() + f.u_exec.norm() + f.hdot.norm() + f.configuration_hdot.norm(), 0.0);
  EXPECT_EQ(f.hdot_certified.norm() + f.configuration_hdot_certified.norm() + f.slack.norm(), 0.0);
  EXPECT_EQ(f.barrier_active.cwiseAbs().sum() + f.joint_limit_active.cwiseAbs().sum() +
                f.configuration_active.cwiseAbs().sum(),
            0);
  EXPECT_EQ(f.num_active, 0);
  EXPECT_EQ(f.iterations, 0);
  EXPECT_EQ(f.max_abs_qdot, 0.0);
  EXPECT_EQ(f.rank, -1);
}

std::vector<ConfigurationBarrierPtr> elbow_table(double kappa = 20.0) {
  return {std::make_shared<LinkSphereHalfSpace>(LinkSphere{0, 0.08}, Eigen::Vector3d::UnitZ(), 0.0, kappa, "table")};
}
std::vector<LinkPoint> elbow() { return {{"panda_link4", Eigen::Vector3d::Zero(), "elbow"}}; }
}  // namespace

// A barrier callback that steps (or resets) its own controller gets Busy, with an invalidated output and
// q̇ = 0, and the outer step is exactly the step without the re-entrant calls.
TEST(SafeVelocityController, ReentrantStepIsBusyAndTouchesOnlyItsOwnOutput) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  SafeVelocityController* self = nullptr;
  ControllerOutput inner;
  std::vector<Status> inner_status, reset_status;
  auto reenter = [&] {
    if (!self) return;
    inner_status.push_back(self->step(panda_q0(), Eigen::Vector3d(0.1, 0.2, 0.3), Eigen::Vector3d::Zero(), inner));
    reset_status.push_back(self->reset());
  };
  SafeVelocityController c(robot, task, position_settings(), {hook_barrier(reenter)}, elbow(), elbow_table());
  SafeVelocityController ref(robot, task, position_settings(), {hook_barrier({})}, elbow(), elbow_table());
  self = &c;
  inner = c.make_output();
  ControllerOutput out = c.make_output(), out_ref = ref.make_output();
  const Eigen::Vector3d xd(0.5, 0.1, 0.45), v(0.0, 0.02, 0.0);
  ASSERT_EQ(c.step(panda_q0(), xd, v, out), Status::Solved);
  ASSERT_EQ(ref.step(panda_q0(), xd, v, out_ref), Status::Solved);
  ASSERT_FALSE(inner_status.empty());
  for (Status s : inner_status) EXPECT_EQ(s, Status::Busy);
  for (Status s : reset_status) EXPECT_EQ(s, Status::Busy);
  expect_invalidated(inner, Status::Busy);
  EXPECT_NE(std::string(inner.reason).find("busy"), std::string::npos);
  EXPECT_EQ(out.qdot, out_ref.qdot);
  EXPECT_EQ(out.filter.h, out_ref.filter.h);
  EXPECT_EQ(c.reset(), Status::Solved);  // free again
}

// Two threads stepping one controller: every step is Busy (q̇ = 0) or exactly the step of a controller
// of its own.
TEST(SafeVelocityController, ConcurrentStepsAreBusyOrExact) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(-1, 0, 0), -0.62, 20.0, 0, "wall");
  SafeVelocityController shared(robot, task, position_settings(), {wall}, elbow(), elbow_table());
  constexpr int kSteps = 600;
  std::atomic<int> busy{0}, exact{0}, wrong{0}, ready{0};
  auto worker = [&](int t) {
    SafeVelocityController mine(robot, task, position_settings(), {wall}, elbow(), elbow_table());
    ControllerOutput a = shared.make_output(), b = mine.make_output();
    std::mt19937_64 rng(11 + t);
    ++ready;
    while (ready.load() < 2) std::this_thread::yield();  // both threads step at once
    for (int k = 0; k < kSteps; ++k) {
      const Eigen::VectorXd q = panda_q0() + 0.2 * rangeguard_test::random_vector(rng, 7);
      const Eigen::Vector3d xd(0.5, 0.1 * t, 0.45), v = Eigen::Vector3d::Zero();
      const Status sa = shared.step(q, xd, v, a);
      mine.step(q, xd, v, b);
      if (sa == Status::Busy) {
        ++busy;
        if (a.qdot.norm() != 0.0 || a.filter.status != Status::Busy) ++wrong;
      } else if (sa == b.status && (a.qdot - b.qdot).norm() <= 1e-10 * (1.0 + b.qdot.norm()) &&
                 (a.filter.h - b.filter.h).norm() <= 1e-12) {
        ++exact;
      } else {
        ++wrong;
      }
    }
  };
  std::thread t1(worker, 0), t2(worker, 1);
  t1.join();
  t2.join();
  EXPECT_EQ(wrong.load(), 0);
  EXPECT_EQ(busy + exact, 2 * kSteps);
  EXPECT_GT(exact.load(), 0);
  // How often the steps overlapped depends on the machine; the re-entrant test above is the deterministic one.
  std::printf("[ concurrent ] %d of %d steps Busy\n", busy.load(), 2 * kSteps);
}

// A step that fails before the filter's result (NaN q, wrong sizes, NaN x_d) after a Solved step into the
// same output leaves nothing of the earlier step: every field is invalidated.
TEST(SafeVelocityController, FailedStepInvalidatesEveryOutputField) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(-1, 0, 0), -0.62, 20.0, 0, "wall");
  SafeVelocityController c(robot, task, position_settings(), {wall}, elbow(), elbow_table());
  ControllerOutput out = c.make_output();
  const Eigen::Vector3d xd(0.5, 0.1, 0.45), v = Eigen::Vector3d::Zero();
  Eigen::VectorXd qn = panda_q0();
  qn(2) = std::nan("");
  for (int which = 0; which < 4; ++which) {
    ASSERT_EQ(c.step(panda_q0(), xd, v, out), Status::Solved);
    ASSERT_EQ(out.filter.status, Status::Solved);
    ASSERT_GT(out.qdot.norm(), 0.0);
    Status s = Status::Solved;
    if (which == 0) s = c.step(qn, xd, v, out);
    if (which == 1) s = c.step(panda_q0().head(6), xd, v, out);
    if (which == 2) s = c.step(panda_q0(), Eigen::Vector3d(0, std::nan(""), 0), v, out);
    if (which == 3) s = c.step_nominal(qn, v, out);
    EXPECT_EQ(s, Status::InvalidInput);
    expect_invalidated(out, Status::InvalidInput);
  }
  c.step(panda_q0().head(6), xd, v, out);
  EXPECT_EQ(out.filter.input_error, InputError::ConfigurationSize);
}

// ‖K e‖ formed without squaring K e: K = 1e160 with saturation 0.5 gives ‖u_nom‖ = 0.5 along e (it was
// (K e_i)² = inf, so u_nom = 0).
TEST(SafeVelocityController, HugeGainIsSaturatedAlongTheError) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  for (double gain : {1e160, 1e300, 1.0}) {
    SafeVelocityController c(robot, task, position_settings(gain, 0.5));
    ControllerOutput out = c.make_output();
    ASSERT_TRUE(is_success(c.step(panda_q0(), Eigen::Vector3d(0.5, 0.1, 0.45), Eigen::Vector3d::Zero(), out)));
    ASSERT_TRUE(out.u_nom.allFinite());
    const double e = out.error.norm();
    if (gain * e > 0.5) {
      EXPECT_NEAR(out.u_nom.norm(), 0.5, 1e-14);
      EXPECT_LE((out.u_nom / 0.5 - out.error / e).norm(), 1e-14);
    } else {
      EXPECT_LE((out.u_nom - gain * out.error).norm(), 1e-15);
    }
  }
}

// allow_kappa_above_sample_bound is honoured for configuration barriers as for task barriers, and both
// are refused without it with the same message.
TEST(SafeVelocityController, OneKappaRuleForTaskAndConfigurationBarriers) {
  const RobotModel robot = load_panda();
  auto task = std::make_shared<PositionTask>(robot, "panda_grasptarget");
  auto fast_wall = std::make_shared<HalfSpace>(Eigen::Vector3d(-1, 0, 0), -0.62, 150.0, 0, "fast_wall");
  ControllerSettings cs = position_settings();  // dt = 0.01: 1/dt = 100
  EXPECT_INVALID(SafeVelocityController(robot, task, cs, {fast_wall}), "allow_kappa_above_sample_bound");
  EXPECT_INVALID(SafeVelocityController(robot, task, cs, {}, elbow(), elbow_table(150.0)),
                 "allow_kappa_above_sample_bound");
  EXPECT_NO_THROW(SafeVelocityController(robot, task, cs, {}, elbow(), elbow_table(100.0)));
  cs.filter.allow_kappa_above_sample_bound = true;
  SafeVelocityController a(robot, task, cs, {fast_wall});
  SafeVelocityController b(robot, task, cs, {}, elbow(), elbow_table(150.0));
  ControllerOutput oa = a.make_output(), ob = b.make_output();
  const Eigen::Vector3d xd(0.5, 0.1, 0.45), v = Eigen::Vector3d::Zero();
  EXPECT_TRUE(is_success(a.step(panda_q0(), xd, v, oa)));
  EXPECT_TRUE(is_success(b.step(panda_q0(), xd, v, ob)));
  EXPECT_INVALID(ConfigurationBarrierSet(elbow_table(150.0), 7, 1, 0.01), "allow_kappa_above_sample_bound");
  EXPECT_NO_THROW(ConfigurationBarrierSet(elbow_table(150.0), 7, 1, 0.01, true));
}

// Tasks (rangeguard/robot/tasks.hpp): finite-difference checks of every task Jacobian, the task
// errors, the stacked task's offsets and blocks, twist_to_rate, constructor and per-step errors,
// allocation-free evaluation.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <random>

#include "rangeguard/robot/tasks.hpp"
#include "robot_test_support.hpp"

using namespace rangeguard;
using namespace rangeguard::robot;
using rangeguard_test::numeric_jacobian;

namespace {

Eigen::VectorXd task_value(const Task& t, const RobotModel& r, RobotData& d, const Eigen::VectorXd& q) {
  EXPECT_EQ(r.update(d, q), Status::Solved);
  Eigen::VectorXd x(t.dim());
  Eigen::MatrixXd J(t.dim(), r.nq());
  EXPECT_EQ(t.evaluate(r, d, x, J), Status::Solved);
  return x;
}

Eigen::Matrix3d frame_rotation(const RobotModel& r, RobotData& d, const std::string& frame, const Eigen::VectorXd& q) {
  EXPECT_EQ(r.update(d, q), Status::Solved);
  Eigen::Matrix3d R;
  Eigen::Vector3d p;
  EXPECT_EQ(r.frame_pose(d, r.frame_id(frame), R, p), Status::Solved);
  return R;
}

struct PandaTasks {
  RobotModel robot = rangeguard_test::load_panda();
  RobotData data = robot.make_data();
  Eigen::VectorXd q0;
  std::shared_ptr<PoseTask> ee;
  std::shared_ptr<PositionTask> l4;
  std::shared_ptr<StackedTask> stack;
  PandaTasks() {
    q0.resize(7);
    q0 << 0.1, -0.4, 0.2, -2.0, 0.1, 1.7, 0.6;
    ee = std::make_shared<PoseTask>(robot, "panda_grasptarget", frame_rotation(robot, data, "panda_grasptarget", q0), "ee");
    l4 = std::make_shared<PositionTask>(robot, "panda_link4", "link4");
    stack = std::make_shared<StackedTask>(std::vector<TaskPtr>{ee, l4}, "S3");
  }
};

}  // namespace

TEST(Tasks, JacobiansMatchFiniteDifferences) {
  PandaTasks p;
  std::mt19937_64 rng(rangeguard_test::seed());
  std::normal_distribution<double> g(0.0, 0.3);
  for (int t = 0; t < rangeguard_test::count(5); ++t) {
    Eigen::VectorXd q = p.q0;
    for (int i = 0; i < 7; ++i) q(i) += g(rng);  // near q0: ‖φ‖ well below π
    for (const Task* task : {static_cast<const Task*>(p.ee.get()), static_cast<const Task*>(p.l4.get()),
                             static_cast<const Task*>(p.stack.get())}) {
      ASSERT_EQ(p.robot.update(p.data, q), Status::Solved);
      Eigen::VectorXd x(task->dim());
      Eigen::MatrixXd J(task->dim(), 7);
      ASSERT_EQ(task->evaluate(p.robot, p.data, x, J), Status::Solved);
      const Eigen::MatrixXd fd =
          numeric_jacobian([&](const Eigen::VectorXd& qq) { return task_value(*task, p.robot, p.data, qq); }, q);
      EXPECT_LE((J - fd).cwiseAbs().maxCoeff(), 1e-7) << task->name() << "\n" << J << "\n\n" << fd;
    }
  }
  // A pose task with the identity reference on the toy arm (prismatic joint, fixed tool joint).
  const RobotModel toy = RobotModel::from_urdf_string(rangeguard_test::kToyUrdf);
  RobotData td = toy.make_data();
  PoseTask tool(toy, "tool");
  for (int t = 0; t < 3; ++t) {
    const Eigen::VectorXd q = rangeguard_test::random_q(toy, rng);
    ASSERT_EQ(toy.update(td, q), Status::Solved);
    Eigen::VectorXd x(6);
    Eigen::MatrixXd J(6, toy.nq());
    ASSERT_EQ(tool.evaluate(toy, td, x, J), Status::Solved);
    ASSERT_LT(x.tail<3>().norm(), 2.8);
    const Eigen::MatrixXd fd = numeric_jacobian([&](const Eigen::VectorXd& qq) { return task_value(tool, toy, td, qq); }, q);
    EXPECT_LE((J - fd).cwiseAbs().maxCoeff(), 1e-6);
  }
}

TEST(Tasks, ValuesStackingAndBlocks) {
  PandaTasks p;
  ASSERT_EQ(p.robot.update(p.data, p.q0), Status::Solved);
  Eigen::VectorXd x(9), xe(6), xl(3);
  Eigen::MatrixXd J(9, 7), Je(6, 7), Jl(3, 7), J6(6, 7);
  ASSERT_EQ(p.stack->evaluate(p.robot, p.data, x, J), Status::Solved);
  ASSERT_EQ(p.ee->evaluate(p.robot, p.data, xe, Je), Status::Solved);
  ASSERT_EQ(p.l4->evaluate(p.robot, p.data, xl, Jl), Status::Solved);
  EXPECT_EQ(x.head(6), xe);
  EXPECT_EQ(x.tail(3), xl);
  EXPECT_EQ(J.topRows(6), Je);
  EXPECT_EQ(J.bottomRows(3), Jl);
  EXPECT_LE(xe.tail<3>().norm(), 1e-12);  // R_ref = R(q0)
  Eigen::Matrix3d R;
  Eigen::Vector3d pos;
  ASSERT_EQ(p.robot.frame_pose(p.data, p.robot.frame_id("panda_link4"), R, pos), Status::Solved);
  EXPECT_EQ(xl, pos);
  ASSERT_EQ(p.robot.frame_jacobian(p.data, p.robot.frame_id("panda_link4"), ReferenceFrame::LocalWorldAligned, J6),
            Status::Solved);
  EXPECT_EQ(Jl, J6.topRows(3));
  EXPECT_EQ(p.stack->dim(), 9);
  EXPECT_EQ(p.stack->offset("link4"), 6);
  EXPECT_EQ(p.stack->offset("ee", "orientation"), 3);
  EXPECT_EQ(p.stack->offset("link4", "position"), 6);
  const auto blocks = p.stack->blocks();
  ASSERT_EQ(blocks.size(), 3u);
  EXPECT_EQ(blocks[2].name, "link4.position");
  EXPECT_EQ(blocks[2].offset, 6);
  EXPECT_EQ(p.ee->name(), "ee");
  EXPECT_EQ(PositionTask(p.robot, "panda_link4").name(), "panda_link4");  // default name = frame
}

TEST(Tasks, ErrorsAndRates) {
  PandaTasks p;
  std::mt19937_64 rng(rangeguard_test::seed() + 7);
  std::normal_distribution<double> g(0.0, 0.4);
  for (int t = 0; t < 10; ++t) {
    Eigen::Matrix<double, 6, 1> x, xd;
    for (int i = 0; i < 6; ++i) {
      x(i) = g(rng);
      xd(i) = g(rng);
    }
    Eigen::VectorXd e(6);
    ASSERT_EQ(p.ee->error(xd, x, e), Status::Solved);
    EXPECT_LE((e.head<3>() - (xd.head<3>() - x.head<3>())).cwiseAbs().maxCoeff(), 1e-15);
    // The body error rotates R onto R_d: R exp(log(Rᵀ R_d)) = R_d, and e maps it into coordinates.
    const Eigen::Vector3d eb = p.ee->rotation_error(xd, x);
    EXPECT_LE((p.ee->rotation(x) * se3::exp_so3(eb) - p.ee->rotation(xd)).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LE((e.tail<3>() - se3::right_jacobian_inverse_so3(x.tail<3>()) * eb).cwiseAbs().maxCoeff(), 1e-14);
    // Small errors: e ≈ x_d − x to second order.
    const Eigen::Matrix<double, 6, 1> dx = 1e-5 * (xd - x);
    ASSERT_EQ(p.ee->error(x + dx, x, e), Status::Solved);
    EXPECT_LE((e - dx).norm(), 1e-9);
    // Coordinates round trip.
    const Eigen::Matrix<double, 6, 1> back = p.ee->coordinates(x.head<3>(), p.ee->rotation(x));
    EXPECT_LE((back - x).cwiseAbs().maxCoeff(), 1e-12);
  }
  // twist_to_rate(J6 q̇) = J q̇ (the pose Jacobian maps joint rates the same way).
  ASSERT_EQ(p.robot.update(p.data, p.q0 + Eigen::VectorXd::Constant(7, 0.2)), Status::Solved);
  Eigen::VectorXd x(6), qd = Eigen::VectorXd::LinSpaced(7, -0.5, 0.7);
  Eigen::MatrixXd J(6, 7), J6(6, 7);
  ASSERT_EQ(p.ee->evaluate(p.robot, p.data, x, J), Status::Solved);
  ASSERT_EQ(p.robot.frame_jacobian(p.data, p.ee->frame_id(), ReferenceFrame::LocalWorldAligned, J6), Status::Solved);
  const Eigen::VectorXd tw = J6 * qd;
  EXPECT_LE((p.ee->twist_to_rate(x, tw.head<3>(), tw.tail<3>()) - J * qd).cwiseAbs().maxCoeff(), 1e-13);
  // Stacked error = block errors; Euclidean blocks are x_d − x.
  Eigen::VectorXd xs = Eigen::VectorXd::LinSpaced(9, 0.0, 0.8), xds = Eigen::VectorXd::LinSpaced(9, 0.1, -0.5), es(9), e6(6);
  ASSERT_EQ(p.stack->error(xds, xs, es), Status::Solved);
  ASSERT_EQ(p.ee->error(xds.head(6), xs.head(6), e6), Status::Solved);
  EXPECT_EQ(es.head(6), e6);
  EXPECT_EQ(es.tail(3), xds.tail(3) - xs.tail(3));
}

TEST(Tasks, ConstructorArgumentsAreValidated) {
  PandaTasks p;
  const RobotModel toy = RobotModel::from_urdf_string(rangeguard_test::kToyUrdf);
  EXPECT_INVALID_ARG_WITH(PositionTask(p.robot, "nope"), "frame 'nope' is not in robot");
  EXPECT_INVALID_ARG_WITH(PoseTask(p.robot, "nope"), "frames: [");
  EXPECT_INVALID_ARG_WITH(PoseTask(p.robot, "panda_hand", 2.0 * Eigen::Matrix3d::Identity()), "rotation matrix");
  EXPECT_INVALID_ARG_WITH(PoseTask(p.robot, "panda_hand", -Eigen::Matrix3d::Identity()), "det R = +1");
  Eigen::Matrix3d nanR = Eigen::Matrix3d::Identity();
  nanR(0, 1) = std::nan("");
  EXPECT_INVALID_ARG_WITH(PoseTask(p.robot, "panda_hand", nanR), "rotation matrix");
  EXPECT_INVALID_ARG_WITH(StackedTask({}), "at least one task");
  EXPECT_INVALID_ARG_WITH(StackedTask({p.ee, nullptr}), "is null");
  EXPECT_INVALID_ARG_WITH(StackedTask({p.ee, p.ee}), "unique");
  EXPECT_INVALID_ARG_WITH(StackedTask({p.ee, std::make_shared<PositionTask>(toy, "tool")}), "another robot model");
  EXPECT_INVALID_ARG_WITH(p.stack->offset("nope"), "tasks: ['ee', 'link4']");
  EXPECT_INVALID_ARG_WITH(p.stack->offset("ee", "velocity"), "blocks: ['position', 'orientation']");
}

TEST(Tasks, PerStepCallsRejectBadInputAndAllocateNothing) {
  PandaTasks p;
  const RobotModel other = rangeguard_test::load_panda();  // same URDF, another model
  RobotData od = other.make_data();
  RobotData fresh = p.robot.make_data();
  Eigen::VectorXd x(9), xbad(8), e(9);
  Eigen::MatrixXd J(9, 7), Jbad(9, 6);
  EXPECT_EQ(p.stack->evaluate(p.robot, fresh, x, J), Status::InvalidInput);  // data never updated
  ASSERT_EQ(other.update(od, p.q0), Status::Solved);
  EXPECT_EQ(p.stack->evaluate(other, od, x, J), Status::InvalidInput);       // another model
  EXPECT_EQ(p.stack->evaluate(p.robot, od, x, J), Status::InvalidInput);     // data of another model
  ASSERT_EQ(p.robot.update(p.data, p.q0), Status::Solved);
  EXPECT_EQ(p.stack->evaluate(p.robot, p.data, xbad, J), Status::InvalidInput);
  EXPECT_EQ(p.stack->evaluate(p.robot, p.data, x, Jbad), Status::InvalidInput);
  EXPECT_EQ(p.stack->error(x, xbad, e), Status::InvalidInput);
  EXPECT_EQ(p.l4->error(x.head(3), x.head(2), e.head(3)), Status::InvalidInput);

  std::vector<Eigen::VectorXd> qs;
  for (int i = 0; i < 32; ++i) qs.push_back(p.q0 + 0.01 * i * Eigen::VectorXd::Ones(7));
  Eigen::VectorXd xd = Eigen::VectorXd::Zero(9), q_act(7), qdot(7);
  Eigen::MatrixXd Ja(9, 7);
  const JointSelection sel(7, {2, 4});
  Eigen::MatrixXd Jr(9, 5);
  Eigen::VectorXd qa(5);
  {
    rangeguard_test::AllocationCounter counter;
    for (const auto& q : qs) {
      ASSERT_EQ(p.robot.update(p.data, q), Status::Solved);
      ASSERT_EQ(p.stack->evaluate(p.robot, p.data, x, J), Status::Solved);
      ASSERT_EQ(p.stack->error(xd, x, e), Status::Solved);
      ASSERT_EQ(sel.reduce(J, Jr), Status::Solved);
      ASSERT_EQ(sel.select(q, qa), Status::Solved);
      ASSERT_EQ(sel.expand(qa, qdot), Status::Solved);
    }
    EXPECT_EQ(counter.count(), 0);
  }
  EXPECT_EQ(qdot(2), 0.0);
  EXPECT_EQ(qdot(4), 0.0);
  EXPECT_EQ(qdot(3), qs.back()(3));
}

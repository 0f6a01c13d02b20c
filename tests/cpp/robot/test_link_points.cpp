// Link points (rangeguard/robot/link_points.hpp) and the configuration barriers evaluated through
// the real Panda kinematics with two locked joints: finite-difference checks of every ∂h/∂q over
// the active joints, constructor errors, allocation-free evaluation.
#include <gtest/gtest.h>

#include <memory>
#include <random>

#include "rangeguard/robot/link_points.hpp"
#include "robot_test_support.hpp"

using namespace rangeguard;
using namespace rangeguard::robot;
using rangeguard_test::numeric_jacobian;

namespace {

struct PandaBarriers {
  RobotModel robot;
  RobotData data;
  LinkPoints points;
  ConfigurationBarrierSet barriers;
  Eigen::VectorXd q_locked;  // the full controlled q whose locked entries stay fixed

  static RobotModel make_robot() {
    RobotModelSettings s = rangeguard_test::panda_settings();
    s.locked_joints = {"panda_joint3", "panda_joint5"};
    return rangeguard_test::load_panda(s);
  }
  static std::vector<LinkPoint> make_points() {
    return {{"panda_link3", Eigen::Vector3d(0, 0, 0.05), "elbow"},
            {"panda_link5", Eigen::Vector3d(0, 0.05, -0.1), "forearm"},
            {"panda_hand", Eigen::Vector3d::Zero(), "hand"},
            {"panda_link1", Eigen::Vector3d(0, 0, -0.1), ""}};
  }
  static std::vector<ConfigurationBarrierPtr> make_barriers(const RobotModel& r, const LinkPoints& lp) {
    const int elbow = lp.index("elbow"), forearm = lp.index("forearm"), hand = lp.index("hand");
    return {make_joint_position_limits(r, 0.05, 10.0),
            std::make_shared<LinkSphereObstacle>(LinkSphere{hand, 0.06}, Eigen::Vector3d(0.6, 0.2, 0.3), 0.1, 10.0),
            std::make_shared<LinkSphereHalfSpace>(LinkSphere{elbow, 0.08}, Eigen::Vector3d(0, 0, 1), 0.0, 10.0),
            std::make_shared<LinkSphereBox>(LinkSphere{forearm, 0.07}, Eigen::Vector3d(0.5, -0.3, 0.1),
                                            se3::exp_so3(Eigen::Vector3d(0.1, 0.2, 0.3)), Eigen::Vector3d(0.2, 0.1, 0.1), 10.0),
            std::make_shared<LinkSpherePair>(LinkSphere{hand, 0.06}, LinkSphere{3, 0.1}, 10.0)};
  }
  PandaBarriers()
      : robot(make_robot()),
        data(robot.make_data()),
        points(robot, make_points()),
        barriers(make_barriers(robot, points), robot.n_active(), points.size(), 0.005) {}

  /// h and ∂h/∂q_active at the active coordinates qa (locked joints at q_locked).
  void eval(const Eigen::VectorXd& qa, Eigen::VectorXd& h, Eigen::MatrixXd& dh) {
    Eigen::VectorXd q = q_locked;
    const auto& act = robot.joint_selection().active();
    for (std::size_t k = 0; k < act.size(); ++k) q(act[k]) = qa(static_cast<Eigen::Index>(k));
    Eigen::Matrix3Xd pts(3, points.size());
    Eigen::MatrixXd Jp(3 * points.size(), robot.n_active());
    h.resize(barriers.num_rows());
    dh.resize(barriers.num_rows(), robot.n_active());
    ASSERT_EQ(robot.update(data, q), Status::Solved);
    ASSERT_EQ(points.evaluate(robot, data, pts, Jp), Status::Solved);
    ASSERT_TRUE(barriers.evaluate(qa, pts, Jp, h, dh));
  }
};

}  // namespace

TEST(LinkPoints, BarrierGradientsMatchFiniteDifferencesThroughThePanda) {
  PandaBarriers s;
  ASSERT_EQ(s.robot.n_active(), 5);
  ASSERT_EQ(s.barriers.num_rows(), 2 * 5 + 4);
  std::mt19937_64 rng(rangeguard_test::seed());
  for (int t = 0; t < rangeguard_test::count(10); ++t) {
    s.q_locked = rangeguard_test::random_q(s.robot, rng);
    Eigen::VectorXd qa(5);
    ASSERT_EQ(s.robot.joint_selection().select(s.q_locked, qa), Status::Solved);
    Eigen::VectorXd h;
    Eigen::MatrixXd dh;
    s.eval(qa, h, dh);
    const Eigen::MatrixXd fd = numeric_jacobian(
        [&](const Eigen::VectorXd& x) {
          Eigen::VectorXd hx;
          Eigen::MatrixXd dx;
          s.eval(x, hx, dx);
          return hx;
        },
        qa);
    EXPECT_LE((dh - fd).cwiseAbs().maxCoeff(), 1e-7) << "analytic\n" << dh << "\nfd\n" << fd;
  }
}

TEST(LinkPoints, PositionsAndJacobiansAreThoseOfTheRobot) {
  PandaBarriers s;
  s.q_locked = s.robot.neutral();
  ASSERT_EQ(s.robot.update(s.data, s.q_locked), Status::Solved);
  Eigen::Matrix3Xd pts(3, s.points.size());
  Eigen::MatrixXd Jp(3 * s.points.size(), 5), Jref(3, 5);
  ASSERT_EQ(s.points.evaluate(s.robot, s.data, pts, Jp), Status::Solved);
  Eigen::Vector3d p;
  ASSERT_EQ(s.robot.point_jacobian(s.data, s.robot.frame_id("panda_link5"), Eigen::Vector3d(0, 0.05, -0.1), p, Jref, true),
            Status::Solved);
  EXPECT_EQ(pts.col(1), p);
  EXPECT_EQ(Jp.middleRows(3, 3), Jref);
  EXPECT_EQ(s.points.points()[3].name, "panda_link1:3");  // default name
  // Joint limits of the active joints from the URDF.
  const auto lim = make_joint_position_limits(s.robot, 0.05, 10.0);
  EXPECT_EQ(lim->lower()(2), s.robot.lower_limits()(3));  // active index 2 = panda_joint4
  EXPECT_EQ(lim->upper()(4), s.robot.upper_limits()(6));
}

TEST(LinkPoints, ConstructorArgumentsAreValidated) {
  const RobotModel r = rangeguard_test::load_panda();
  EXPECT_INVALID_ARG_WITH(LinkPoints(r, {{"nope", Eigen::Vector3d::Zero(), "a"}}), "frame 'nope' is not in robot");
  EXPECT_INVALID_ARG_WITH(LinkPoints(r, {{"panda_hand", Eigen::Vector3d(std::nan(""), 0, 0), "a"}}), "offset must be finite");
  EXPECT_INVALID_ARG_WITH(LinkPoints(r, {{"panda_hand", Eigen::Vector3d::Zero(), "a"}, {"panda_link1", Eigen::Vector3d::Zero(), "a"}}),
                          "used twice");
  const LinkPoints lp(r, {{"panda_hand", Eigen::Vector3d::Zero(), "a"}});
  EXPECT_INVALID_ARG_WITH(lp.index("b"), "link points: ['a']");
  EXPECT_INVALID_ARG_WITH(make_joint_position_limits(r, 10.0, 1.0), "lower + margin < upper - margin");
  EXPECT_INVALID_ARG_WITH(make_joint_position_limits(r, 0.0, -1.0), "kappa");
  // Per step: sizes and the model.
  RobotData d = r.make_data();
  ASSERT_EQ(r.update(d, r.neutral()), Status::Solved);
  Eigen::Matrix3Xd pts(3, 1), pts2(3, 2);
  Eigen::MatrixXd J(3, 7), J6(3, 6);
  EXPECT_EQ(lp.evaluate(r, d, pts, J), Status::Solved);
  EXPECT_EQ(lp.evaluate(r, d, pts2, J), Status::InvalidInput);
  EXPECT_EQ(lp.evaluate(r, d, pts, J6), Status::InvalidInput);
  const RobotModel other = rangeguard_test::load_panda();
  EXPECT_EQ(lp.evaluate(other, d, pts, J), Status::InvalidInput);
}

TEST(LinkPoints, StepIsAllocationFree) {
  PandaBarriers s;
  s.q_locked = s.robot.neutral();
  Eigen::Matrix3Xd pts(3, s.points.size());
  Eigen::MatrixXd Jp(3 * s.points.size(), 5), dh(s.barriers.num_rows(), 5), A(s.barriers.num_rows(), 6);
  Eigen::VectorXd qa(5), h(s.barriers.num_rows()), b(s.barriers.num_rows());
  const Eigen::MatrixXd map = Eigen::MatrixXd::Ones(5, 6);
  rangeguard_test::AllocationCounter counter;
  for (int rep = 0; rep < 50; ++rep) {
    s.q_locked(0) = 0.01 * rep;
    ASSERT_EQ(s.robot.update(s.data, s.q_locked), Status::Solved);
    ASSERT_EQ(s.points.evaluate(s.robot, s.data, pts, Jp), Status::Solved);
    ASSERT_EQ(s.robot.joint_selection().select(s.q_locked, qa), Status::Solved);
    ASSERT_TRUE(s.barriers.evaluate(qa, pts, Jp, h, dh));
    ASSERT_TRUE(s.barriers.constraint_rows(dh, h, map, A, b));
  }
  EXPECT_EQ(counter.count(), 0);
}

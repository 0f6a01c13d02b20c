// RobotModel / RobotData (rangeguard/robot/robot_model.hpp): URDF from a file and a string,
// controlled / fixed / locked joints, URDF limits, every constructor argument's errors, per-step
// errors, finite-difference checks of every Jacobian, allocation-free steps and their time.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <limits>
#include <optional>
#include <random>
#include <vector>

#include <Eigen/Geometry>  // cross

#include <pinocchio/algorithm/frames.hpp>

#include "rangeguard/robot/pinocchio_access.hpp"
#include "rangeguard/robot/robot_model.hpp"
#include "robot_test_support.hpp"

using namespace rangeguard;
using namespace rangeguard::robot;
using rangeguard_test::kToyUrdf;
using rangeguard_test::numeric_jacobian;

namespace {

Eigen::Vector3d position(const RobotModel& r, RobotData& d, int frame, const Eigen::VectorXd& q) {
  EXPECT_EQ(r.update(d, q), Status::Solved);
  Eigen::Matrix3d R;
  Eigen::Vector3d p;
  EXPECT_EQ(r.frame_pose(d, frame, R, p), Status::Solved);
  return p;
}

Eigen::Matrix3d rotation(const RobotModel& r, RobotData& d, int frame, const Eigen::VectorXd& q) {
  EXPECT_EQ(r.update(d, q), Status::Solved);
  Eigen::Matrix3d R;
  Eigen::Vector3d p;
  EXPECT_EQ(r.frame_pose(d, frame, R, p), Status::Solved);
  return R;
}

/// World angular-velocity Jacobian by central differences: log(R(q+) R(q−)ᵀ) / 2ε.
Eigen::MatrixXd numeric_angular_jacobian(const RobotModel& r, RobotData& d, int frame, const Eigen::VectorXd& q,
                                         double eps = 1e-6) {
  Eigen::MatrixXd J(3, q.size());
  for (Eigen::Index i = 0; i < q.size(); ++i) {
    Eigen::VectorXd qp = q, qm = q;
    qp(i) += eps;
    qm(i) -= eps;
    J.col(i) = se3::log_so3(rotation(r, d, frame, qp) * rotation(r, d, frame, qm).transpose()) / (2 * eps);
  }
  return J;
}

void check_jacobians(const RobotModel& r, const std::vector<std::string>& frames, int trials, std::uint64_t seed) {
  RobotData d = r.make_data();
  std::mt19937_64 rng(seed);
  for (int t = 0; t < trials; ++t) {
    const Eigen::VectorXd q = rangeguard_test::random_q(r, rng);
    for (const auto& name : frames) {
      const int f = r.frame_id(name);
      const Eigen::MatrixXd Jv = numeric_jacobian([&](const Eigen::VectorXd& x) -> Eigen::VectorXd { return position(r, d, f, x); }, q);
      const Eigen::MatrixXd Jw = numeric_angular_jacobian(r, d, f, q);
      ASSERT_EQ(r.update(d, q), Status::Solved);
      Eigen::Matrix3d R;
      Eigen::Vector3d p;
      ASSERT_EQ(r.frame_pose(d, f, R, p), Status::Solved);
      Eigen::MatrixXd J(6, r.nq()), JL(6, r.nq()), JW(6, r.nq());
      ASSERT_EQ(r.frame_jacobian(d, f, ReferenceFrame::LocalWorldAligned, J), Status::Solved);
      ASSERT_EQ(r.frame_jacobian(d, f, ReferenceFrame::Local, JL), Status::Solved);
      ASSERT_EQ(r.frame_jacobian(d, f, ReferenceFrame::World, JW), Status::Solved);
      EXPECT_LE((J.topRows(3) - Jv).cwiseAbs().maxCoeff(), 1e-7) << name;
      EXPECT_LE((J.bottomRows(3) - Jw).cwiseAbs().maxCoeff(), 1e-7) << name;
      // LOCAL = frame axes; WORLD = velocity of the point at the world origin: ṗ − ω × p.
      EXPECT_LE((JL.topRows(3) - R.transpose() * J.topRows(3)).cwiseAbs().maxCoeff(), 1e-12) << name;
      EXPECT_LE((JL.bottomRows(3) - R.transpose() * J.bottomRows(3)).cwiseAbs().maxCoeff(), 1e-12) << name;
      for (int c = 0; c < r.nq(); ++c) {
        const Eigen::Vector3d w = J.col(c).tail<3>();
        EXPECT_LE((JW.col(c).head<3>() - (J.col(c).head<3>() - w.cross(p))).cwiseAbs().maxCoeff(), 1e-12) << name;
      }
      EXPECT_LE((JW.bottomRows(3) - J.bottomRows(3)).cwiseAbs().maxCoeff(), 1e-12) << name;
      // A point fixed in the frame.
      const Eigen::Vector3d off(0.03, -0.05, 0.08);
      Eigen::Vector3d pp;
      Eigen::MatrixXd Jp(3, r.nq());
      ASSERT_EQ(r.point_jacobian(d, f, off, pp, Jp), Status::Solved);
      EXPECT_LE((pp - (p + R * off)).cwiseAbs().maxCoeff(), 1e-15);
      // Bit for bit Pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian moved to the point, v + ω × R off
      // (point_jacobian forms it from the world Jacobian without getFrameJacobian), and exactly 0 in
      // the columns of the joints that do not move the frame.
      for (int c = 0; c < r.nq(); ++c) {
        const Eigen::Vector3d v = J.col(c).head<3>(), w = J.col(c).tail<3>();
        const Eigen::Vector3d expected = v + w.cross(Eigen::Vector3d(R * off));
        for (int k = 0; k < 3; ++k) EXPECT_EQ(Jp(k, c), expected(k)) << name << " column " << c;
      }
      const Eigen::MatrixXd Jp_fd = numeric_jacobian(
          [&](const Eigen::VectorXd& x) -> Eigen::VectorXd {
            Eigen::Vector3d px;
            Eigen::MatrixXd Jx(3, r.nq());
            EXPECT_EQ(r.update(d, x), Status::Solved);
            EXPECT_EQ(r.point_jacobian(d, f, off, px, Jx), Status::Solved);
            return px;
          },
          q);
      EXPECT_LE((Jp - Jp_fd).cwiseAbs().maxCoeff(), 1e-7) << name;
    }
  }
}

}  // namespace

TEST(RobotModel, LoadsAUrdfStringWithEveryJointKind) {
  RobotModelSettings s;
  s.fixed_joint_positions = {{"finger_joint", 0.3}};
  s.joints = {"j2", "j1", "j3"};  // any order
  const RobotModel r = RobotModel::from_urdf_string(kToyUrdf, s, "toy");
  EXPECT_EQ(r.nq(), 3);
  EXPECT_EQ(r.full_nq(), 6);  // j1 j2 j3 finger (1 each) + continuous j4 (cos, sin)
  EXPECT_EQ(r.full_nv(), 5);
  EXPECT_EQ(r.joint_names(), (std::vector<std::string>{"j2", "j1", "j3"}));
  std::vector<std::string> movable = r.movable_joint_names();
  std::sort(movable.begin(), movable.end());
  EXPECT_EQ(movable, (std::vector<std::string>{"finger_joint", "j1", "j2", "j3"}));  // not the continuous j4
  EXPECT_TRUE(r.lower_limits().isApprox(Eigen::Vector3d(-1.5, -2.5, 0.0)));
  EXPECT_TRUE(r.upper_limits().isApprox(Eigen::Vector3d(1.7, 2.5, 0.3)));
  EXPECT_TRUE(r.velocity_limits().isApprox(Eigen::Vector3d(2.0, 1.5, 0.5)));
  EXPECT_EQ(r.joint_index("j1"), 1);
  EXPECT_TRUE(r.has_frame("tool"));
  EXPECT_FALSE(r.has_frame("nope"));
  EXPECT_EQ(r.source(), "toy");
  // Full configuration: the fixed finger at 0.3, the continuous joint at neutral (cos 1, sin 0).
  Eigen::VectorXd qf(r.full_nq()), q(3), back(3);
  q << 0.1, 0.2, 0.15;
  ASSERT_EQ(r.full_configuration(q, qf), Status::Solved);
  ASSERT_EQ(r.arm_configuration(qf, back), Status::Solved);
  EXPECT_EQ(back, q);
  EXPECT_NEAR(qf.sum(), 0.1 + 0.2 + 0.15 + 0.3 + 1.0, 1e-15);
  EXPECT_EQ(r.full_configuration(qf, qf), Status::InvalidInput);
  EXPECT_TRUE(r.neutral().isZero(0));
  // Jacobians of a mixed revolute/prismatic chain, through a fixed joint.
  check_jacobians(r, {"tool", "l4", "l2", "j3", "finger"}, 5, rangeguard_test::seed());
}

TEST(RobotModel, DefaultControlsEveryOneDofJointAndLockedJointsSplitTheColumns) {
  RobotModelSettings s;
  s.locked_joints = {"j2"};
  const RobotModel r = RobotModel::from_urdf_string(kToyUrdf, s);
  EXPECT_EQ(r.joint_names(), r.movable_joint_names());
  EXPECT_EQ(r.nq(), 4);
  EXPECT_EQ(r.n_active(), 3);
  const int j2 = r.joint_index("j2");
  EXPECT_EQ(r.joint_selection().locked(), std::vector<int>{j2});
  RobotData d = r.make_data();
  std::mt19937_64 rng(3);
  const Eigen::VectorXd q = rangeguard_test::random_q(r, rng);
  ASSERT_EQ(r.update(d, q), Status::Solved);
  EXPECT_EQ(d.q(), q);
  const int f = r.frame_id("tool");
  Eigen::MatrixXd J(6, 4), Ja(6, 3), Jr(6, 3), Jp(3, 4), Jpa(3, 3);
  Eigen::Vector3d p;
  ASSERT_EQ(r.frame_jacobian(d, f, ReferenceFrame::LocalWorldAligned, J), Status::Solved);
  ASSERT_EQ(r.frame_jacobian_active(d, f, ReferenceFrame::LocalWorldAligned, Ja), Status::Solved);
  ASSERT_EQ(r.joint_selection().reduce(J, Jr), Status::Solved);
  EXPECT_EQ(Ja, Jr);
  ASSERT_EQ(r.point_jacobian(d, f, Eigen::Vector3d(0.1, 0, 0), p, Jp), Status::Solved);
  ASSERT_EQ(r.point_jacobian(d, f, Eigen::Vector3d(0.1, 0, 0), p, Jpa, true), Status::Solved);
  Eigen::MatrixXd Jpr(3, 3);
  ASSERT_EQ(r.joint_selection().reduce(Jp, Jpr), Status::Solved);
  EXPECT_EQ(Jpa, Jpr);
  EXPECT_EQ(r.point_jacobian(d, f, Eigen::Vector3d::Zero(), p, Jpa), Status::InvalidInput);  // 3 cols, n = 4
  const JointSelection other = r.make_joint_selection({"j1", "j3"});
  EXPECT_EQ(other.n_active(), 2);
}

TEST(RobotModel, PybulletArmsLoadWithUrdfLimitsAndJacobiansMatchFiniteDifferences) {
  const RobotModel panda = rangeguard_test::load_panda();
  EXPECT_EQ(panda.nq(), 7);
  EXPECT_EQ(panda.full_nq(), 9);
  EXPECT_NEAR(panda.velocity_limits()(0), 2.175, 1e-12);
  EXPECT_NEAR(panda.velocity_limits()(6), 2.61, 1e-12);
  EXPECT_NEAR(panda.lower_limits()(3), -3.1416, 1e-12);  // pybullet_data's panda.urdf
  check_jacobians(panda, {"panda_link4", "panda_link7", "panda_hand", "panda_grasptarget"}, 3, rangeguard_test::seed());
  const RobotModel iiwa = rangeguard_test::load_iiwa();
  EXPECT_EQ(iiwa.nq(), 7);
  EXPECT_TRUE(iiwa.velocity_limits().isApprox(Eigen::VectorXd::Constant(7, 10.0)));
  check_jacobians(iiwa, {"lbr_iiwa_link_4", "lbr_iiwa_link_7"}, 3, rangeguard_test::seed() + 1);
  // Neutral inside the limits (clipped).
  for (const RobotModel* r : {&panda, &iiwa}) {
    const Eigen::VectorXd q0 = r->neutral();
    EXPECT_TRUE((q0.array() >= r->lower_limits().array()).all() && (q0.array() <= r->upper_limits().array()).all());
  }
}

// frame_jacobian and frame_jacobian_active: the controlled (or active) columns of Pinocchio's own
// getFrameJacobian, bit for bit, for every frame of the Panda (fingers fixed, joint 3 locked), the iiwa
// and the toy arm, in every reference frame (LOCAL_WORLD_ALIGNED is formed without getFrameJacobian).
TEST(RobotModel, FrameJacobiansAreBitForBitPinocchios) {
  RobotModelSettings locked = rangeguard_test::panda_settings();
  locked.locked_joints = {"panda_joint3"};
  const RobotModel models[] = {rangeguard_test::load_panda(locked), rangeguard_test::load_iiwa(),
                               RobotModel::from_urdf_string(kToyUrdf, {})};
  std::mt19937_64 rng(rangeguard_test::seed() + 77);
  int compared = 0;
  for (const RobotModel& r : models) {
    RobotData d = r.make_data();
    const pinocchio::Model& pm = pinocchio_model(r);
    const auto active = r.joint_selection().active();
    for (int trial = 0; trial < 3; ++trial) {
      ASSERT_EQ(r.update(d, rangeguard_test::random_q(r, rng)), Status::Solved);
      for (int f = 0; f < r.num_frames(); ++f) {
        for (const auto [ours, theirs] : {std::pair{ReferenceFrame::LocalWorldAligned, pinocchio::LOCAL_WORLD_ALIGNED},
                                         std::pair{ReferenceFrame::World, pinocchio::WORLD},
                                         std::pair{ReferenceFrame::Local, pinocchio::LOCAL}}) {
          Eigen::MatrixXd full = Eigen::MatrixXd::Zero(6, pm.nv), J(6, r.nq()), Ja(6, active.size());
          pinocchio::getFrameJacobian(pm, pinocchio_data(d), static_cast<pinocchio::FrameIndex>(f), theirs, full);
          ASSERT_EQ(r.frame_jacobian(d, f, ours, J), Status::Solved);
          ASSERT_EQ(r.frame_jacobian_active(d, f, ours, Ja), Status::Solved);
          for (int c = 0; c < r.nq(); ++c) {
            const int v = pm.idx_vs[pm.getJointId(r.joint_names()[static_cast<std::size_t>(c)])];
            for (int k = 0; k < 6; ++k) EXPECT_EQ(J(k, c), full(k, v)) << pm.frames[f].name << " column " << c;
          }
          for (std::size_t c = 0; c < active.size(); ++c)
            EXPECT_EQ(Ja.col(static_cast<Eigen::Index>(c)), J.col(active[c])) << pm.frames[f].name;
          ++compared;
        }
      }
    }
  }
  EXPECT_GT(compared, 3 * 3 * 20);
}

TEST(RobotModel, EveryConstructorArgumentIsValidated) {
  auto with = [](auto edit) {
    RobotModelSettings s;
    edit(s);
    return s;
  };
  // source
  EXPECT_INVALID_ARG_WITH(RobotModel::from_urdf_file("/does/not/exist.urdf"), "cannot be opened");
  EXPECT_INVALID_ARG_WITH(RobotModel::from_urdf_string("not xml at all"), "no <robot> element");
  EXPECT_INVALID_ARG_WITH(RobotModel::from_urdf_string("<robot name='x'><link name='a'/><joint name='j' type='revolute'>"
                                                       "<parent link='a'/><child link='missing'/></joint></robot>"),
                          "could not be parsed");
  EXPECT_INVALID_ARG_WITH(RobotModel::from_urdf_string("<robot name='x'><link name='a'/></robot>"), "no 1-DoF joint");
  // joints
  EXPECT_INVALID_ARG_WITH(RobotModel::from_urdf_string(kToyUrdf, with([](auto& s) { s.joints = {"j1", "nope"}; })),
                          "joint 'nope' is not in the model; movable joints: [");
  EXPECT_INVALID_ARG_WITH(RobotModel::from_urdf_string(kToyUrdf, with([](auto& s) { s.joints = {"j1", "j1"}; })),
                          "listed twice");
  EXPECT_INVALID_ARG_WITH(RobotModel::from_urdf_string(kToyUrdf, with([](auto& s) { s.joints = {"j4"}; })),
                          "only 1-DoF joints can be controlled");
  // fixed_joint_positions
  EXPECT_INVALID_ARG_WITH(
      RobotModel::from_urdf_string(kToyUrdf, with([](auto& s) { s.joints = {"j1"}; s.fixed_joint_positions = {{"nope", 0.0}}; })),
      "fixed joint 'nope' is not in the model");
  EXPECT_INVALID_ARG_WITH(
      RobotModel::from_urdf_string(kToyUrdf, with([](auto& s) { s.joints = {"j1"}; s.fixed_joint_positions = {{"j1", 0.0}}; })),
      "is controlled and cannot also be fixed");
  EXPECT_INVALID_ARG_WITH(
      RobotModel::from_urdf_string(kToyUrdf, with([](auto& s) { s.joints = {"j1"}; s.fixed_joint_positions = {{"j4", 0.0}}; })),
      "allowed: a 1-DoF joint");
  EXPECT_INVALID_ARG_WITH(RobotModel::from_urdf_string(kToyUrdf, with([](auto& s) {
                            s.joints = {"j1"};
                            s.fixed_joint_positions = {{"j2", std::numeric_limits<double>::quiet_NaN()}};
                          })),
                          "is not finite");
  // locked_joints
  EXPECT_INVALID_ARG_WITH(RobotModel::from_urdf_string(kToyUrdf, with([](auto& s) {
                            s.joints = {"j1", "j2"};
                            s.locked_joints = {"j3"};
                          })),
                          "locked joint 'j3' is not a controlled joint; controlled: ['j1', 'j2']");
  EXPECT_INVALID_ARG_WITH(
      RobotModel::from_urdf_string(kToyUrdf, with([](auto& s) { s.joints = {"j1", "j2"}; s.locked_joints = {"j1", "j1"}; })),
      "listed twice");
  EXPECT_INVALID_ARG_WITH(
      RobotModel::from_urdf_string(kToyUrdf, with([](auto& s) { s.joints = {"j1", "j2"}; s.locked_joints = {"j1", "j2"}; })),
      "every controlled joint is locked");
  // look-ups
  const RobotModel r = RobotModel::from_urdf_string(kToyUrdf);
  EXPECT_INVALID_ARG_WITH(r.frame_id("nope"), "frames: ['universe', ");
  EXPECT_INVALID_ARG_WITH(r.joint_index("j4"), "controlled: [");
  EXPECT_INVALID_ARG_WITH(r.make_joint_selection({"nope"}), "not a controlled joint");
  // JointSelection itself
  EXPECT_INVALID_ARG_WITH(JointSelection(-1), "n >= 0");
  EXPECT_INVALID_ARG_WITH(JointSelection(3, {3}), "out of range 0..2");
  EXPECT_EQ(JointSelection(4, {2, 0, 2}).active(), (std::vector<int>{1, 3}));  // duplicates merged, as in Python
}

TEST(RobotModel, PerStepCallsRejectBadInputWithAStatus) {
  const RobotModel r = RobotModel::from_urdf_string(kToyUrdf);
  const RobotModel other = RobotModel::from_urdf_string(kToyUrdf);
  RobotData d = r.make_data();
  Eigen::Matrix3d R;
  Eigen::Vector3d p;
  Eigen::MatrixXd J(6, r.nq()), Jbad(6, r.nq() + 1), J3(3, r.nq());
  const int f = r.frame_id("tool");
  EXPECT_FALSE(d.updated());
  EXPECT_EQ(r.frame_pose(d, f, R, p), Status::InvalidInput);  // never updated
  EXPECT_EQ(r.frame_jacobian(d, f, ReferenceFrame::LocalWorldAligned, J), Status::InvalidInput);
  EXPECT_EQ(r.update(d, Eigen::VectorXd::Zero(r.nq() + 1)), Status::InvalidInput);
  Eigen::VectorXd q = Eigen::VectorXd::Zero(r.nq());
  q(1) = std::numeric_limits<double>::infinity();
  EXPECT_EQ(r.update(d, q), Status::InvalidInput);
  q.setZero();
  EXPECT_EQ(other.update(d, q), Status::InvalidInput);  // data of another model
  ASSERT_EQ(r.update(d, q), Status::Solved);
  EXPECT_TRUE(d.updated());
  EXPECT_EQ(r.frame_pose(d, -1, R, p), Status::InvalidInput);
  EXPECT_EQ(r.frame_pose(d, r.num_frames(), R, p), Status::InvalidInput);
  EXPECT_EQ(r.frame_jacobian(d, f, ReferenceFrame::LocalWorldAligned, Jbad), Status::InvalidInput);
  EXPECT_EQ(r.frame_jacobian(d, f, static_cast<ReferenceFrame>(7), J), Status::InvalidInput);
  EXPECT_EQ(r.point_jacobian(d, f, Eigen::Vector3d(std::nan(""), 0, 0), p, J3), Status::InvalidInput);
  EXPECT_EQ(r.frame_jacobian(d, f, ReferenceFrame::LocalWorldAligned, J), Status::Solved);
}

// A data keeps its model alive: used after its RobotModel object is gone, it is still refused by every
// other model, also one made at the same address (the owner check compared raw pointers), and still
// accepted by a copy of its own model.
TEST(RobotModel, DataOutlivingItsModelIsRefusedByEveryOtherModel) {
  std::optional<RobotData> data;
  std::optional<RobotModel> keep;
  {
    const RobotModel r = RobotModel::from_urdf_string(kToyUrdf);
    data.emplace(r.make_data());
    ASSERT_EQ(r.update(*data, Eigen::VectorXd::Zero(r.nq())), Status::Solved);
  }
  Eigen::Matrix3d R;
  Eigen::Vector3d p;
  for (int k = 0; k < 50; ++k) {
    const RobotModel other = RobotModel::from_urdf_string(kToyUrdf);
    EXPECT_EQ(other.update(*data, Eigen::VectorXd::Zero(other.nq())), Status::InvalidInput);
    EXPECT_EQ(other.frame_pose(*data, other.frame_id("tool"), R, p), Status::InvalidInput);
  }
  EXPECT_TRUE(data->updated());
  // Its own model, kept alive by a copy, still takes it.
  const RobotModel own = RobotModel::from_urdf_string(kToyUrdf);
  RobotData d2 = own.make_data();
  keep.emplace(own);
  data.reset();
  EXPECT_EQ(keep->update(d2, Eigen::VectorXd::Zero(keep->nq())), Status::Solved);
}

TEST(RobotModel, StepIsAllocationFreeAndFast) {
  const RobotModel r = rangeguard_test::load_panda();
  RobotData d = r.make_data();
  const int ee = r.frame_id("panda_grasptarget"), l4 = r.frame_id("panda_link4");
  std::mt19937_64 rng(5);
  std::vector<Eigen::VectorXd> qs;
  for (int i = 0; i < 64; ++i) qs.push_back(rangeguard_test::random_q(r, rng));
  Eigen::MatrixXd J1(6, 7), J2(6, 7), Jp(3, 7);
  Eigen::Matrix3d R;
  Eigen::Vector3d p;
  {
    rangeguard_test::AllocationCounter counter;
    for (const auto& q : qs) {
      ASSERT_EQ(r.update(d, q), Status::Solved);
      ASSERT_EQ(r.frame_pose(d, ee, R, p), Status::Solved);
      ASSERT_EQ(r.frame_jacobian(d, ee, ReferenceFrame::LocalWorldAligned, J1), Status::Solved);
      ASSERT_EQ(r.frame_jacobian(d, l4, ReferenceFrame::Local, J2), Status::Solved);
      ASSERT_EQ(r.point_jacobian(d, l4, Eigen::Vector3d(0, 0, 0.1), p, Jp), Status::Solved);
    }
    EXPECT_EQ(counter.count(), 0);
  }
  // Time of update + two frame Jacobians (the robot layer's budget), median over repetitions.
  std::vector<double> us;
  for (int rep = 0; rep < 2000; ++rep) {
    const auto& q = qs[static_cast<std::size_t>(rep % 64)];
    const auto t0 = std::chrono::steady_clock::now();
    (void)r.update(d, q);
    (void)r.frame_jacobian(d, ee, ReferenceFrame::LocalWorldAligned, J1);
    (void)r.frame_jacobian(d, l4, ReferenceFrame::LocalWorldAligned, J2);
    const auto t1 = std::chrono::steady_clock::now();
    us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
  }
  std::sort(us.begin(), us.end());
  const double median = us[us.size() / 2];
  std::cout << "[ timing ] Panda update + 2 frame Jacobians: median " << median << " us, p99 "
            << us[us.size() * 99 / 100] << " us\n";
  RecordProperty("update_2_jacobians_median_us", std::to_string(median));
  EXPECT_LT(median, 50.0);  // generous: shared 2-core machine
}

// A URDF whose limits or axes cannot describe a joint, or a fixed joint held outside its limits, is refused
// with a message naming the joint.
TEST(RobotModel, ImpossibleLimitsAxesAndFixedPositionsAreRefused) {
  auto urdf = [](const std::string& joint) {
    return std::string(R"(<?xml version="1.0"?><robot name="r"><link name="a"/><link name="b"/><link name="c"/>)") +
           joint +
           R"(<joint name="f" type="prismatic"><parent link="b"/><child link="c"/><axis xyz="1 0 0"/>)"
           R"(<limit lower="0" upper="0.04" velocity="1" effort="1"/></joint></robot>)";
  };
  const std::string good = R"(<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>)"
                           R"(<limit lower="-1" upper="1" velocity="1" effort="1"/></joint>)";
  RobotModelSettings s;
  s.joints = {"j"};
  s.fixed_joint_positions = {{"f", 0.02}};
  EXPECT_NO_THROW(RobotModel::from_urdf_string(urdf(good), s));
  auto refused = [&](const std::string& joint, const RobotModelSettings& settings, const char* text) {
    try {
      RobotModel::from_urdf_string(urdf(joint), settings);
      ADD_FAILURE() << "accepted: " << text;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << e.what();
    }
  };
  refused(R"(<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>)"
          R"(<limit lower="1" upper="-1" velocity="1" effort="1"/></joint>)",
          s, "above its upper limit");
  refused(R"(<joint name="j" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="0 0 0"/>)"
          R"(<limit lower="-1" upper="1" velocity="1" effort="1"/></joint>)",
          s, "zero or invalid <axis>");
  RobotModelSettings far = s;
  far.fixed_joint_positions = {{"f", 5.0}};
  refused(good, far, "outside its URDF limits");
}

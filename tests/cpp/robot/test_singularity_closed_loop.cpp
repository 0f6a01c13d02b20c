// Singularity robustness (docs/singularity.md): random near-singular closed loops on the pybullet_data Panda and KUKA iiwa through
// SafeVelocityController, in the kinematic simulator q ← q + q̇ Δt.
//
// Each run locks one random joint (the 6-D pose Jacobian of the 6 active joints is square), starts
// at the most singular of many random configurations (σ_r of J, checked against Eigen's JacobiSVD),
// and commands a constant task velocity toward a wall 3 cm ahead of the end effector. Checked:
//   - the default ControllerSettings (URDF limits, damping kDefaultSingularityDamping in the region
//     kDefaultSingularityDampingRegion), explicitly undamped, and constant damping: every |q̇_i| ≤ its
//     URDF limit; default and damped, h ≥ −1e-4 at every simulated state (h recomputed from the
//     robot's forward kinematics, not the filter's); undamped, the worst h is printed (it is not
//     within 1e-4: see the comment in the test);
//   - the default settings with the opt-in sampled-data guarantee: the same limits, and h ≥ 0 at
//     every sample (to 1e-9), however many runs (--count);
//   - NearSingular is set exactly on the steps whose σ_r (JacobiSVD of out.J) is below the level,
//     JointRateExtreme exactly on the steps whose command exceeds the URDF limits (so never with
//     URDF limits), and both occur in the runs (the checks are not vacuous).
#include <gtest/gtest.h>

#include <Eigen/SVD>
#include <algorithm>
#include <utility>
#include <cstdio>
#include <cmath>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "rangeguard/robot/controller.hpp"
#include "rangeguard/robot/tasks.hpp"
#include "robot_test_support.hpp"
#include "test_reference.hpp"

using namespace rangeguard;
using namespace rangeguard::robot;

namespace {

constexpr double kDt = 0.005;
constexpr int kSteps = 200;
constexpr double kWarningSigma = 0.02;

struct Arm {
  std::string name, frame;
  RobotModelSettings settings;
  std::string urdf;
};

Arm panda() {
  return {"panda", "panda_grasptarget", rangeguard_test::panda_settings(),
          rangeguard_test::pybullet_data() + "/franka_panda/panda.urdf"};
}
Arm iiwa() { return {"iiwa", "lbr_iiwa_link_7", {}, rangeguard_test::pybullet_data() + "/kuka_iiwa/model.urdf"}; }

double reference_sigma_r(const Eigen::MatrixXd& J) {
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(J);
  const Eigen::VectorXd& s = svd.singularValues();
  const double threshold = std::max(1e-12, 1e-8 * s(0));
  int r = 0;
  while (r < s.size() && s(r) > threshold) ++r;
  return r > 0 ? s(r - 1) : 0.0;
}

struct RunResult {
  double min_h = 1e300, max_ratio = 0.0;  // max_i |q̇_i| / URDF limit_i over the run
  int near_singular = 0, extreme = 0, steps = 0;
};

// One closed loop; every per-step check is an EXPECT inside.
RunResult run(const RobotModel& robot, const std::string& frame, const Eigen::VectorXd& q0,
              const Eigen::Vector3d& direction, const Eigen::Vector3d& omega, VelocityLimitSource limits,
              std::optional<std::pair<double, double>> damping, const std::string& what,
              bool sampled_data = false) {
  auto task = std::make_shared<PoseTask>(robot, frame);
  RobotData data = robot.make_data();
  Eigen::VectorXd x(6);
  Eigen::MatrixXd Jfull(6, robot.nq());
  EXPECT_EQ(robot.update(data, q0), Status::Solved);
  EXPECT_EQ(task->evaluate(robot, data, x, Jfull), Status::Solved);
  // Wall 3 cm ahead: h = nᵀp − d with n = −direction, h(p0) = 0.03.
  const Eigen::Vector3d n = -direction;
  const double d = n.dot(x.head<3>()) - 0.03;
  auto wall = std::make_shared<HalfSpace>(n, d, 20.0, 0, "wall");
  ControllerSettings cs;  // no damping given: the controller's default
  cs.filter.dt = kDt;
  if (damping) {
    cs.filter.singularity.damping = damping->first;
    cs.filter.singularity.damping_region = damping->second;
  }
  cs.filter.singularity.warning_sigma = kWarningSigma;
  cs.velocity_limits = limits;
  cs.gains = {{"position", 1.0}, {"orientation", 1.0}};
  cs.strict.enabled = false;  // the first-order rows, with and without the sampled-data margin
  cs.sampled_data.enabled = sampled_data;
  SafeVelocityController c(robot, task, cs, {wall});
  const auto& active = robot.joint_selection().active();
  Eigen::VectorXd urdf(c.n_active());
  for (int i = 0; i < c.n_active(); ++i) urdf(i) = robot.velocity_limits()(active[i]);
  ControllerOutput out = c.make_output();
  Eigen::VectorXd q = q0;
  Eigen::VectorXd u_nom(6);
  u_nom << 0.3 * direction, omega;
  RunResult res;
  for (int k = 0; k < kSteps; ++k) {
    const Status status = c.step_nominal(q, u_nom, out);
    EXPECT_TRUE(is_success(status)) << what << " step " << k << ": " << to_string(status);
    if (!is_success(status)) break;
    ++res.steps;
    // h at the state the arm is really in (forward kinematics, independent of the filter).
    EXPECT_EQ(robot.update(data, q), Status::Solved);
    EXPECT_EQ(task->evaluate(robot, data, x, Jfull), Status::Solved);
    const double h = n.dot(x.head<3>()) - d;
    res.min_h = std::min(res.min_h, h);
    const Eigen::VectorXd& qd = out.filter.qdot;
    const double ratio = qd.cwiseAbs().cwiseQuotient(urdf).maxCoeff();
    res.max_ratio = std::max(res.max_ratio, ratio);
    const bool extreme = (qd.cwiseAbs() - urdf - 1e-9 * urdf.cwiseMax(1.0)).maxCoeff() > 0.0;
    const bool singular = reference_sigma_r(out.J) < kWarningSigma;
    // The levels are compared with the filter's σ_r, equal to JacobiSVD's to ~1e-15 relative: skip
    // the steps within 1e-9 of a level, where the two may round to different sides.
    if (std::abs(reference_sigma_r(out.J) - kWarningSigma) > 1e-9)
      EXPECT_EQ(has_warning(out.warnings, FilterWarning::NearSingular), singular) << what << " step " << k;
    if (std::abs(ratio - 1.0) > 1e-8)
      EXPECT_EQ(has_warning(out.warnings, FilterWarning::JointRateExtreme), extreme) << what << " step " << k;
    EXPECT_EQ(out.warnings, out.filter.warnings);
    res.near_singular += has_warning(out.warnings, FilterWarning::NearSingular);
    res.extreme += has_warning(out.warnings, FilterWarning::JointRateExtreme);
    q += out.qdot * kDt;
  }
  EXPECT_EQ(res.steps, kSteps) << what;
  return res;
}

TEST(SingularityClosedLoop, RandomNearSingularRunsOnBothArms) {
  std::mt19937_64 rng(rangeguard_test::seed() + 1250);
  const int runs = rangeguard_test::count(4);
  int near_singular_steps = 0, benign_steps = 0, extreme_unlimited = 0;
  double worst_h_default = 1e300, worst_h_damped = 1e300, worst_h_undamped = 1e300, worst_h_sampled = 1e300;
  // The default is the documented recommendation (docs/singularity.md).
  EXPECT_EQ(ControllerSettings{}.filter.singularity.damping, kDefaultSingularityDamping);
  EXPECT_EQ(ControllerSettings{}.filter.singularity.damping_region, kDefaultSingularityDampingRegion);
  EXPECT_EQ(SafetyFilterSettings{}.singularity.damping, 0.0);  // the core filter stays the paper's
  for (const Arm& arm : {panda(), iiwa()}) {
    const RobotModel full = RobotModel::from_urdf_file(arm.urdf, arm.settings);
    for (int r = 0; r < runs; ++r) {
      RobotModelSettings rs = arm.settings;
      const std::string locked = full.joint_names()[std::uniform_int_distribution<int>(0, full.nq() - 1)(rng)];
      rs.locked_joints = {locked};
      const RobotModel robot = RobotModel::from_urdf_file(arm.urdf, rs);
      // The most singular of 300 random configurations.
      auto task = std::make_shared<PoseTask>(robot, arm.frame);
      RobotData data = robot.make_data();
      Eigen::VectorXd x(6), q0, best;
      Eigen::MatrixXd J(6, robot.nq()), Ja(6, robot.n_active());
      double best_sigma = 1e300;
      for (int s = 0; s < 300; ++s) {
        q0 = rangeguard_test::random_q(robot, rng);
        robot.update(data, q0);
        task->evaluate(robot, data, x, J);
        robot.joint_selection().reduce(J, Ja);
        const double sr = reference_sigma_r(Ja);
        if (sr < best_sigma) {
          best_sigma = sr;
          best = q0;
        }
      }
      Eigen::Vector3d direction = rangeguard_test::random_vector(rng, 3);
      direction.normalize();
      const Eigen::Vector3d omega = 0.2 * rangeguard_test::random_vector(rng, 3);
      const std::string what = arm.name + " locked " + locked + " sigma_r(q0) " + std::to_string(best_sigma);
      // The default settings (the recommended λ = 0.05 in the region ε = 0.05), undamped (damping = 0:
      // the explicit off), and constant damping λ = 0.05.
      using Damping = std::optional<std::pair<double, double>>;
      for (const Damping& damping : {Damping{}, Damping{{0.0, 0.0}}, Damping{{0.05, 0.0}}}) {
        const std::string label =
            damping ? " damping " + std::to_string(damping->first) + " region " + std::to_string(damping->second)
                    : " default settings";
        const RunResult res =
            run(robot, arm.frame, best, direction, omega, VelocityLimitSource::Urdf, damping, what + " urdf" + label);
        const bool damped = !damping || damping->first > 0.0;
        EXPECT_LE(res.max_ratio, 1.0 + 1e-9) << what;  // no |q̇_i| above its URDF limit
        EXPECT_EQ(res.extreme, 0) << what;             // URDF limits enforced: never extreme
        // Undamped, the URDF limits still allow 10 rad/s (iiwa) along near-singular directions, and
        // the wall row, linear in q̇, misses the second-order motion of one 5 ms step: h reaches
        // about −2e-3 m in some runs (printed below; docs/singularity.md). Damping keeps q̇ small
        // there: the bound h ≥ −1e-4 is asserted for the default and the damped runs.
        if (damped) EXPECT_GE(res.min_h, -1e-4) << what << label;
        double& worst = !damping ? worst_h_default : (damped ? worst_h_damped : worst_h_undamped);
        worst = std::min(worst, res.min_h);
        near_singular_steps += res.near_singular;
        benign_steps += res.steps - res.near_singular;
      }
      // The default settings with the opt-in sampled-data guarantee (docs/sampled_data.md): the
      // wall row carries the margin of the second-order term, so h ≥ 0 at every sample (to the
      // QP's tolerance), near singular configurations included, however many runs.
      {
        const RunResult res = run(robot, arm.frame, best, direction, omega, VelocityLimitSource::Urdf, Damping{},
                                  what + " urdf default settings + sampled_data", true);
        EXPECT_LE(res.max_ratio, 1.0 + 1e-9) << what;
        EXPECT_EQ(res.extreme, 0) << what;
        EXPECT_GE(res.min_h, -1e-9) << what << " sampled_data";
        worst_h_sampled = std::min(worst_h_sampled, res.min_h);
      }
      // No joint-rate limits (VelocityLimitSource::Unlimited). The warning must report the commands beyond the URDF
      // limits (checked step by step inside run()).
      const RunResult unl = run(robot, arm.frame, best, direction, omega, VelocityLimitSource::Unlimited, Damping{{0.0, 0.0}},
                                what + " unlimited");
      extreme_unlimited += unl.extreme;
    }
  }
  std::printf("near-singular closed loops, URDF limits: min h default (λ = 0.05, ε = 0.05) %.3g m, undamped %.3g m, "
              "constant damping λ = 0.05 %.3g m, default + sampled_data %.3g m; %d near-singular / %d benign steps; %d unlimited steps beyond the "
              "URDF limits\n",
              worst_h_default, worst_h_undamped, worst_h_damped, worst_h_sampled, near_singular_steps, benign_steps, extreme_unlimited);
  EXPECT_GT(near_singular_steps, 0);  // the runs reach σ_r below the level ...
  EXPECT_GT(benign_steps, 0);         // ... and leave it
  EXPECT_GT(extreme_unlimited, 0);    // unlimited runs command more than the URDF allows
}

}  // namespace

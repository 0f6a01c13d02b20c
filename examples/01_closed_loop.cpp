// 01_closed_loop: a complete safe velocity-control loop for the Franka Panda in C++.
//
// The case of the paper's scenario S2, trajectory T1 (scenarios/S2.json): the pybullet_data Panda
// with joints 3 and 5 locked (a 5-joint arm for a 6-D pose task), the end effector asked to follow
// a horizontal circle that lies entirely beyond a virtual wall 5 cm ahead of it, and a kinematic
// simulation q <- q + dt * qdot. One SafeVelocityController::step per 5 ms control period does
// forward kinematics, the pose task, the nominal law u_nom = xdot_d + sat(K e), the safety filter
// (wall row, and the URDF's joint velocity limits, which apply by default) and returns qdot.
//
// Build against the installed package (cmake --install of rangeguard with RANGEGUARD_BUILD_ROBOT=ON):
//     cmake -S examples -B build/examples -DCMAKE_PREFIX_PATH="<rangeguard prefix>;$(python -m cmeel cmake)"
//     cmake --build build/examples
// or inside the rangeguard source tree (-DRANGEGUARD_BUILD_EXAMPLES=ON, on by default with the tests).
// Run:
//     build/examples/01_closed_loop $(python -c "import pybullet_data; print(pybullet_data.getDataPath())")/franka_panda/panda.urdf [steps] [qr|svd]
//
// The last argument chooses how the filter decomposes J: "qr" (the default: a certified Householder QR
// where it shows full rank, the SVD elsewhere) or "svd" (an SVD every step; docs/range_basis.md).
//
// Output: one CSV line per step (k, t, h of the wall, position error, max |qdot|, q) and a summary.
// tests/examples/check_examples.py compares every number with the Python run of the same case
// (rangeguard.experiments.panda.run_trajectory on S2 T1 with the URDF velocity limits).
#include <rangeguard/barriers.hpp>
#include <rangeguard/robot/controller.hpp>
#include <rangeguard/robot/robot_model.hpp>
#include <rangeguard/robot/tasks.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <stdexcept>
#include <string>

int main(int argc, char** argv) {
  using namespace rangeguard;
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s <franka_panda/panda.urdf> [steps (default 2400 = 12 s)] [qr|svd]\n", argv[0]);
    return 2;
  }
  const int steps = argc > 2 ? std::atoi(argv[2]) : 2400;
  Decomposition decomposition = Decomposition::Qr;  // RankSettings' default
  try {
    if (argc > 3) decomposition = decomposition_from_string(argv[3]);
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 2;
  }
  const double dt = 0.005;  // s

  // Robot: the 7 arm joints are controlled, the fingers held at 2 cm, joints 3 and 5 locked.
  robot::RobotModelSettings rs;
  for (int i = 1; i <= 7; ++i) rs.joints.push_back("panda_joint" + std::to_string(i));
  rs.fixed_joint_positions = {{"panda_finger_joint1", 0.02}, {"panda_finger_joint2", 0.02}};
  rs.locked_joints = {"panda_joint3", "panda_joint5"};
  const robot::RobotModel panda = robot::RobotModel::from_urdf_file(argv[1], rs);

  // Start configuration and the end-effector pose there.
  Eigen::VectorXd q(7);
  q << 0.0, -0.6, 0.3, -2.2, -0.3, 1.6, 0.8;  // rad
  robot::RobotData data = panda.make_data();
  panda.update(data, q);
  Eigen::Matrix3d R0;
  Eigen::Vector3d p0;
  panda.frame_pose(data, panda.frame_id("panda_grasptarget"), R0, p0);

  // Task: the pose of panda_grasptarget, orientation in exponential coordinates relative to R0.
  auto ee = std::make_shared<robot::PoseTask>(panda, "panda_grasptarget", R0, "ee");
  // Barrier on the task: the wall -x >= -0.4145 m (x <= 0.4145 m) on the end-effector position, kappa = 5 1/s.
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(-1.0, 0.0, 0.0), -0.4145, 5.0, /*offset=*/0, "ee_wall");

  robot::ControllerSettings cs;
  cs.filter.dt = dt;  // enables the kappa <= 1/dt check
  cs.filter.rank.decomposition = decomposition;
  cs.gains = {{"position", 2.0}, {"orientation", 2.0}};        // K, 1/s
  cs.saturation = {{"position", 0.2}, {"orientation", 0.6}};   // max |K e|: m/s, rad/s
  // cs.velocity_limits = robot::VelocityLimitSource::Urdf;     // the default: the URDF's joint velocity limits
  robot::SafeVelocityController controller(panda, ee, cs, {wall});
  robot::ControllerOutput out = controller.make_output();  // all memory, once

  // Desired end-effector motion: a horizontal circle of radius 8 cm, period 6 s; orientation held.
  const Eigen::Vector3d c(0.5145, 0.0591, 0.5092), a(0.08, 0.0, 0.0), b(0.0, 0.08, 0.0);
  const double w = 2.0 * M_PI / 6.0;  // rad/s

  std::printf("k,t,h_wall,err_pos,max_abs_qdot,q1,q2,q3,q4,q5,q6,q7\n");
  double min_h = INFINITY, max_qdot = 0.0, sum_e2 = 0.0;
  int below = 0, failed = 0;
  for (int k = 0; k < steps; ++k) {
    const double th = w * (k * dt);
    const Eigen::Vector3d p_d = c + a * std::cos(th) + b * std::sin(th);
    const Eigen::Vector3d v_d = w * (-a * std::sin(th) + b * std::cos(th));
    const Eigen::Matrix<double, 6, 1> x_d = ee->coordinates(p_d, R0);
    const Eigen::Matrix<double, 6, 1> xdot_d = ee->twist_to_rate(x_d, v_d, Eigen::Vector3d::Zero());

    const Status status = controller.step(q, x_d, xdot_d, out);  // noexcept, no allocation
    if (!is_success(status)) ++failed;                           // out.qdot is 0 then
    const double h = out.filter.h(0);                            // m, >= 0 on the safe side
    const double err = (x_d.head<3>() - out.x.head<3>()).norm();
    std::printf("%d,%.17g,%.17g,%.17g,%.17g", k, k * dt, h, err, out.max_abs_qdot);
    for (int i = 0; i < 7; ++i) std::printf(",%.17g", q(i));
    std::printf("\n");
    min_h = std::min(min_h, h);
    below += h < -1e-4;
    max_qdot = std::max(max_qdot, out.max_abs_qdot);
    sum_e2 += err * err;

    q += dt * out.qdot;  // kinematic simulation (the real robot: send out.qdot)
  }
  std::printf("# steps %d, failed %d, min h %.6g m, steps with h < -1e-4: %d, max |qdot| %.4g rad/s, "
              "position RMS %.4g m\n",
              steps, failed, min_h, below, max_qdot, std::sqrt(sum_e2 / std::max(steps, 1)));
  return failed == 0 && below == 0 ? 0 : 1;
}

// 02_configuration_barriers: barriers on the joint configuration, beside a task barrier (C++).
//
// The same case as examples/02_configuration_barriers.py. The pybullet_data Panda (7 joints) moves
// its end effector (position task, 3-D, so 4 joints of redundancy) through three targets: far and
// low in front, next to its own base, then high behind. On the way it must respect
//   - the URDF joint position limits with a 0.1 rad margin (JointPositionLimits, 14 rows);
//   - an elbow sphere (r = 8 cm on panda_link4) above a table at z = 0.5 m (LinkSphereHalfSpace);
//   - a self-collision pair: a hand sphere (7 cm, panda_hand) and a base sphere (10 cm, panda_link1);
//   - a wall on the end-effector position, y >= -0.1 m (a task-space HalfSpace);
//   - the URDF joint velocity limits (the controller's default).
// Kinematic simulation q <- q + dt qdot, 15 s at dt = 5 ms. Prints one CSV line per step (the smallest
// h row of each barrier, m or rad) and a summary; exits 1 if any row goes below -1e-4.
//
// Build: see examples/CMakeLists.txt (against the installed package, or in the source tree). Run:
//     build/examples/02_configuration_barriers $(python -c "import pybullet_data; print(pybullet_data.getDataPath())")/franka_panda/panda.urdf
#include <rangeguard/barriers.hpp>
#include <rangeguard/configuration_barriers.hpp>
#include <rangeguard/robot/controller.hpp>
#include <rangeguard/robot/link_points.hpp>
#include <rangeguard/robot/robot_model.hpp>
#include <rangeguard/robot/tasks.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  using namespace rangeguard;
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s <franka_panda/panda.urdf>\n", argv[0]);
    return 2;
  }
  const double dt = 0.005;  // s
  const int steps = 3000;
  struct Phase {
    int end;
    Eigen::Vector3d target;  // m
  };
  const std::vector<Phase> targets = {{800, {0.85, 0.0, 0.1}}, {1600, {0.0, -0.12, 0.35}}, {steps, {-0.2, -0.3, 1.0}}};

  robot::RobotModelSettings rs;
  for (int i = 1; i <= 7; ++i) rs.joints.push_back("panda_joint" + std::to_string(i));
  rs.fixed_joint_positions = {{"panda_finger_joint1", 0.02}, {"panda_finger_joint2", 0.02}};
  const robot::RobotModel panda = robot::RobotModel::from_urdf_file(argv[1], rs);
  auto task = std::make_shared<robot::PositionTask>(panda, "panda_grasptarget", "ee");

  // Collision-sphere centres on links, named, and the spheres by those names (radius, m).
  const std::vector<robot::LinkPoint> points = {{"panda_link4", Eigen::Vector3d::Zero(), "elbow"},
                                                {"panda_hand", Eigen::Vector3d::Zero(), "hand"},
                                                {"panda_link1", Eigen::Vector3d::Zero(), "base"}};
  const robot::LinkPoints link_points(panda, points);  // checks the frames, listing the robot's
  const LinkSphere elbow = link_points.sphere("elbow", 0.08), hand = link_points.sphere("hand", 0.07),
                   base = link_points.sphere("base", 0.10);
  const std::vector<ConfigurationBarrierPtr> configuration = {
      robot::make_joint_position_limits(panda, /*margin=*/0.1, /*kappa=*/10.0, "joint_limits"),
      std::make_shared<LinkSphereHalfSpace>(elbow, Eigen::Vector3d(0.0, 0.0, 1.0), 0.5, 10.0, "elbow_table"),
      std::make_shared<LinkSpherePair>(hand, base, 10.0, "hand_base")};
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(0.0, 1.0, 0.0), -0.1, 10.0, /*offset=*/0, "wall");

  robot::ControllerSettings cs;  // velocity_limits: the URDF's, by default
  cs.filter.dt = dt;
  cs.gains = {{"position", 2.0}};        // 1/s
  cs.saturation = {{"position", 0.25}};  // m/s
  robot::SafeVelocityController controller(panda, task, cs, {wall}, points, configuration);
  robot::ControllerOutput out = controller.make_output();
  std::vector<int> first_row = {0};  // each barrier's rows in out.filter.configuration_h
  for (const auto& b : configuration) first_row.push_back(first_row.back() + b->num_rows());

  Eigen::VectorXd q(7);
  q << 0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8;  // rad
  std::printf("k,t,h_wall");
  for (const auto& b : configuration) std::printf(",h_%s", b->name().c_str());
  std::printf("\n");
  std::vector<double> min_h(1 + configuration.size(), INFINITY);
  int failed = 0, below = 0;
  for (int k = 0; k < steps; ++k) {
    const Eigen::Vector3d& target =
        std::find_if(targets.begin(), targets.end(), [k](const Phase& p) { return k < p.end; })->target;
    if (!is_success(controller.step(q, target, Eigen::Vector3d::Zero(), out))) ++failed;  // qdot = 0 then
    std::vector<double> h = {out.filter.h(0)};
    for (std::size_t i = 0; i < configuration.size(); ++i)
      h.push_back(out.filter.configuration_h.segment(first_row[i], first_row[i + 1] - first_row[i]).minCoeff());
    std::printf("%d,%.3f", k, k * dt);
    bool any_below = false;
    for (std::size_t i = 0; i < h.size(); ++i) {
      std::printf(",%.9g", h[i]);
      min_h[i] = std::min(min_h[i], h[i]);
      any_below = any_below || h[i] < -1e-4;
    }
    std::printf("\n");
    below += any_below;
    q += dt * out.qdot;  // kinematic simulation
  }
  std::printf("# steps %d, failed %d, steps with a row below -1e-4: %d, min h per barrier: wall %.3g", steps, failed,
              below, min_h[0]);
  for (std::size_t i = 0; i < configuration.size(); ++i)
    std::printf(", %s %.3g", configuration[i]->name().c_str(), min_h[i + 1]);
  std::printf("\n");
  return failed == 0 && below == 0 ? 0 : 1;
}

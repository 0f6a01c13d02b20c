// Uses the core and the robot layer from the installed package: Panda FK, a pose task, a joint
// limit barrier and the filter. Usage: consumer <panda.urdf>
#include <rangeguard/configuration_barriers.hpp>
#include <rangeguard/robot/link_points.hpp>
#include <rangeguard/robot/tasks.hpp>
#include <rangeguard/safety_filter.hpp>
#include <rangeguard/version.hpp>

#include <cstdio>

int main(int argc, char** argv) {
  using namespace rangeguard;
  if (argc < 2) return 2;
  robot::RobotModelSettings s;
  for (int i = 1; i <= 7; ++i) s.joints.push_back("panda_joint" + std::to_string(i));
  const robot::RobotModel panda = robot::RobotModel::from_urdf_file(argv[1], s);
  robot::RobotData data = panda.make_data();
  if (panda.update(data, panda.neutral()) != Status::Solved) return 1;
  robot::PoseTask ee(panda, "panda_hand");
  Eigen::VectorXd x(6);
  Eigen::MatrixXd J(6, 7);
  if (ee.evaluate(panda, data, x, J) != Status::Solved) return 1;
  const auto limits = robot::make_joint_position_limits(panda, 0.05, 10.0);
  SafetyFilterSettings fs;
  fs.task_dim = 6;
  fs.joint_dim = 7;
  fs.dt = 0.005;
  SafetyFilter filter(fs, {});
  FilterOutput out = filter.make_output();
  const Status st = filter.filter(J, x, Eigen::VectorXd::Zero(6), out);
  std::printf("hand at (%.3f, %.3f, %.3f), %d limit rows, filter %s\n", x(0), x(1), x(2), limits->num_rows(),
              to_string(st));
  return is_success(st) ? 0 : 1;
}

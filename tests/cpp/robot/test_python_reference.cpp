// The C++ robot layer against today's Python one (python/rangeguard/robot.py + tasks.py) on the
// pybullet_data Panda and KUKA iiwa: frame poses, frame Jacobians in the three reference frames,
// the stacked task's x, J and error, twist_to_rate and the rotation error, to 1e-9 (in practice
// ~1e-15). Reference: RANGEGUARD_ROBOT_REFERENCE (default tests/cpp/robot/python_reference.txt,
// written by make_python_reference.py; tests/python/test_robot_cpp_reference.py checks it is
// still what the Python code computes).
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>

#include "rangeguard/robot/tasks.hpp"
#include "robot_test_support.hpp"

using namespace rangeguard;
using namespace rangeguard::robot;

namespace {

constexpr double kTol = 1e-9;
constexpr int kCases = 5;

std::map<std::string, Eigen::VectorXd> read_reference() {
  // The environment overrides the committed file (tests/python/test_robot_cpp_reference.py passes
  // a freshly generated one).
  const char* env = std::getenv("RANGEGUARD_ROBOT_REFERENCE");
  const char* path = env && *env ? env : RANGEGUARD_ROBOT_REFERENCE_DEFAULT;
  std::ifstream in(path);
  if (!in) throw std::runtime_error(std::string("cannot read ") + path);
  std::map<std::string, Eigen::VectorXd> out;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ss(line);
    std::string key;
    int n = 0;
    ss >> key >> n;
    Eigen::VectorXd v(n);
    for (int i = 0; i < n; ++i) ss >> v(i);
    if (!ss) throw std::runtime_error("bad reference line for " + key);
    out[key] = v;
  }
  return out;
}

/// Row-major flattening, as numpy's reshape(-1).
Eigen::VectorXd flat(const Eigen::MatrixXd& M) {
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> R = M;
  return Eigen::Map<const Eigen::VectorXd>(R.data(), R.size());
}

class PythonReference : public ::testing::Test {
 protected:
  static void TearDownTestSuite() {
    delete ref_;
    ref_ = nullptr;
  }
  // Loaded in the test body, so that a missing or unreadable file fails the test (an exception
  // in SetUpTestSuite would only skip it).
  const Eigen::VectorXd& at(const std::string& key) {
    if (!ref_) ref_ = new std::map<std::string, Eigen::VectorXd>(read_reference());
    const auto it = ref_->find(key);
    if (it == ref_->end()) throw std::runtime_error("reference has no " + key);
    return it->second;
  }
  void expect_near(const std::string& key, const Eigen::VectorXd& got) {
    const Eigen::VectorXd& want = at(key);
    ASSERT_EQ(got.size(), want.size()) << key;
    const double err = (got - want).cwiseAbs().maxCoeff();
    EXPECT_LE(err, kTol) << key;
    worst_ = std::max(worst_, err);
  }
  void run(const std::string& name, const RobotModel& robot, const std::vector<std::string>& frames,
           const std::string& ee_frame, bool with_link4) {
    expect_near(name + "/lower", robot.lower_limits());
    expect_near(name + "/upper", robot.upper_limits());
    expect_near(name + "/velocity", robot.velocity_limits());
    expect_near(name + "/neutral", robot.neutral());
    const Eigen::VectorXd rr = at(name + "/R_ref");
    const Eigen::Matrix3d R_ref = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(rr.data());
    auto ee = std::make_shared<PoseTask>(robot, ee_frame, R_ref, "ee");
    std::vector<TaskPtr> tasks{ee};
    if (with_link4) tasks.push_back(std::make_shared<PositionTask>(robot, "panda_link4", "link4"));
    StackedTask task(tasks, name);
    RobotData data = robot.make_data();
    const Eigen::VectorXd x_d = at(name + "/x_d");
    const int n = robot.nq();
    for (int k = 0; k < kCases; ++k) {
      const std::string key = name + "/" + std::to_string(k);
      ASSERT_EQ(robot.update(data, at(key + "/q")), Status::Solved);
      for (const auto& f : frames) {
        Eigen::Matrix3d R;
        Eigen::Vector3d p;
        ASSERT_EQ(robot.frame_pose(data, robot.frame_id(f), R, p), Status::Solved);
        expect_near(key + "/" + f + "/R", flat(R));
        expect_near(key + "/" + f + "/p", p);
        Eigen::MatrixXd J(6, n);
        const std::pair<const char*, ReferenceFrame> refs[] = {{"LWA", ReferenceFrame::LocalWorldAligned},
                                                               {"LOCAL", ReferenceFrame::Local},
                                                               {"WORLD", ReferenceFrame::World}};
        for (const auto& [rname, rf] : refs) {
          ASSERT_EQ(robot.frame_jacobian(data, robot.frame_id(f), rf, J), Status::Solved);
          expect_near(key + "/" + f + "/J_" + rname, flat(J));
        }
      }
      Eigen::VectorXd x(task.dim()), e(task.dim());
      Eigen::MatrixXd J(task.dim(), n);
      ASSERT_EQ(task.evaluate(robot, data, x, J), Status::Solved);
      expect_near(key + "/x", x);
      expect_near(key + "/J", flat(J));
      ASSERT_EQ(task.error(x_d, x, e), Status::Solved);
      expect_near(key + "/error", e);
      expect_near(key + "/twist_to_rate",
                  ee->twist_to_rate(x.head(6), Eigen::Vector3d(0.1, -0.2, 0.05), Eigen::Vector3d(0.3, 0.1, -0.4)));
      expect_near(key + "/rotation_error", ee->rotation_error(x_d.head(6), x.head(6)));
    }
    std::cout << "[ reference ] " << name << ": largest |C++ - Python| = " << worst_ << "\n";
  }
  static std::map<std::string, Eigen::VectorXd>* ref_;
  double worst_ = 0.0;
};
std::map<std::string, Eigen::VectorXd>* PythonReference::ref_ = nullptr;

}  // namespace

TEST_F(PythonReference, PandaS3TaskMatchesPython) {
  run("panda", rangeguard_test::load_panda(), {"panda_link4", "panda_hand", "panda_grasptarget"}, "panda_grasptarget",
      true);
}

TEST_F(PythonReference, IiwaPoseTaskMatchesPython) {
  run("iiwa", rangeguard_test::load_iiwa(), {"lbr_iiwa_link_4", "lbr_iiwa_link_7"}, "lbr_iiwa_link_7", false);
}

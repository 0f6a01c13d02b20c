// The README's C++ quick start, compiled and run, so the README stays true.
#include <gtest/gtest.h>

#include <rangeguard/safety_filter.hpp>

namespace {
Eigen::VectorXd sent;
void send(const Eigen::VectorXd& qdot) { sent = qdot; }
}  // namespace

TEST(Quickstart, ReadmeSnippet) {
  using namespace rangeguard;
  const Eigen::MatrixXd J = Eigen::MatrixXd::Random(6, 5);
  Eigen::VectorXd x(6), u_nom(6);
  x << 0.4, 0.0, 0.15, 0.0, 0.0, 0.0;
  u_nom << 0.0, 0.0, -1.0, 0.0, 0.0, 0.0;
  // --- README snippet starts
  SafetyFilterSettings s;
  s.task_dim = 6; s.joint_dim = 5; s.dt = 0.005;
  s.joint_velocity_limit = Eigen::VectorXd::Constant(5, 1.0);            // rad/s
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(0, 0, 1), 0.10, 20.0);
  SafetyFilter filter(s, {wall});           // throws std::invalid_argument on bad configuration
  FilterOutput out = filter.make_output();  // sized once

  // every control step: no allocation, no exception
  Status st = filter.filter(J, x, u_nom, out);
  if (is_success(st)) send(out.qdot); else send(Eigen::VectorXd::Zero(5));  // out.qdot is 0 on failure too
  // --- README snippet ends
  ASSERT_EQ(st, Status::Solved);
  EXPECT_EQ(sent.size(), 5);
  EXPECT_GE(out.hdot(0) + 20.0 * out.h(0), -1e-9);  // the wall's CBF row holds for the executed velocity
  EXPECT_LE(out.qdot.cwiseAbs().maxCoeff(), 1.0 + 1e-9);
}

#include "test_scenario.hpp"

#include <algorithm>
#include <cmath>
#include <memory>

#include "test_reference.hpp"

using Eigen::MatrixXd;
using Eigen::VectorXd;
using namespace rangeguard;

namespace rangeguard_test {

void add_row(Scenario& s, const VectorXd& grad, double h, double kappa) {
  const int r = static_cast<int>(s.h.size());
  s.G.conservativeResize(r + 1, s.m);
  s.G.row(r) = grad.transpose();
  s.h.conservativeResize(r + 1);
  s.h(r) = h;
  s.kappa.conservativeResize(r + 1);
  s.kappa(r) = kappa;
}

void add_random_barrier(Scenario& s, std::mt19937_64& rng) {
  std::uniform_int_distribution<int> kind_d(0, 3);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double kappa = 0.5 + 4.5 * unit(rng);
  const double h0 = unit(rng) < 0.2 ? 0.0 : 0.3 * unit(rng);
  const int m = s.m;
  const int k = std::uniform_int_distribution<int>(1, std::min(m, 3))(rng);
  const int offset = std::uniform_int_distribution<int>(0, m - k)(rng);
  const VectorXd p = s.x.segment(offset, k);
  switch (kind_d(rng)) {
    case 0: {  // half-space with an unnormalized normal
      const VectorXd nrm = random_vector(rng, k, 2.0);
      const double d = nrm.dot(p) - h0 * nrm.norm();  // h = (nᵀp − d)/‖n‖ = h0
      s.barriers.push_back(std::make_shared<HalfSpace>(nrm, d, kappa, offset));
      VectorXd grad = VectorXd::Zero(m);
      grad.segment(offset, k) = nrm / nrm.norm();
      add_row(s, grad, (nrm.dot(p) - d) / nrm.norm(), kappa);
      break;
    }
    case 1: {  // sphere at distance ≥ radius
      const double radius = 0.1 + 0.5 * unit(rng);
      VectorXd dir = random_vector(rng, k);
      dir /= dir.norm();
      const double dist = std::sqrt(radius * radius + h0);
      const VectorXd center = p - dist * dir;
      s.barriers.push_back(std::make_shared<SphereObstacle>(center, radius, kappa, offset));
      VectorXd grad = VectorXd::Zero(m);
      grad.segment(offset, k) = 2.0 * (p - center);
      add_row(s, grad, (p - center).squaredNorm() - radius * radius, kappa);
      break;
    }
    case 2: {  // general inequality c(x) = aᵀx + ½ γ ‖x‖² − β (gradient a + γ x)
      const VectorXd a = random_vector(rng, m);
      const double gamma = unit(rng);
      const double beta = a.dot(s.x) + 0.5 * gamma * s.x.squaredNorm() - h0;
      s.barriers.push_back(std::make_shared<GeneralInequality>(
          [a, gamma, beta](const Eigen::Ref<const VectorXd>& x, GradientRef grad) {
            for (int i = 0; i < x.size(); ++i) grad(i) = a(i) + gamma * x(i);
            return a.dot(x) + 0.5 * gamma * x.squaredNorm() - beta;
          },
          m, kappa));
      add_row(s, a + gamma * s.x, h0, kappa);
      break;
    }
    default: {  // relaxed equality |aᵀx − β| ≤ ε
      const VectorXd a = random_vector(rng, m);
      const double eps = 0.01 + 0.1 * unit(rng);
      const double c0 = (2.0 * unit(rng) - 1.0) * eps;  // |c(x)| ≤ ε
      const double beta = a.dot(s.x) - c0;
      s.barriers.push_back(std::make_shared<RelaxedEquality>(
          [a, beta](const Eigen::Ref<const VectorXd>& x, GradientRef grad) {
            for (int i = 0; i < x.size(); ++i) grad(i) = a(i);
            return a.dot(x) - beta;
          },
          m, eps, kappa));
      add_row(s, -a, eps - c0, kappa);
      add_row(s, a, eps + c0, kappa);
      break;
    }
  }
}

void expect_zero_fallback(const FilterOutput& out, Status status) {
  EXPECT_EQ(out.status, status);
  EXPECT_EQ(out.u.norm(), 0.0);
  EXPECT_EQ(out.qdot.norm(), 0.0);
  EXPECT_EQ(out.u_exec.norm(), 0.0);
  EXPECT_EQ(out.hdot.norm(), 0.0);
  EXPECT_EQ(out.barrier_active.cwiseAbs().sum(), 0);
  EXPECT_EQ(out.joint_limit_active.cwiseAbs().sum(), 0);
}

}  // namespace rangeguard_test

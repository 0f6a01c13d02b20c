#pragma once
// Eigen-only helpers of the robot-layer and configuration-barrier tests: central differences and
// a check that a statement throws std::invalid_argument with a given text.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <functional>
#include <stdexcept>
#include <string>

namespace rangeguard_test {

/// Central-difference Jacobian of f: R^n -> R^m at q.
inline Eigen::MatrixXd numeric_jacobian(const std::function<Eigen::VectorXd(const Eigen::VectorXd&)>& f,
                                        const Eigen::VectorXd& q, double eps = 1e-6) {
  const Eigen::VectorXd f0 = f(q);
  Eigen::MatrixXd J(f0.size(), q.size());
  for (Eigen::Index i = 0; i < q.size(); ++i) {
    Eigen::VectorXd qp = q, qm = q;
    qp(i) += eps;
    qm(i) -= eps;
    J.col(i) = (f(qp) - f(qm)) / (2 * eps);
  }
  return J;
}

}  // namespace rangeguard_test

#define EXPECT_INVALID_ARG_WITH(stmt, text)                                                    \
  do {                                                                                         \
    try {                                                                                      \
      stmt;                                                                                    \
      ADD_FAILURE() << "no std::invalid_argument from " #stmt;                                 \
    } catch (const std::invalid_argument& e) {                                                 \
      EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << "message: " << e.what(); \
    }                                                                                          \
  } while (0)

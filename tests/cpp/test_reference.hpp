#pragma once
// Independent references and small utilities shared by the C++ tests (not the library).
#include <Eigen/Core>
#include <optional>
#include <random>
#include <stdexcept>
#include <string>

#include "rangeguard/qp.hpp"

namespace rangeguard_test {

/// Brute-force KKT enumeration: minimize ½xᵀHx + gᵀx s.t. A_eq x = b_eq, l ≤ Cx ≤ u over every
/// linearly independent active set of one-sided rows; the KKT point of least objective (the
/// unique minimizer for H ≻ 0), or nullopt when no KKT point exists (infeasible). Small sizes only.
std::optional<Eigen::VectorXd> reference_qp(const rangeguard::QpProblem& p, double tol = 1e-9);

/// rows x cols matrix of independent N(0, scale²) entries.
Eigen::MatrixXd random_matrix(std::mt19937_64& rng, int rows, int cols, double scale = 1.0);
Eigen::VectorXd random_vector(std::mt19937_64& rng, int n, double scale = 1.0);

/// The message of the std::invalid_argument that f throws, or a marker if it throws nothing/else.
template <class F>
std::string thrown_message(F&& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  } catch (...) {
    return "<other exception>";
  }
  return "<no exception>";
}

}  // namespace rangeguard_test

/// stmt throws std::invalid_argument whose message contains needle.
#define EXPECT_INVALID(stmt, needle)                                                        \
  do {                                                                                     \
    const std::string msg_ = rangeguard_test::thrown_message([&] { stmt; });                \
    EXPECT_NE(msg_, "<no exception>") << #stmt;                                             \
    EXPECT_NE(msg_, "<other exception>") << #stmt;                                          \
    EXPECT_NE(msg_.find(needle), std::string::npos) << #stmt << " -> \"" << msg_ << "\""; \
  } while (0)

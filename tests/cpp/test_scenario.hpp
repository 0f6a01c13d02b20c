#pragma once
// Random filter scenarios with closed-form barrier data, shared by the filter tests.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <random>
#include <vector>

#include "rangeguard/barriers.hpp"
#include "rangeguard/safety_filter.hpp"

namespace rangeguard_test {

/// A filter problem: J, x, u_nom, optional W and joint limits, barriers satisfied at x, and the
/// closed-form barrier data (G = ∂h/∂x, h, κ per barrier row) that the references use.
struct Scenario {
  int m = 0, n = 0;
  Eigen::MatrixXd J;
  Eigen::VectorXd x, u_nom;
  Eigen::MatrixXd W;     // empty = identity
  Eigen::VectorXd qlim;  // empty = none
  std::vector<rangeguard::BarrierPtr> barriers;
  Eigen::MatrixXd G;      // closed-form ∂h/∂x per barrier row
  Eigen::VectorXd h;      // closed-form h per barrier row
  Eigen::VectorXd kappa;  // κ per barrier row
  int expected_rank = 0;

  Eigen::MatrixXd weight() const { return W.size() ? W : Eigen::MatrixXd(Eigen::MatrixXd::Identity(m, m)); }
};

/// Appends one barrier row to the closed-form data.
void add_row(Scenario& s, const Eigen::VectorXd& grad, double h, double kappa);

/// A random barrier (half-space, sphere, general inequality or relaxed equality) satisfied at s.x
/// (h ≥ 0; h = 0 with some probability), with its closed-form rows.
void add_random_barrier(Scenario& s, std::mt19937_64& rng);

/// The documented safe fallback: zero velocities, no active rows, the given status.
void expect_zero_fallback(const rangeguard::FilterOutput& out, rangeguard::Status status);

}  // namespace rangeguard_test

#pragma once
// Decoding of filter settings and barriers for the filter harnesses.
#include <Eigen/Core>
#include <iostream>
#include <memory>
#include <vector>

#include "fuzz_input.hpp"
#include "rangeguard/barriers.hpp"
#include "rangeguard/safety_filter.hpp"

namespace rangeguard_fuzz {

/// dt, joint-rate limits, weight, rank and QP settings: usually valid, sometimes arbitrary values
/// (which the constructor must reject with std::invalid_argument).
inline void decode_common_settings(FuzzInput& in, rangeguard::FilterSettings& s) {
  const int m = s.task_dim, n = s.joint_dim;
  if (in.flag()) s.dt = in.flag() ? in.value() : 0.001 * in.integer(1, 50);
  if (in.flag()) {
    if (in.flag()) {
      s.joint_velocity_limit = in.vector(n);
    } else {
      s.joint_velocity_limit.resize(n);
      for (int i = 0; i < n; ++i) s.joint_velocity_limit(i) = 0.01 + std::abs(in.moderate());
    }
  }
  if (in.flag()) {
    if (in.flag()) {
      s.weight = in.matrix(m, m);
    } else {  // symmetric positive definite
      const Eigen::MatrixXd A = in.matrix(m, m, false);
      s.weight = A * A.transpose() + Eigen::MatrixXd::Identity(m, m);
    }
  }
  if (in.flag()) s.rank.relative_tolerance = in.value();
  if (in.flag()) s.rank.absolute_tolerance = in.value();
  s.rank.warm_start = in.flag();
  s.qp.warm_start = in.flag();
  s.allow_kappa_above_sample_bound = in.flag();
}

/// A linear user constraint c(x) = aᵀx + b (gradient a), as a C++ callback that never allocates.
inline rangeguard::ConstraintFunction linear_constraint(Eigen::VectorXd a, double b) {
  return [a, b](const Eigen::Ref<const Eigen::VectorXd>& x, rangeguard::GradientRef grad) -> double {
    const Eigen::Index k = std::min(a.size(), x.size());
    double v = b;
    for (Eigen::Index i = 0; i < k; ++i) {
      v += a(i) * x(i);
      grad(i) = a(i);
    }
    for (Eigen::Index i = k; i < grad.size(); ++i) grad(i) = 0.0;
    return v;
  };
}

/// 0-4 barriers of every kind; sizes and values sometimes invalid (constructors must throw
/// std::invalid_argument, or the filter must reject them when it is built).
inline std::vector<rangeguard::BarrierPtr> decode_barriers(FuzzInput& in, int m) {
  std::vector<rangeguard::BarrierPtr> out;
  const int count = in.integer(0, 4);
  for (int k = 0; k < count; ++k) {
    const double kappa = in.flag() ? in.value() : 0.5 + in.integer(0, 40);
    switch (in.integer(0, 3)) {
      case 0: {
        const int dim = in.integer(1, 3);
        const int offset = in.flag() ? in.integer(-3, 12) : in.integer(0, std::max(0, m - dim));
        out.push_back(std::make_shared<rangeguard::HalfSpace>(in.vector(dim, in.flag()), in.value(), kappa, offset));
        break;
      }
      case 1: {
        const int dim = in.integer(1, 3);
        const int offset = in.flag() ? in.integer(-3, 12) : in.integer(0, std::max(0, m - dim));
        const double radius = in.flag() ? in.value() : 0.01 * in.integer(1, 100);
        out.push_back(std::make_shared<rangeguard::SphereObstacle>(in.vector(dim, in.flag()), radius, kappa, offset));
        break;
      }
      case 2: {
        const int dim = in.flag() ? in.integer(1, 12) : m;
        out.push_back(std::make_shared<rangeguard::GeneralInequality>(linear_constraint(in.vector(dim), in.value()), dim, kappa));
        break;
      }
      default: {
        const int dim = in.flag() ? in.integer(1, 12) : m;
        const double eps = in.flag() ? in.value() : 0.01 * in.integer(1, 100);
        out.push_back(std::make_shared<rangeguard::RelaxedEquality>(linear_constraint(in.vector(dim), in.value()), dim, eps, kappa));
        break;
      }
    }
  }
  return out;
}

/// Prints a failing case (for the finding's report; not on any hot path).
inline void dump_case(const rangeguard::FilterSettings& s, const Eigen::MatrixXd& J, const Eigen::VectorXd& x,
                      const Eigen::VectorXd& u_nom, const rangeguard::FilterOutput& out,
                      const std::vector<rangeguard::BarrierPtr>& barriers = {}) {
  for (const auto& b : barriers) {
    Eigen::VectorXd h(b->num_rows());
    Eigen::MatrixXd G = Eigen::MatrixXd::Zero(b->num_rows(), x.size());
    const bool ok = b->evaluate(x, h, G);
    std::cerr << b->kind() << " kappa = " << b->kappa() << " ok = " << ok << " h = " << h.transpose()
              << "\n  dh/dx = " << G << "\n  -dh/dx u_exec = " << (-(G * out.u_exec)).transpose()
              << "  kappa h = " << (b->kappa() * h).transpose() << "\n";
  }
  Eigen::IOFormat f(Eigen::FullPrecision, 0, ", ", ";\n", "[", "]");
  std::cerr << "m = " << s.task_dim << ", n = " << s.joint_dim << ", dt = " << s.dt << "\nlimit = "
            << s.joint_velocity_limit.transpose().format(f) << "\nJ =\n" << J.format(f) << "\nx = "
            << x.transpose().format(f) << "\nu_nom = " << u_nom.transpose().format(f) << "\nstatus = "
            << rangeguard::to_string(out.status) << ", rank = " << out.rank << ", sigma_min = " << out.sigma_min
            << "\nu = " << out.u.transpose().format(f) << "\nqdot = " << out.qdot.transpose().format(f)
            << "\nu_exec = " << out.u_exec.transpose().format(f) << "\nh = " << out.h.transpose().format(f) << "\nslack = " << out.slack.transpose().format(f)
            << "\nhdot_certified = " << out.hdot_certified.transpose().format(f) << "\n";
}

}  // namespace rangeguard_fuzz

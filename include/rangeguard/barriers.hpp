#pragma once
/// \file barriers.hpp
/// Barrier functions of paper Table I. Each barrier contributes one or more rows
///
///     -∂h_i/∂x · u ≤ α_i(h_i(x)),    α_i(h) = κ h   (class-K, linear)
///
/// to the filter QP. Barriers are configured once (constructors validate and throw
/// std::invalid_argument); evaluate() is called every step and must not allocate.

#include <Eigen/Core>
#include <functional>
#include <memory>
#include <string>
#include <utility>

#include "rangeguard/barrier_base.hpp"
#include "rangeguard/status.hpp"

namespace rangeguard {

/// Base class of all barriers on the task state x ∈ R^m; kappa() and name() come from
/// detail::BarrierBase (the constructor refuses a κ that is not finite and > 0).
class Barrier : public detail::BarrierBase {
 public:
  Barrier(double kappa, std::string name) : BarrierBase(kappa, std::move(name)) {}
  virtual ~Barrier() = default;

  /// Rows this barrier adds (1, or 2 for a relaxed equality).
  virtual int num_rows() const noexcept = 0;
  /// Smallest task dimension m this barrier can act on (e.g. offset + block size; never overflows:
  /// the constructors refuse offsets with offset + block size > INT_MAX).
  virtual int min_task_dim() const noexcept = 0;
  /// The exact task dimension this barrier needs, or 0 if any m >= min_task_dim() works.
  /// Barriers with a user function (GeneralInequality, RelaxedEquality) need m == their task_dim:
  /// the function's gradient is a full row of length m. Filters check this when they are built.
  virtual int required_task_dim() const noexcept { return 0; }
  /// Writes h (num_rows) and ∂h/∂x (num_rows x m) at x. Returns false if the values
  /// are not finite (a user callback may produce NaN); never throws.
  virtual bool evaluate(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> h,
                        Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept = 0;
  /// Same as evaluate(), with the reason of a failure: None on success, BarrierNotFinite for
  /// non-finite values, BarrierCallbackFailed when a user constraint function threw. The filters call this.
  virtual InputError evaluate_checked(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> h,
                                      Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept {
    return evaluate(x, h, dh_dx) ? InputError::None : InputError::BarrierNotFinite;
  }
  /// Short kind name for messages and reports ("sphere", "half_space", ...).
  virtual const char* kind() const noexcept = 0;
};

/// A one-row barrier on the block p = x[offset : offset + size] of the task vector (SphereObstacle,
/// HalfSpace). Offsets < 0 or with offset + size > INT_MAX are refused.
class BlockBarrier : public Barrier {
 public:
  int num_rows() const noexcept final { return 1; }
  int min_task_dim() const noexcept final { return offset_ + block_size_; }
  const char* kind() const noexcept final { return kind_; }
  /// Where the block starts in x.
  int offset() const { return offset_; }

 protected:
  /// block: the vector that sets the block's size (the centre, the normal), checked here (size >= 1,
  /// finite entries, the offset); kind (a string literal, returned by kind()) and block_name for the
  /// messages.
  BlockBarrier(double kappa, std::string name, const Eigen::VectorXd& block, int offset, const char* kind,
               const char* block_name);

 private:
  int offset_;
  int block_size_;
  const char* kind_;
};

/// Sphere obstacle on the position block p = x[offset : offset + dim]:
///     h = ‖p − c‖² − ρ²,   ∂h/∂p = 2 (p − c)ᵀ.
/// The constructor refuses radius or |center| entries above kMaxSphereCoordinate (ρ² would overflow
/// and every step would be InvalidInput).
class SphereObstacle final : public BlockBarrier {
 public:
  /// Largest accepted radius and |center| entry.
  static constexpr double kMaxSphereCoordinate = 1e150;
  SphereObstacle(Eigen::VectorXd center, double radius, double kappa, int offset = 0,
                 std::string name = "sphere");
  bool evaluate(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> h,
                Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept override;
  const Eigen::VectorXd& center() const { return center_; }
  double radius() const { return radius_; }

 private:
  Eigen::VectorXd center_;
  double radius_;
};

/// Half-space ("virtual wall") nᵀp ≥ d on p = x[offset : offset + dim]:
///     h = nᵀp − d with n normalized at construction (d is scaled with it),  ∂h/∂p = nᵀ.
/// The normal is normalized without overflow or underflow (any finite nonzero normal, e.g. (1e200, 0),
/// gives a unit normal).
class HalfSpace final : public BlockBarrier {
 public:
  HalfSpace(Eigen::VectorXd normal, double d, double kappa, int offset = 0,
            std::string name = "half_space");
  bool evaluate(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> h,
                Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept override;
  /// The unit normal n.
  const Eigen::VectorXd& normal() const { return normal_; }
  /// d / |n| of the constructor's (n, d).
  double d() const { return d_; }

 private:
  Eigen::VectorXd normal_;
  double d_;
};

/// User constraint function: returns c(x) and writes ∂c/∂x (1 x m, as a vector of size m).
/// Must not allocate if the filter is used in a real-time loop.
/// The gradient view may be strided (it is a row of the filter's constraint matrix).
using GradientRef = Eigen::Ref<Eigen::VectorXd, 0, Eigen::InnerStride<>>;
using ConstraintFunction = std::function<double(const Eigen::Ref<const Eigen::VectorXd>& x, GradientRef gradient)>;

/// A barrier from a user constraint function on the whole task vector (GeneralInequality,
/// RelaxedEquality): task_dim is exact (the function's gradient is a full row of ∂h/∂x).
/// evaluate_checked() zeroes the rows, calls the function with the first row as its gradient and leaves the
/// rest to write_rows(); on a size mismatch (StateSize) or an exception of the function
/// (BarrierCallbackFailed) h is NaN and the rows are zero. evaluate() is evaluate_checked() == None.
class FunctionBarrier : public Barrier {
 public:
  int min_task_dim() const noexcept final { return task_dim_; }
  int required_task_dim() const noexcept final { return task_dim_; }
  const char* kind() const noexcept final { return kind_; }
  int task_dim() const noexcept { return task_dim_; }
  const ConstraintFunction& function() const noexcept { return c_; }
  bool evaluate(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> h,
                Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept final;
  InputError evaluate_checked(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> h,
                              Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept final;

 protected:
  /// Checks c (not empty) and task_dim (>= 1); kind is a string literal, returned by kind().
  FunctionBarrier(ConstraintFunction c, int task_dim, double kappa, std::string name, const char* kind);
  /// Writes h (num_rows) and the rows of ∂h/∂x from the function's value c and the gradient it wrote
  /// to the first row of dh_dx. Returns whether they are finite.
  virtual bool write_rows(double c, Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept = 0;

 private:
  ConstraintFunction c_;
  int task_dim_;
  const char* kind_;
};

/// General inequality c(x) ≥ 0 (paper eq. 26-27): h = c(x).
/// task_dim must equal the task_dim of every filter the barrier is used in (checked when the filter
/// is built): the gradient the function writes is a full row of ∂h/∂x. An exception thrown by the
/// function is caught; the step then fails with InputError::BarrierCallbackFailed.
class GeneralInequality final : public FunctionBarrier {
 public:
  GeneralInequality(ConstraintFunction c, int task_dim, double kappa, std::string name = "inequality");
  int num_rows() const noexcept override { return 1; }

 protected:
  bool write_rows(double c, Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept override;
};

/// Relaxed equality |c(x)| ≤ ε (paper eq. 28-29): two rows h₊ = ε − c, h₋ = ε + c.
/// Same task_dim and exception rules as GeneralInequality.
class RelaxedEquality final : public FunctionBarrier {
 public:
  RelaxedEquality(ConstraintFunction c, int task_dim, double epsilon, double kappa,
                  std::string name = "equality");
  int num_rows() const noexcept override { return 2; }
  double epsilon() const { return epsilon_; }

 protected:
  bool write_rows(double c, Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept override;

 private:
  double epsilon_;
};

using BarrierPtr = std::shared_ptr<const Barrier>;

}  // namespace rangeguard

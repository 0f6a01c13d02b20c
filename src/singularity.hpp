#pragma once
// Internal helpers of SafetyFilter's singularity robustness and warnings (not installed); the math
// is derived in docs/singularity.md.
#include <Eigen/Core>

#include "rangeguard/range_basis.hpp"
#include "rangeguard/filter_settings.hpp"

namespace rangeguard::detail {

/// Checks SafetyFilterSettings::singularity against the rest of the settings; throws
/// std::invalid_argument naming the field and what is allowed.
void validate_singularity(const SafetyFilterSettings& s);

/// σ_r, the smallest singular value counted in the rank (0 for rank 0).
double sigma_range_min(const RangeBasis& basis) noexcept;

/// Damping of direction i: λ_i = λ (region ε = 0), or λ √(1 − (σ_i/ε)²) for σ_i < ε and 0 elsewhere.
double direction_damping(double sigma, double lambda, double region) noexcept;

/// Damped execution in the RangeSpace variable y (docs/singularity.md): for the r range directions,
/// with λ_i = direction_damping(σ_i, λ, ε) and a_i = σ_i / √(σ_i² + λ_i²),
///   task_map(:, i)  = a_i u_i                     (u_exec = U_r diag(a) y = J q̇)
///   joint_map(:, i) = a_i v_i / σ_i = v_i / √(σ_i² + λ_i²)   (q̇)
///   effort(i)       = λ_i² / (σ_i² + λ_i²)        (½ Σ λ_i² (v_iᵀq̇)² = ½ Σ effort_i y_i²)
/// so that ½‖u_exec − u_nom‖²_W + ½ Σ λ_i² (v_iᵀq̇)² = ½ yᵀ(diag(a) U_rᵀ W U_r diag(a) + diag(effort)) y − ...
/// (identity Hessian for W = I; a_i = 1, effort_i = 0 exactly where λ_i = 0). Writes the first r
/// columns / entries; never allocates.
void damped_range_maps(const RangeBasis& basis, double lambda, double region, Eigen::Ref<Eigen::MatrixXd> task_map,
                       Eigen::Ref<Eigen::MatrixXd> joint_map, Eigen::Ref<Eigen::VectorXd> effort) noexcept;

/// FilterWarning bits of a step: NearSingular from σ_r (when J was decomposed), JointRateExtreme from
/// the command q̇ (when there is one) against warning_joint_rate, or the joint-velocity limits where
/// it is empty.
unsigned singularity_warnings(const SafetyFilterSettings& s, bool decomposed, double sigma_r,
                              const Eigen::Ref<const Eigen::VectorXd>* qdot) noexcept;

}  // namespace rangeguard::detail

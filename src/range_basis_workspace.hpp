#pragma once
// RangeBasis's factors, caches and work memory (not installed). The public header holds only a
// pointer to it (RangeBasis::Workspace); range_basis.cpp is its only user.
#include <Eigen/Core>
#include <atomic>

#include "rangeguard/range_basis.hpp"

namespace rangeguard {

struct RangeBasis::Workspace {
  // State of a cache formed on first use after compute(): 0 stale, 1 being formed by one reader,
  // 2 valid. Copies of a basis copy a valid cache and otherwise start stale.
  struct CacheState {
    mutable std::atomic<int> value{2};
    CacheState() = default;
    CacheState(const CacheState& o) noexcept : value(o.value.load() == 2 ? 2 : 0) {}
    CacheState& operator=(const CacheState& o) noexcept {
      value.store(o.value.load() == 2 ? 2 : 0);
      return *this;
    }
    bool valid() const noexcept { return value.load(std::memory_order_acquire) == 2; }
    void set(bool is_valid) noexcept { value.store(is_valid ? 2 : 0, std::memory_order_release); }
    /// Runs form() once if stale; concurrent callers wait until the one that runs it is done.
    template <typename Form>
    void form_once(Form&& form) const noexcept {
      if (valid()) return;
      int expected = 0;
      if (value.compare_exchange_strong(expected, 1, std::memory_order_acq_rel)) {
        form();
        value.store(2, std::memory_order_release);
        return;
      }
      while (!valid()) {
      }  // another reader is forming it (a few hundred flops)
    }
  };

  int calls_since_reorthonormalization = 0;
  bool warm = false;
  CacheState pinv_state;   // pinv
  CacheState range_state;  // U's first rank columns (stale only after a QR-path compute() with m ≥ n)
  CacheState sigma_state;  // sigma (stale only after a QR-path compute())
  // State of U's complement columns r..m−1 (m > n only; always valid otherwise).
  // Uprev holds the last completed U, of rank prev_rank: the candidates for the next completion.
  CacheState complement_state;
  int prev_rank = 0;
  double input_scale = 1.0;  // power of two applied to J before the iteration
  // W = [A; Acc], column by column: A = Jᵀ U (n x m) for m <= n, J V (m x n) for m > n, stacked on
  // Acc, the k x k accumulated rotations (U or V), so one rotation updates a contiguous column.
  // Wsorted: the columns of W in decreasing-σ order (swapped with W after each decomposition).
  Eigen::MatrixXd W, Wsorted, AccWork, AccWork2, VSinv;
  // QR path: QR (max(m, n) x p) holds R (zeros below its diagonal), Vqr the Householder vectors
  // at full length (v_j zero above entry j, 1 at it), tau their factors; Rwork (p x p) holds R⁻¹
  // during compute() and the copy of R that singular_values() orthogonalizes.
  Eigen::MatrixXd QR, Vqr;
  Eigen::VectorXd tau;
  Eigen::MatrixXd U, Uprev, pinv, Rwork;
  Eigen::VectorXd sigma, sv_norms;
  Eigen::VectorXd norms;
  Eigen::VectorXd c;
  Eigen::VectorXi order;
};

}  // namespace rangeguard

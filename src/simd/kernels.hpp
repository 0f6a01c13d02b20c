#pragma once
// The SIMD kernels of the filters, the range basis, the configuration barriers and the robot model,
// each beside its scalar reference (not installed). A kernel performs the same floating-point
// operations in the same order as its reference: its two SSE2 lanes are two of the reference's
// independent sums (even and odd rows, two columns, two rows), so the results agree bit for bit
// (tests/cpp/test_simd_kernels.cpp checks every pair on random inputs and odd sizes). Without SSE2 a
// kernel is its reference. A size given as a template parameter (kLen, kRows > 0) is one of the fixed
// shapes of fixed_shapes.hpp, which the compiler then unrolls; 0 takes the run-time size.
//
// Matrices are column-major: element (i, j) of a matrix with column stride ld is data[i + j * ld].
#include <algorithm>
#include <cmath>
#include <cstddef>

#include "sse2.hpp"

// Kernels are forced inline: each replaces a loop that was written in place, and the sizes its
// caller knows at compile time must reach its loops.
#if defined(__GNUC__) || defined(__clang__)
#define RANGEGUARD_KERNEL inline __attribute__((always_inline))
#else
#define RANGEGUARD_KERNEL inline
#endif

namespace rangeguard::simd {

using Index = std::ptrdiff_t;

// ---- Scans ----

/// One pass over a rows x cols matrix: true when every entry is finite, and then max_abs = the
/// largest magnitude. Neither result depends on the order: the sum of x · 0 is 0 exactly when every x
/// is finite (NaN propagates, inf · 0 is NaN), and the maximum of magnitudes is the same in any order
/// (max_abs is unspecified when the result is false).
RANGEGUARD_KERNEL bool scan_entries_scalar(const double* data, Index rows, Index cols, Index ld, double& max_abs) noexcept {
  double nonfinite = 0.0, amax = 0.0;
  for (Index c = 0; c < cols; ++c) {
    const double* col = data + c * ld;
    for (Index r = 0; r < rows; ++r) {
      nonfinite += col[r] * 0.0;
      amax = std::max(amax, std::abs(col[r]));
    }
  }
  max_abs = amax;
  return nonfinite == 0.0;
}
/// scan_entries_scalar, SSE2 pairs down each column.
RANGEGUARD_KERNEL bool scan_entries(const double* data, Index rows, Index cols, Index ld, double& max_abs) noexcept {
#if RANGEGUARD_SSE2
  double nonfinite = 0.0, amax = 0.0;
  const __m128d abs_mask = detail::abs_mask_pd();
  __m128d nf2 = _mm_setzero_pd(), max2 = _mm_setzero_pd();
  for (Index c = 0; c < cols; ++c) {
    const double* col = data + c * ld;
    Index r = 0;
    for (; r + 1 < rows; r += 2) {
      const __m128d x = _mm_loadu_pd(col + r);
      nf2 = _mm_add_pd(nf2, _mm_mul_pd(x, _mm_setzero_pd()));
      max2 = _mm_max_pd(max2, _mm_and_pd(x, abs_mask));
    }
    for (; r < rows; ++r) {
      nonfinite += col[r] * 0.0;
      amax = std::max(amax, std::abs(col[r]));
    }
  }
  double lanes[2];
  _mm_storeu_pd(lanes, nf2);
  nonfinite += lanes[0] + lanes[1];
  _mm_storeu_pd(lanes, max2);
  amax = std::max(amax, std::max(lanes[0], lanes[1]));
  max_abs = amax;
  return nonfinite == 0.0;
#else
  return scan_entries_scalar(data, rows, cols, ld, max_abs);
#endif
}

/// True when every entry of a rows x cols matrix has |v| <= limit (false for NaN).
RANGEGUARD_KERNEL bool all_within_scalar(const double* data, Index rows, Index cols, Index ld, double limit) noexcept {
  bool ok = true;
  for (Index j = 0; j < cols; ++j)
    for (Index i = 0; i < rows; ++i) ok = ok && std::abs(data[j * ld + i]) <= limit;
  return ok;
}
/// all_within_scalar, SSE2 pairs down each column.
RANGEGUARD_KERNEL bool all_within(const double* data, Index rows, Index cols, Index ld, double limit) noexcept {
#if RANGEGUARD_SSE2
  const __m128d abs_mask = detail::abs_mask_pd();
  const __m128d lim = _mm_set1_pd(limit);
  __m128d ok = _mm_castsi128_pd(_mm_set1_epi64x(-1));
  bool ok_tail = true;
  for (Index j = 0; j < cols; ++j) {
    const double* col = data + j * ld;
    Index i = 0;
    for (; i + 1 < rows; i += 2) ok = _mm_and_pd(ok, _mm_cmple_pd(_mm_and_pd(_mm_loadu_pd(col + i), abs_mask), lim));
    if (i < rows) ok_tail = ok_tail && std::abs(col[i]) <= limit;
  }
  return ok_tail && _mm_movemask_pd(ok) == 3;
#else
  return all_within_scalar(data, rows, cols, ld, limit);
#endif
}

// ---- Dot products and vector updates ----

/// Σ a_i b_i over len entries: the even and the odd entries in two sums, added, then the last entry
/// of an odd length.
template <int kLen>
RANGEGUARD_KERNEL double dot_pairs_scalar(const double* __restrict a, const double* __restrict b, int len_rt) noexcept {
  const int len = kLen > 0 ? kLen : len_rt;
  int i = 0;
  double s0 = 0.0, s1 = 0.0;
  for (; i + 1 < len; i += 2) {
    s0 += a[i] * b[i];
    s1 += a[i + 1] * b[i + 1];
  }
  double s = s0 + s1;
  if (i < len) s += a[i] * b[i];
  return s;
}
/// Σ a_i b_i over len entries as the Jacobi iteration sums it: the even entries (and the last entry
/// of an odd length) in one sum, the odd ones in another, then the two added.
template <int kLen>
RANGEGUARD_KERNEL double dot_even_odd_scalar(const double* __restrict a, const double* __restrict b, int len_rt) noexcept {
  const int len = kLen > 0 ? kLen : len_rt;
  double g0 = 0.0, g1 = 0.0;
  int r = 0;
  for (; r + 1 < len; r += 2) {
    g0 += a[r] * b[r];
    g1 += a[r + 1] * b[r + 1];
  }
  if (r < len) g0 += a[r] * b[r];
  return g0 + g1;
}

/// Where a sum of even and odd entries takes the last entry of an odd length: after the two sums
/// are added (dot_pairs_scalar), or into the even sum before (dot_even_odd_scalar).
enum class OddLast { AfterSum, IntoEvenSum };

/// dot_pairs_scalar (kOdd = AfterSum) or dot_even_odd_scalar (IntoEvenSum), the even and the odd
/// sums in the two lanes of one SSE2 register, the last entry added in the reference's order.
template <int kLen, OddLast kOdd>
RANGEGUARD_KERNEL double dot_two_lanes(const double* __restrict a, const double* __restrict b, int len_rt) noexcept {
#if RANGEGUARD_SSE2
  const int len = kLen > 0 ? kLen : len_rt;
  int i = 0;
  __m128d acc = _mm_setzero_pd();
  for (; i + 1 < len; i += 2) acc = _mm_add_pd(acc, _mm_mul_pd(_mm_loadu_pd(a + i), _mm_loadu_pd(b + i)));
  double even = _mm_cvtsd_f64(acc);
  const double odd = _mm_cvtsd_f64(_mm_unpackhi_pd(acc, acc));
  if constexpr (kOdd == OddLast::AfterSum) {
    double s = even + odd;
    if (i < len) s += a[i] * b[i];
    return s;
  } else {
    if (i < len) even += a[i] * b[i];
    return even + odd;
  }
#else
  if constexpr (kOdd == OddLast::AfterSum)
    return dot_pairs_scalar<kLen>(a, b, len_rt);
  else
    return dot_even_odd_scalar<kLen>(a, b, len_rt);
#endif
}

/// dot_pairs_scalar, the two sums in the two lanes of one SSE2 register.
template <int kLen>
RANGEGUARD_KERNEL double dot_pairs(const double* __restrict a, const double* __restrict b, int len) noexcept {
  return dot_two_lanes<kLen, OddLast::AfterSum>(a, b, len);
}
/// dot_even_odd_scalar, the two sums in the two lanes of one SSE2 register.
template <int kLen>
RANGEGUARD_KERNEL double dot_even_odd(const double* __restrict a, const double* __restrict b, int len) noexcept {
  return dot_two_lanes<kLen, OddLast::IntoEvenSum>(a, b, len);
}

/// y ← y − w x over len entries.
template <int kLen>
RANGEGUARD_KERNEL void sub_scaled_scalar(double* __restrict y, double w, const double* __restrict x, int len_rt) noexcept {
  const int len = kLen > 0 ? kLen : len_rt;
  for (int i = 0; i < len; ++i) y[i] -= w * x[i];
}
/// sub_scaled_scalar, two entries at a time.
template <int kLen>
RANGEGUARD_KERNEL void sub_scaled(double* __restrict y, double w, const double* __restrict x, int len_rt) noexcept {
  const int len = kLen > 0 ? kLen : len_rt;
  int i = 0;
#if RANGEGUARD_SSE2
  const __m128d ww = _mm_set1_pd(w);
  for (; i + 1 < len; i += 2) _mm_storeu_pd(y + i, _mm_sub_pd(_mm_loadu_pd(y + i), _mm_mul_pd(ww, _mm_loadu_pd(x + i))));
#endif
  for (; i < len; ++i) y[i] -= w * x[i];
}

/// y = s x over len entries.
RANGEGUARD_KERNEL void scale_into_scalar(double* __restrict y, double s, const double* __restrict x, int len) noexcept {
  for (int i = 0; i < len; ++i) y[i] = s * x[i];
}
/// scale_into_scalar, two entries at a time.
RANGEGUARD_KERNEL void scale_into(double* __restrict y, double s, const double* __restrict x, int len) noexcept {
  int i = 0;
#if RANGEGUARD_SSE2
  const __m128d s2 = _mm_set1_pd(s);
  for (; i + 1 < len; i += 2) _mm_storeu_pd(y + i, _mm_mul_pd(s2, _mm_loadu_pd(x + i)));
#endif
  for (; i < len; ++i) y[i] = s * x[i];
}

/// y = x over len entries.
RANGEGUARD_KERNEL void copy_scalar(double* __restrict y, const double* __restrict x, int len) noexcept {
  for (int i = 0; i < len; ++i) y[i] = x[i];
}
/// copy_scalar, two entries at a time.
RANGEGUARD_KERNEL void copy(double* __restrict y, const double* __restrict x, int len) noexcept {
  int i = 0;
#if RANGEGUARD_SSE2
  for (; i + 1 < len; i += 2) _mm_storeu_pd(y + i, _mm_loadu_pd(x + i));
#endif
  for (; i < len; ++i) y[i] = x[i];
}

/// The plane rotation of the Jacobi iteration on two columns of length len:
/// (x, y) ← (c x − s y, s x + c y), and for c = 1 (every rotation near convergence) (x − s y, s x + y),
/// the same results without the products by c, which are exact then.
template <int kLen>
RANGEGUARD_KERNEL void rotate_scalar(double* __restrict x, double* __restrict y, double c, double s, int len_rt) noexcept {
  const int len = kLen > 0 ? kLen : len_rt;
  if (c == 1.0) {
    for (int r = 0; r < len; ++r) {
      const double a = x[r], b = y[r];
      x[r] = a - s * b;
      y[r] = s * a + b;
    }
  } else {
    for (int r = 0; r < len; ++r) {
      const double a = x[r], b = y[r];
      x[r] = c * a - s * b;
      y[r] = s * a + c * b;
    }
  }
}
/// rotate_scalar, two rows at a time.
template <int kLen>
RANGEGUARD_KERNEL void rotate(double* __restrict x, double* __restrict y, double c, double s, int len_rt) noexcept {
  const int len = kLen > 0 ? kLen : len_rt;
  int r = 0;
  if (c == 1.0) {
#if RANGEGUARD_SSE2
    const __m128d ss = _mm_set1_pd(s);
    for (; r + 1 < len; r += 2) {
      const __m128d a = _mm_loadu_pd(x + r), b = _mm_loadu_pd(y + r);
      _mm_storeu_pd(x + r, _mm_sub_pd(a, _mm_mul_pd(ss, b)));
      _mm_storeu_pd(y + r, _mm_add_pd(_mm_mul_pd(ss, a), b));
    }
#endif
    for (; r < len; ++r) {
      const double a = x[r], b = y[r];
      x[r] = a - s * b;
      y[r] = s * a + b;
    }
  } else {
#if RANGEGUARD_SSE2
    const __m128d cc = _mm_set1_pd(c), ss = _mm_set1_pd(s);
    for (; r + 1 < len; r += 2) {
      const __m128d a = _mm_loadu_pd(x + r), b = _mm_loadu_pd(y + r);
      _mm_storeu_pd(x + r, _mm_sub_pd(_mm_mul_pd(cc, a), _mm_mul_pd(ss, b)));
      _mm_storeu_pd(y + r, _mm_add_pd(_mm_mul_pd(ss, a), _mm_mul_pd(cc, b)));
    }
#endif
    for (; r < len; ++r) {
      const double a = x[r], b = y[r];
      x[r] = c * a - s * b;
      y[r] = s * a + c * b;
    }
  }
}

// ---- Matrix-vector products ----

/// y = A x by columns (rows x cols, y may not alias x): y_i = 0 + A(i,0) x_0 + A(i,1) x_1 + …, every
/// product rounded, added in the order k = 0, 1, … At the filters' sizes this plain loop is cheaper
/// than Eigen's dynamic-size matrix-vector kernel, whose setup dominates such small products.
/// kUpper (with kRows > 0): A is upper triangular (zeros below the diagonal) and column k adds to rows
/// 0..k only: each y_i is the full sum less the exact zero products A(i, k) x_k, k < i.
template <int kRows, bool kUpper = false>
RANGEGUARD_KERNEL void matvec_columns_scalar(const double* A, Index ld, Index rows_rt, Index cols, const double* x,
                                  double* out) noexcept {
  static_assert(!kUpper || kRows > 0, "the triangular product has compile-time rows");
  if constexpr (kRows > 0) {
    double s[kRows] = {};
    for (Index k = 0; k < cols; ++k) {
      const double* a = A + k * ld;
      const double w = x[k];
      const int rows = kUpper && k + 1 < kRows ? static_cast<int>(k + 1) : kRows;
      for (int i = 0; i < rows; ++i) s[i] += a[i] * w;
    }
    for (int i = 0; i < kRows; ++i) out[i] = s[i];
  } else {
    for (Index i = 0; i < rows_rt; ++i) out[i] = 0.0;
    for (Index k = 0; k < cols; ++k) {
      const double* a = A + k * ld;
      const double w = x[k];
      for (Index i = 0; i < rows_rt; ++i) out[i] += a[i] * w;
    }
  }
}
/// matvec_columns_scalar with the rows in pairs, one register each (an odd last row on its own), the
/// sums in registers. With kUpper column k adds to the row pairs up to the one holding row k, i.e. also
/// the exact zero product A(k + 1, k) x_k where k is even: the same sums up to the sign of a zero.
template <int kRows, bool kUpper = false>
RANGEGUARD_KERNEL void matvec_columns(const double* A, Index ld, Index rows_rt, Index cols, const double* x, double* out) noexcept {
  static_assert(!kUpper || kRows > 0, "the triangular product has compile-time rows");
#if RANGEGUARD_SSE2
  if constexpr (kRows > 0) {
    constexpr int kPairs = kRows / 2;
    __m128d s[kPairs > 0 ? kPairs : 1];
    for (int p = 0; p < kPairs; ++p) s[p] = _mm_setzero_pd();
    double last = 0.0;
    for (Index k = 0; k < cols; ++k) {
      const double* a = A + k * ld;
      const __m128d w = _mm_set1_pd(x[k]);
      const int pairs = kUpper && k / 2 + 1 < kPairs ? static_cast<int>(k / 2 + 1) : kPairs;
      for (int p = 0; p < pairs; ++p) s[p] = _mm_add_pd(s[p], _mm_mul_pd(_mm_loadu_pd(a + 2 * p), w));
      if constexpr (kRows % 2 == 1)
        if (!kUpper || k >= kRows - 1) last += a[kRows - 1] * x[k];
    }
    for (int p = 0; p < kPairs; ++p) _mm_storeu_pd(out + 2 * p, s[p]);
    if constexpr (kRows % 2 == 1) out[kRows - 1] = last;
    return;
  }
#endif
  matvec_columns_scalar<kRows, kUpper>(A, ld, rows_rt, cols, x, out);
}

/// y = Aᵀ x (A rows x cols, y of size cols): y_i = 0 + A(0,i) x_0 + A(1,i) x_1 + …
RANGEGUARD_KERNEL void matvec_transposed_scalar(const double* A, Index ld, int rows, int cols, const double* x,
                                     double* out) noexcept {
  for (int i = 0; i < cols; ++i) {
    const double* ai = A + i * ld;
    double v = 0.0;
    for (int t = 0; t < rows; ++t) v += ai[t] * x[t];
    out[i] = v;
  }
}
/// matvec_transposed_scalar with columns i, i + 1 of A side by side in one register.
RANGEGUARD_KERNEL void matvec_transposed(const double* A, Index ld, int rows, int cols, const double* x, double* out) noexcept {
  int i = 0;
#if RANGEGUARD_SSE2
  for (; i + 1 < cols; i += 2) {
    const double* ai = A + i * ld;
    __m128d v = _mm_setzero_pd();
    for (int t = 0; t < rows; ++t)
      v = _mm_add_pd(v, _mm_mul_pd(_mm_loadh_pd(_mm_load_sd(ai + t), ai + ld + t), _mm_set1_pd(x[t])));
    _mm_storeu_pd(out + i, v);
  }
#endif
  for (; i < cols; ++i) {
    const double* ai = A + i * ld;
    double v = 0.0;
    for (int t = 0; t < rows; ++t) v += ai[t] * x[t];
    out[i] = v;
  }
}

/// y = A x (rows x cols, cols ≥ 1) summed from the first product: y_r = A(r,0) x_0 + A(r,1) x_1 + …
/// (the rounding of A.row(r).dot(x); unlike matvec_columns no leading 0 +, which keeps a −0).
RANGEGUARD_KERNEL void matvec_rows_scalar(const double* A, Index ld, Index rows, Index cols, const double* x,
                               double* out) noexcept {
  for (Index r = 0; r < rows; ++r) {
    double s = A[r] * x[0];
    for (Index j = 1; j < cols; ++j) s += A[r + j * ld] * x[j];
    out[r] = s;
  }
}
/// matvec_rows_scalar, two rows at a time (loaded down the columns).
RANGEGUARD_KERNEL void matvec_rows(const double* A, Index ld, Index rows, Index cols, const double* x, double* out) noexcept {
  Index r = 0;
#if RANGEGUARD_SSE2
  for (; r + 2 <= rows; r += 2) {
    __m128d s = _mm_mul_pd(_mm_loadu_pd(A + r), _mm_set1_pd(x[0]));
    for (Index j = 1; j < cols; ++j) s = _mm_add_pd(s, _mm_mul_pd(_mm_loadu_pd(A + j * ld + r), _mm_set1_pd(x[j])));
    _mm_storeu_pd(out + r, s);
  }
#endif
  for (; r < rows; ++r) {
    double s = A[r] * x[0];
    for (Index j = 1; j < cols; ++j) s += A[r + j * ld] * x[j];
    out[r] = s;
  }
}

// ---- Matrix products ----

/// C = −G T (G rows x inner, T inner x cols, inner ≥ 1): C(i, j) = −(G(i,0) T(0,j) + G(i,1) T(1,j) + …),
/// summed in the order k = 0, 1, … as Eigen's coefficient-based product of these sizes does.
RANGEGUARD_KERNEL void negated_product_scalar(const double* G, Index ldg, int rows, const double* T, Index ldt, int cols,
                                   int inner, double* C, Index ldc) noexcept {
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < cols; ++j) {
      const double* tj = T + j * ldt;
      double s = G[i] * tj[0];
      for (int k = 1; k < inner; ++k) s += G[i + k * ldg] * tj[k];
      C[i + j * ldc] = -s;
    }
}
/// negated_product_scalar two rows at a time, and an odd last row two columns at a time.
RANGEGUARD_KERNEL void negated_product(const double* G, Index ldg, int rows, const double* T, Index ldt, int cols, int inner,
                            double* C, Index ldc) noexcept {
  int pairs_end = 0;
#if RANGEGUARD_SSE2
  const __m128d sign = _mm_set1_pd(-0.0);
  pairs_end = rows - rows % 2;
  for (int j = 0; j < cols; ++j) {
    const double* tj = T + j * ldt;
    for (int i = 0; i < pairs_end; i += 2) {
      __m128d s = _mm_mul_pd(_mm_loadu_pd(G + i), _mm_set1_pd(tj[0]));
      for (int k = 1; k < inner; ++k) s = _mm_add_pd(s, _mm_mul_pd(_mm_loadu_pd(G + i + k * ldg), _mm_set1_pd(tj[k])));
      _mm_storeu_pd(C + i + j * ldc, _mm_xor_pd(s, sign));
    }
  }
#endif
  for (int i = pairs_end; i < rows; ++i) {
    int j = 0;
#if RANGEGUARD_SSE2
    for (; j + 1 < cols; j += 2) {
      const double *t0 = T + j * ldt, *t1 = t0 + ldt;
      __m128d s = _mm_mul_pd(_mm_set1_pd(G[i]), _mm_loadh_pd(_mm_load_sd(t0), t1));
      for (int k = 1; k < inner; ++k)
        s = _mm_add_pd(s, _mm_mul_pd(_mm_set1_pd(G[i + k * ldg]), _mm_loadh_pd(_mm_load_sd(t0 + k), t1 + k)));
      s = _mm_xor_pd(s, sign);
      _mm_storel_pd(C + i + j * ldc, s);
      _mm_storeh_pd(C + i + (j + 1) * ldc, s);
    }
#endif
    for (; j < cols; ++j) {
      const double* tj = T + j * ldt;
      double s = G[i] * tj[0];
      for (int k = 1; k < inner; ++k) s += G[i + k * ldg] * tj[k];
      C[i + j * ldc] = -s;
    }
  }
}

/// A = −D W (D rows x n, W n x cols), each entry summed from 0 in the order j = 0, 1, …; with
/// upper_triangular (W has zeros below its diagonal) column c sums only j ≤ c (the terms it skips
/// are products with exact zeros). Returns false when an entry is not finite.
RANGEGUARD_KERNEL bool negated_product_checked_scalar(const double* D, Index ds, Index rows, Index n, const double* W, Index js,
                                           Index cols, bool upper_triangular, double* A, Index lda) noexcept {
  bool finite = true;
  for (Index c = 0; c < cols; ++c) {
    double* a = A + c * lda;
    const double* w = W + c * js;
    const Index jend = upper_triangular ? std::min(n, c + 1) : n;
    for (Index r = 0; r < rows; ++r) {
      double s = 0.0;
      for (Index j = 0; j < jend; ++j) s += D[j * ds + r] * w[j];
      a[r] = -s;
      finite = finite && std::isfinite(s);
    }
  }
  return finite;
}
/// negated_product_checked_scalar four rows of two columns at a time, the sums in registers, so that
/// each pair of D's entries is loaded once for both columns; the finiteness of those blocks is the
/// sum of 0 · A(r, c) over their entries (0 unless one of them is infinite or NaN).
RANGEGUARD_KERNEL bool negated_product_checked(const double* D, Index ds, Index rows, Index n, const double* W, Index js,
                                    Index cols, bool upper_triangular, double* A, Index lda) noexcept {
#if RANGEGUARD_SSE2
  const bool tri = upper_triangular;
  bool finite = true;
  Index c = 0;
  const __m128d sign = _mm_set1_pd(-0.0), zero = _mm_setzero_pd();
  __m128d zeros = zero;  // Σ 0 · A(r, c) over the entries of the blocks
  const Index R = rows, R4 = R - R % 4;
  for (; c + 2 <= cols; c += 2) {
    double* a = A + c * lda;
    double* b = A + (c + 1) * lda;
    const double* w0 = W + c * js;
    const double* w1 = w0 + js;
    const Index jend = tri ? std::min(n, c + 2) : n;  // (column c's term j = c + 1 is a zero)
    for (Index r = 0; r < R4; r += 4) {
      __m128d s0 = zero, s1 = zero, t0 = zero, t1 = zero;
      for (Index j = 0; j < jend; ++j) {
        const double* d = D + j * ds + r;
        const __m128d d0 = _mm_loadu_pd(d), d1 = _mm_loadu_pd(d + 2);
        const __m128d u = _mm_set1_pd(w0[j]), v = _mm_set1_pd(w1[j]);
        s0 = _mm_add_pd(s0, _mm_mul_pd(d0, u));
        s1 = _mm_add_pd(s1, _mm_mul_pd(d1, u));
        t0 = _mm_add_pd(t0, _mm_mul_pd(d0, v));
        t1 = _mm_add_pd(t1, _mm_mul_pd(d1, v));
      }
      zeros = _mm_add_pd(zeros, _mm_add_pd(_mm_add_pd(_mm_mul_pd(s0, zero), _mm_mul_pd(s1, zero)),
                                           _mm_add_pd(_mm_mul_pd(t0, zero), _mm_mul_pd(t1, zero))));
      _mm_storeu_pd(a + r, _mm_xor_pd(s0, sign));
      _mm_storeu_pd(a + r + 2, _mm_xor_pd(s1, sign));
      _mm_storeu_pd(b + r, _mm_xor_pd(t0, sign));
      _mm_storeu_pd(b + r + 2, _mm_xor_pd(t1, sign));
    }
    for (Index r = R4; r < R; ++r) {
      double s = 0.0, t = 0.0;
      for (Index j = 0; j < jend; ++j) {
        s += D[j * ds + r] * w0[j];
        t += D[j * ds + r] * w1[j];
      }
      a[r] = -s;
      b[r] = -t;
      finite = finite && std::isfinite(s) && std::isfinite(t);
    }
  }
  if (c < cols) {  // the last of an odd number of columns: two rows at a time
    double* a = A + c * lda;
    const double* w = W + c * js;
    const Index jend = tri ? std::min(n, c + 1) : n;
    Index r = 0;
    for (; r + 2 <= R; r += 2) {
      __m128d s0 = zero;
      for (Index j = 0; j < jend; ++j) s0 = _mm_add_pd(s0, _mm_mul_pd(_mm_loadu_pd(D + j * ds + r), _mm_set1_pd(w[j])));
      zeros = _mm_add_pd(zeros, _mm_mul_pd(s0, zero));
      _mm_storeu_pd(a + r, _mm_xor_pd(s0, sign));
    }
    for (; r < R; ++r) {
      double s = 0.0;
      for (Index j = 0; j < jend; ++j) s += D[j * ds + r] * w[j];
      a[r] = -s;
      finite = finite && std::isfinite(s);
    }
  }
  double z[2];
  _mm_storeu_pd(z, zeros);
  return finite && z[0] == 0.0 && z[1] == 0.0;
#else
  return negated_product_checked_scalar(D, ds, rows, n, W, js, cols, upper_triangular, A, lda);
#endif
}

/// The sums of the configuration rows' verification for the B rows i0 … i0 + B − 1 (B = 1 or 2) of G
/// (ng columns) and of R (nr columns): Σ_j G(i, j) q_j, Σ_j |G(i, j) q_j|, Σ_j |R(i, j)| and
/// Σ_j R(i, j)², each summed from 0 in the order j = 0, 1, …
template <int B>
RANGEGUARD_KERNEL void row_sums_scalar(const double* G, Index ldg, Index ng, const double* q, const double* R, Index ldr,
                            Index nr, double* gq, double* gq_abs, double* r_abs, double* r_sq) noexcept {
  static_assert(B == 1 || B == 2, "one row, or two side by side");
  for (int t = 0; t < B; ++t) {
    double a = 0.0, b = 0.0, c = 0.0, d = 0.0;
    for (Index j = 0; j < ng; ++j) {
      a += G[t + j * ldg] * q[j];
      b += std::abs(G[t + j * ldg] * q[j]);
    }
    for (Index j = 0; j < nr; ++j) {
      c += std::abs(R[t + j * ldr]);
      d += R[t + j * ldr] * R[t + j * ldr];
    }
    gq[t] = a;
    gq_abs[t] = b;
    r_abs[t] = c;
    r_sq[t] = d;
  }
}
/// row_sums_scalar<2> with the two rows side by side in one register, loaded down the columns
/// (contiguous) instead of along a row (strided).
RANGEGUARD_KERNEL void row_pair_sums(const double* G, Index ldg, Index ng, const double* q, const double* R, Index ldr, Index nr,
                          double* gq, double* gq_abs, double* r_abs, double* r_sq) noexcept {
#if RANGEGUARD_SSE2
  const __m128d abs_mask = detail::abs_mask_pd();
  __m128d a = _mm_setzero_pd(), b = _mm_setzero_pd(), c = _mm_setzero_pd(), d = _mm_setzero_pd();
  for (Index j = 0; j < ng; ++j) {
    const __m128d p = _mm_mul_pd(_mm_loadu_pd(G + j * ldg), _mm_set1_pd(q[j]));
    a = _mm_add_pd(a, p);
    b = _mm_add_pd(b, _mm_and_pd(p, abs_mask));
  }
  for (Index j = 0; j < nr; ++j) {
    const __m128d r = _mm_loadu_pd(R + j * ldr);
    c = _mm_add_pd(c, _mm_and_pd(r, abs_mask));
    d = _mm_add_pd(d, _mm_mul_pd(r, r));
  }
  _mm_storeu_pd(gq, a);
  _mm_storeu_pd(gq_abs, b);
  _mm_storeu_pd(r_abs, c);
  _mm_storeu_pd(r_sq, d);
#else
  row_sums_scalar<2>(G, ldg, ng, q, R, ldr, nr, gq, gq_abs, r_abs, r_sq);
#endif
}

// ---- Kinematics ----

/// Two columns of a link point's linear Jacobian: with (v, ω) a joint's world Jacobian column
/// (6 entries: linear, angular), p the frame's origin and r the point's offset from it (world axes),
/// out = (v − p × ω) + ω × r, each cross product by its scalar formula
/// (a × b = (a₁b₂ − a₂b₁, a₂b₀ − a₀b₂, a₀b₁ − a₁b₀), as Eigen's cross of 3-vectors). a, b: the two
/// columns; oa, ob: their 3 outputs.
RANGEGUARD_KERNEL void point_jacobian_pair_scalar(const double* p, const double* r, const double* a, const double* b, double* oa,
                                       double* ob) noexcept {
  const double* col[2] = {a, b};
  double* out[2] = {oa, ob};
  for (int t = 0; t < 2; ++t) {
    const double* c = col[t];
    const double w0 = c[3], w1 = c[4], w2 = c[5];
    const double v0 = c[0] - (p[1] * w2 - p[2] * w1);
    const double v1 = c[1] - (p[2] * w0 - p[0] * w2);
    const double v2 = c[2] - (p[0] * w1 - p[1] * w0);
    out[t][0] = v0 + (w1 * r[2] - w2 * r[1]);
    out[t][1] = v1 + (w2 * r[0] - w0 * r[2]);
    out[t][2] = v2 + (w0 * r[1] - w1 * r[0]);
  }
}
/// point_jacobian_pair_scalar with the two columns in the two lanes.
RANGEGUARD_KERNEL void point_jacobian_pair(const double* p, const double* r, const double* a, const double* b, double* oa,
                                double* ob) noexcept {
#if RANGEGUARD_SSE2
  const __m128d p0 = _mm_set1_pd(p[0]), p1 = _mm_set1_pd(p[1]), p2 = _mm_set1_pd(p[2]);
  const __m128d r0 = _mm_set1_pd(r[0]), r1 = _mm_set1_pd(r[1]), r2 = _mm_set1_pd(r[2]);
  const __m128d w0 = _mm_set_pd(b[3], a[3]), w1 = _mm_set_pd(b[4], a[4]), w2 = _mm_set_pd(b[5], a[5]);
  // v = v_world − p × w, then v + w × r
  const __m128d v0 = _mm_sub_pd(_mm_set_pd(b[0], a[0]), _mm_sub_pd(_mm_mul_pd(p1, w2), _mm_mul_pd(p2, w1)));
  const __m128d v1 = _mm_sub_pd(_mm_set_pd(b[1], a[1]), _mm_sub_pd(_mm_mul_pd(p2, w0), _mm_mul_pd(p0, w2)));
  const __m128d v2 = _mm_sub_pd(_mm_set_pd(b[2], a[2]), _mm_sub_pd(_mm_mul_pd(p0, w1), _mm_mul_pd(p1, w0)));
  const __m128d o0 = _mm_add_pd(v0, _mm_sub_pd(_mm_mul_pd(w1, r2), _mm_mul_pd(w2, r1)));
  const __m128d o1 = _mm_add_pd(v1, _mm_sub_pd(_mm_mul_pd(w2, r0), _mm_mul_pd(w0, r2)));
  const __m128d o2 = _mm_add_pd(v2, _mm_sub_pd(_mm_mul_pd(w0, r1), _mm_mul_pd(w1, r0)));
  _mm_storel_pd(oa, o0);
  _mm_storel_pd(oa + 1, o1);
  _mm_storel_pd(oa + 2, o2);
  _mm_storeh_pd(ob, o0);
  _mm_storeh_pd(ob + 1, o1);
  _mm_storeh_pd(ob + 2, o2);
#else
  point_jacobian_pair_scalar(p, r, a, b, oa, ob);
#endif
}

}  // namespace rangeguard::simd

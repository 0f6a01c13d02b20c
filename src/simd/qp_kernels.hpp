#pragma once
// The dense kernels of the QP solver (src/qp.cpp) on raw pointers, at the solver's sizes (n, q <= 12
// variables and active rows, a few dozen rows of C).
//
// Why plain loops: at these sizes Eigen's dynamic-size expressions spend more on alignment peeling
// than on the arithmetic. Why these summation orders: each kernel's order is part of the solver's
// output (the solver's results are compared bit for bit between builds), so a kernel may be made
// faster only by a change that keeps every floating-point operation and its order.
//
// Each SSE2 kernel sits beside its scalar reference (`*_scalar`), which performs the same operations
// in the same order: the two lanes of a register are two rows of the scalar loop, so the results
// agree bitwise (tests/cpp/test_simd_qp_kernels.cpp checks that on random inputs and odd sizes).
// Without SSE2 (RANGEGUARD_SSE2 = 0) the kernels are their scalar references.
#include <cmath>
#include <cstddef>

#include "kernels.hpp"  // RANGEGUARD_KERNEL, dot_even_odd_scalar
#include "sse2.hpp"

namespace rangeguard::simd::qp {

/// Plane rotation that maps (a, b) to (h, 0): c = a/h, s = b/h, h = sqrt(a² + b²).
/// Plain sqrt instead of std::hypot: several times faster, and the entries it sees (entries of
/// J = L⁻ᵀ Q and of Jᵀ n with |n| = 1) are far from overflow.
inline void givens(double a, double b, double& c, double& s, double& h) noexcept {
  h = std::sqrt(a * a + b * b);
  c = a / h;
  s = b / h;
}

/// Rotates two columns of length n: p <- c p + s q, q <- -s p + c q (p, q the columns' first entries).
inline void rotate_columns(double* __restrict p, double* __restrict q, int n, double c, double s) noexcept {
  for (int i = 0; i < n; ++i) {
    const double a = p[i], b = q[i];
    p[i] = c * a + s * b;
    q[i] = -s * a + c * b;
  }
}

/// True when the n entries of v are all finite. x * 0 is 0 for finite x and NaN for ±inf and NaN,
/// so the sum is 0 exactly when all entries are finite (no early exit). Four independent sums: one
/// chain of dependent additions would cost an add latency per entry.
inline bool all_finite(const double* v, std::ptrdiff_t n) noexcept {
  double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0;
  std::ptrdiff_t i = 0;
  for (; i + 3 < n; i += 4) {
    a0 += v[i] * 0.0;
    a1 += v[i + 1] * 0.0;
    a2 += v[i + 2] * 0.0;
    a3 += v[i + 3] * 0.0;
  }
  for (; i < n; ++i) a0 += v[i] * 0.0;
  return (a0 + a1) + (a2 + a3) == 0.0;
}

/// all_finite of a rows × cols column-major block with outer stride `stride` (one run when contiguous).
inline bool all_finite(const double* d, std::ptrdiff_t rows, std::ptrdiff_t cols, std::ptrdiff_t stride) noexcept {
  if (stride == rows || cols <= 1) return all_finite(d, rows * cols);
  bool ok = true;
  for (std::ptrdiff_t j = 0; j < cols; ++j) ok &= all_finite(d + j * stride, rows);
  return ok;
}

/// all_finite for the short vectors of the active-set phase (x, the multipliers): one sum, inlined.
inline bool all_finite_small(const double* v, int n) noexcept {
  double a = 0.0;
  for (int i = 0; i < n; ++i) a += v[i] * 0.0;
  return a == 0.0;
}

/// Σ a_i b_i as two partial sums (even and odd i, the last entry of an odd n in the even one), added
/// at the end: simd::dot_even_odd_scalar at run-time length.
inline double dot(const double* __restrict a, const double* __restrict b, int n) noexcept {
  return dot_even_odd_scalar<0>(a, b, n);
}

/// y += alpha x.
inline void axpy(double alpha, const double* __restrict x, double* __restrict y, int n) noexcept {
  for (int i = 0; i < n; ++i) y[i] += alpha * x[i];
}

/// acc += x² entrywise.
inline void add_squares(const double* __restrict x, double* __restrict acc, int n) noexcept {
  for (int i = 0; i < n; ++i) acc[i] += x[i] * x[i];
}

/// Scalar reference of squares_and_products: for rows j < rows of the column-major M (n >= 1 columns,
/// outer stride `stride`), acc[j] = Σ_k M(j,k)² and y[j] = Σ_k x[k] M(j,k), both summed in k order
/// from the k = 0 product (the same operations as acc = M(:,0)², y = x[0] M(:,0), then += column by
/// column).
inline void squares_and_products_scalar(const double* M, std::ptrdiff_t stride, const double* x, int n, int rows,
                                        double* __restrict acc, double* __restrict y) noexcept {
  for (int j = 0; j < rows; ++j) {
    double c = M[j];
    double a = c * c, v = x[0] * c;
    for (int k = 1; k < n; ++k) {
      c = M[k * stride + j];
      a += c * c;
      v += x[k] * c;
    }
    acc[j] = a;
    y[j] = v;
  }
}

/// squares_and_products_scalar with the rows in SSE2 registers across the columns: blocks of four rows
/// (two row pairs share each broadcast of x[k], which a row pair alone would load once per pair), then
/// one pair, then the odd last row by the scalar loop. Bitwise equal to the scalar reference.
inline void squares_and_products(const double* M, std::ptrdiff_t stride, const double* x, int n, int rows,
                                 double* __restrict acc, double* __restrict y) noexcept {
  int j = 0;
#if RANGEGUARD_SSE2
  for (; j + 3 < rows; j += 4) {
    __m128d c = _mm_loadu_pd(M + j), e = _mm_loadu_pd(M + j + 2), xk = _mm_set1_pd(x[0]);
    __m128d a = _mm_mul_pd(c, c), b = _mm_mul_pd(e, e);
    __m128d v = _mm_mul_pd(xk, c), w = _mm_mul_pd(xk, e);
    for (int k = 1; k < n; ++k) {
      c = _mm_loadu_pd(M + k * stride + j);
      e = _mm_loadu_pd(M + k * stride + j + 2);
      xk = _mm_set1_pd(x[k]);
      a = _mm_add_pd(a, _mm_mul_pd(c, c));
      b = _mm_add_pd(b, _mm_mul_pd(e, e));
      v = _mm_add_pd(v, _mm_mul_pd(xk, c));
      w = _mm_add_pd(w, _mm_mul_pd(xk, e));
    }
    _mm_storeu_pd(acc + j, a);
    _mm_storeu_pd(acc + j + 2, b);
    _mm_storeu_pd(y + j, v);
    _mm_storeu_pd(y + j + 2, w);
  }
  for (; j + 1 < rows; j += 2) {
    __m128d c = _mm_loadu_pd(M + j);
    __m128d a = _mm_mul_pd(c, c);
    __m128d v = _mm_mul_pd(_mm_set1_pd(x[0]), c);
    for (int k = 1; k < n; ++k) {
      c = _mm_loadu_pd(M + k * stride + j);
      a = _mm_add_pd(a, _mm_mul_pd(c, c));
      v = _mm_add_pd(v, _mm_mul_pd(_mm_set1_pd(x[k]), c));
    }
    _mm_storeu_pd(acc + j, a);
    _mm_storeu_pd(y + j, v);
  }
#endif
  squares_and_products_scalar(M + j, stride, x, n, rows - j, acc + j, y + j);
}

/// Scalar reference of scaled_products: y[j] = (Σ_k x[k] M(j, perm[k])) * scale[j] for j < rows
/// (n >= 1; the sum from the k = 0 product in k order, as y = x[0] M(:,perm[0]), then += column by
/// column). Returns whether every y[j] is finite (a sum of y * 0, as all_finite: each term is 0 or
/// NaN, so the answer does not depend on the order of that sum).
RANGEGUARD_KERNEL bool scaled_products_scalar(const double* M, std::ptrdiff_t stride, const int* perm, const double* x,
                                              int n, int rows, const double* scale, double* __restrict y) noexcept {
  double bad = 0.0;
  for (int j = 0; j < rows; ++j) {
    double v = x[0] * M[perm[0] * stride + j];
    for (int k = 1; k < n; ++k) v += x[k] * M[perm[k] * stride + j];
    v *= scale[j];
    y[j] = v;
    bad += v * 0.0;
  }
  return bad == 0.0;
}

/// scaled_products_scalar with the rows in SSE2 registers across the columns (four-row blocks sharing
/// each broadcast of x[k], then a pair, then the odd last row by the scalar loop), the scaling and the
/// finiteness sum folded in. Bitwise equal to the scalar reference, and the same finiteness answer.
inline bool scaled_products(const double* M, std::ptrdiff_t stride, const int* perm, const double* x, int n, int rows,
                            const double* scale, double* __restrict y) noexcept {
  int j = 0;
  double bad = 0.0;
#if RANGEGUARD_SSE2
  __m128d bad2 = _mm_setzero_pd();
  for (; j + 3 < rows; j += 4) {
    const double* m0 = M + perm[0] * stride + j;
    __m128d xk = _mm_set1_pd(x[0]);
    __m128d v = _mm_mul_pd(xk, _mm_loadu_pd(m0)), w = _mm_mul_pd(xk, _mm_loadu_pd(m0 + 2));
    for (int k = 1; k < n; ++k) {
      const double* mk = M + perm[k] * stride + j;
      xk = _mm_set1_pd(x[k]);
      v = _mm_add_pd(v, _mm_mul_pd(xk, _mm_loadu_pd(mk)));
      w = _mm_add_pd(w, _mm_mul_pd(xk, _mm_loadu_pd(mk + 2)));
    }
    v = _mm_mul_pd(v, _mm_loadu_pd(scale + j));
    w = _mm_mul_pd(w, _mm_loadu_pd(scale + j + 2));
    _mm_storeu_pd(y + j, v);
    _mm_storeu_pd(y + j + 2, w);
    bad2 = _mm_add_pd(bad2, _mm_add_pd(_mm_mul_pd(v, _mm_setzero_pd()), _mm_mul_pd(w, _mm_setzero_pd())));
  }
  for (; j + 1 < rows; j += 2) {
    __m128d v = _mm_mul_pd(_mm_set1_pd(x[0]), _mm_loadu_pd(M + perm[0] * stride + j));
    for (int k = 1; k < n; ++k) v = _mm_add_pd(v, _mm_mul_pd(_mm_set1_pd(x[k]), _mm_loadu_pd(M + perm[k] * stride + j)));
    v = _mm_mul_pd(v, _mm_loadu_pd(scale + j));
    _mm_storeu_pd(y + j, v);
    bad2 = _mm_add_pd(bad2, _mm_mul_pd(v, _mm_setzero_pd()));
  }
  bad = _mm_cvtsd_f64(bad2) + _mm_cvtsd_f64(_mm_unpackhi_pd(bad2, bad2));
#endif
  // the rows left (all of them without SSE2) by the scalar reference; its finiteness answer joins
  // this one's (each a sum of 0s and NaNs: the order does not matter)
  const bool rest_finite = scaled_products_scalar(M + j, stride, perm, x, n, rows - j, scale + j, y + j);
  return rest_finite && bad == 0.0;
}

}  // namespace rangeguard::simd::qp

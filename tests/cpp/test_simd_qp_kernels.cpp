// Tests of src/simd/qp_kernels.hpp: every SSE2 kernel of the QP solver against its scalar reference,
// bit for bit, on random inputs of every row count up to 19 (odd counts, remainders of the four-row
// blocks and of the row pairs), column counts 1..12, strided matrices, permuted columns, and inputs
// with inf and NaN for the finiteness answers.
//
// Random tests take --count=N (cases per size, replacing the default) and --seed=S.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <numeric>
#include <random>
#include <vector>

#include "simd/qp_kernels.hpp"
#include "test_support.hpp"

namespace {

namespace k = rangeguard::simd::qp;

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Values of several magnitudes and signs, so that rounding differs between summation orders.
std::vector<double> random_values(std::mt19937_64& rng, std::size_t count) {
  std::uniform_real_distribution<double> mantissa(-1.0, 1.0);
  std::uniform_int_distribution<int> exponent(-20, 20);
  std::vector<double> v(count);
  for (double& e : v) e = std::ldexp(mantissa(rng), exponent(rng));
  return v;
}

// Bitwise equality of two arrays of doubles (NaN payloads and the sign of zero included).
::testing::AssertionResult same_bits(const double* a, const double* b, int n) {
  for (int i = 0; i < n; ++i) {
    std::uint64_t x, y;
    std::memcpy(&x, a + i, sizeof x);
    std::memcpy(&y, b + i, sizeof y);
    if (x != y)
      return ::testing::AssertionFailure() << "entry " << i << " of " << n << ": " << a[i] << " vs " << b[i];
  }
  return ::testing::AssertionSuccess();
}

TEST(SimdQpKernels, SquaresAndProductsMatchScalarBitwise) {
  std::mt19937_64 rng(rangeguard_test::seed());
  const int cases = rangeguard_test::count(20);
  for (int rows = 0; rows <= 19; ++rows) {
    for (int n = 1; n <= 12; ++n) {
      for (int extra : {0, 3}) {  // contiguous columns, then an outer stride of rows + 3
        const std::ptrdiff_t stride = rows + extra;
        for (int c = 0; c < cases; ++c) {
          const std::vector<double> M = random_values(rng, static_cast<std::size_t>(stride) * n + 1);
          const std::vector<double> x = random_values(rng, n);
          std::vector<double> acc(rows + 1, -1.0), y(rows + 1, -1.0), acc_ref(rows + 1, -2.0), y_ref(rows + 1, -2.0);
          k::squares_and_products(M.data(), stride, x.data(), n, rows, acc.data(), y.data());
          k::squares_and_products_scalar(M.data(), stride, x.data(), n, rows, acc_ref.data(), y_ref.data());
          ASSERT_TRUE(same_bits(acc.data(), acc_ref.data(), rows)) << "acc, rows " << rows << ", n " << n;
          ASSERT_TRUE(same_bits(y.data(), y_ref.data(), rows)) << "y, rows " << rows << ", n " << n;
          EXPECT_EQ(acc[rows], -1.0) << "wrote past rows";
          EXPECT_EQ(y[rows], -1.0) << "wrote past rows";
        }
      }
    }
  }
}

TEST(SimdQpKernels, SquaresAndProductsPropagateNonFiniteLikeScalar) {
  std::mt19937_64 rng(rangeguard_test::seed() + 1);
  const int rows = 11, n = 7;
  for (double bad : {kInf, -kInf, kNaN}) {
    for (int at = 0; at < rows * n; at += 5) {
      std::vector<double> M = random_values(rng, static_cast<std::size_t>(rows) * n);
      const std::vector<double> x = random_values(rng, n);
      M[at] = bad;
      std::vector<double> acc(rows), y(rows), acc_ref(rows), y_ref(rows);
      k::squares_and_products(M.data(), rows, x.data(), n, rows, acc.data(), y.data());
      k::squares_and_products_scalar(M.data(), rows, x.data(), n, rows, acc_ref.data(), y_ref.data());
      for (int j = 0; j < rows; ++j) {  // (NaN payloads are not part of the contract)
        EXPECT_EQ(std::isnan(acc[j]), std::isnan(acc_ref[j]));
        EXPECT_EQ(std::isnan(y[j]), std::isnan(y_ref[j]));
        if (!std::isnan(acc[j])) EXPECT_TRUE(same_bits(&acc[j], &acc_ref[j], 1));
        if (!std::isnan(y[j])) EXPECT_TRUE(same_bits(&y[j], &y_ref[j], 1));
      }
    }
  }
}

TEST(SimdQpKernels, ScaledProductsMatchScalarBitwise) {
  std::mt19937_64 rng(rangeguard_test::seed() + 2);
  const int cases = rangeguard_test::count(20);
  for (int rows = 0; rows <= 19; ++rows) {
    for (int n = 1; n <= 12; ++n) {
      for (int extra : {0, 2}) {
        const std::ptrdiff_t stride = rows + extra;
        for (int c = 0; c < cases; ++c) {
          const std::vector<double> M = random_values(rng, static_cast<std::size_t>(stride) * n + 1);
          const std::vector<double> x = random_values(rng, n);
          const std::vector<double> scale = random_values(rng, rows + 1);
          std::vector<int> perm(n);
          std::iota(perm.begin(), perm.end(), 0);
          std::shuffle(perm.begin(), perm.end(), rng);
          std::vector<double> y(rows + 1, -1.0), y_ref(rows + 1, -2.0);
          const bool ok = k::scaled_products(M.data(), stride, perm.data(), x.data(), n, rows, scale.data(), y.data());
          const bool ok_ref =
              k::scaled_products_scalar(M.data(), stride, perm.data(), x.data(), n, rows, scale.data(), y_ref.data());
          ASSERT_TRUE(same_bits(y.data(), y_ref.data(), rows)) << "rows " << rows << ", n " << n;
          EXPECT_TRUE(ok);
          EXPECT_TRUE(ok_ref);
          EXPECT_EQ(y[rows], -1.0) << "wrote past rows";
        }
      }
    }
  }
}

TEST(SimdQpKernels, ScaledProductsFinitenessMatchesScalar) {
  std::mt19937_64 rng(rangeguard_test::seed() + 3);
  for (int rows : {1, 2, 3, 4, 5, 8, 9}) {
    const int n = 6;
    std::vector<int> perm(n);
    std::iota(perm.begin(), perm.end(), 0);
    for (double bad : {kInf, -kInf, kNaN, 1e300}) {  // 1e300 · 1e300 overflows in the product
      for (int at = 0; at < rows; ++at) {
        std::vector<double> M = random_values(rng, static_cast<std::size_t>(rows) * n);
        std::vector<double> x = random_values(rng, n);
        const std::vector<double> scale = random_values(rng, rows);
        M[2 * rows + at] = bad;
        if (bad == 1e300) x[2] = 1e300;
        std::vector<double> y(rows), y_ref(rows);
        const bool ok = k::scaled_products(M.data(), rows, perm.data(), x.data(), n, rows, scale.data(), y.data());
        const bool ok_ref =
            k::scaled_products_scalar(M.data(), rows, perm.data(), x.data(), n, rows, scale.data(), y_ref.data());
        EXPECT_FALSE(ok) << "rows " << rows << ", bad entry at row " << at;
        EXPECT_EQ(ok, ok_ref);
        for (int j = 0; j < rows; ++j) EXPECT_EQ(std::isfinite(y[j]), std::isfinite(y_ref[j]));
      }
    }
  }
}

// The scalar helpers the solver's steps share: plain values against a straightforward evaluation.
TEST(SimdQpKernels, ScalarHelpers) {
  std::mt19937_64 rng(rangeguard_test::seed() + 4);
  for (int n = 0; n <= 13; ++n) {
    const std::vector<double> a = random_values(rng, n), b = random_values(rng, n);
    double s0 = 0.0, s1 = 0.0;  // the documented order: even and odd partial sums
    for (int i = 0; i < n; ++i) (i % 2 == 0 ? s0 : s1) += a[i] * b[i];
    const double ref = s0 + s1;
    const double got = k::dot(a.data(), b.data(), n);
    EXPECT_TRUE(same_bits(&got, &ref, 1)) << "dot, n " << n;
    EXPECT_TRUE(k::all_finite(a.data(), n));
    EXPECT_TRUE(k::all_finite_small(a.data(), n));
    for (int at = 0; at < n; ++at) {
      std::vector<double> v = a;
      v[at] = at % 2 ? kInf : kNaN;
      EXPECT_FALSE(k::all_finite(v.data(), n));
      EXPECT_FALSE(k::all_finite_small(v.data(), n));
      EXPECT_FALSE(k::all_finite(v.data(), 1, n, 1));  // one row of n columns
    }
  }
}

}  // namespace

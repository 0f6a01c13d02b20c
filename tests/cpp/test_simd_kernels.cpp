// The SIMD kernels of src/simd/kernels.hpp against their scalar references, bit for bit, on random
// inputs (--count, --seed) at every size from 0 to 13 (odd sizes and the fixed shapes included),
// column strides larger than the row count, and the compile-time sizes of src/simd/fixed_shapes.hpp.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "simd/fixed_shapes.hpp"
#include "simd/kernels.hpp"
#include "test_support.hpp"

namespace {

using rangeguard_test::count;
using rangeguard_test::seed;
namespace simd = rangeguard::simd;

constexpr int kMaxSize = 13;

std::uint64_t bits(double v) {
  std::uint64_t b;
  std::memcpy(&b, &v, sizeof b);
  return b;
}

// Same bits, entry by entry (NaN payloads included).
::testing::AssertionResult same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return ::testing::AssertionFailure() << "sizes " << a.size() << " and " << b.size();
  for (std::size_t i = 0; i < a.size(); ++i)
    if (bits(a[i]) != bits(b[i]))
      return ::testing::AssertionFailure() << "entry " << i << ": " << a[i] << " and " << b[i];
  return ::testing::AssertionSuccess();
}

struct Random {
  std::mt19937_64 gen{seed()};
  // Magnitudes over many binades, both signs, some exact zeros (signed), so that the order of the
  // sums matters to the last bit.
  double value() {
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    std::uniform_int_distribution<int> e(-20, 20), zero(0, 15);
    const int z = zero(gen);
    if (z == 0) return 0.0;
    if (z == 1) return -0.0;
    return std::ldexp(u(gen), e(gen));
  }
  std::vector<double> vec(std::size_t n) {
    std::vector<double> v(n);
    for (double& x : v) x = value();
    return v;
  }
  int size(int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(gen); }
};

TEST(SimdKernels, ScanEntries) {
  Random r;
  for (int t = 0; t < count(200); ++t)
    for (int rows = 0; rows <= kMaxSize; ++rows) {
      const int cols = r.size(0, 9), ld = rows + r.size(0, 2);
      std::vector<double> a = r.vec(static_cast<std::size_t>(ld) * cols + 1);
      if (t % 7 == 3 && !a.empty()) a[r.size(0, static_cast<int>(a.size()) - 1)] = std::numeric_limits<double>::quiet_NaN();
      if (t % 7 == 5 && !a.empty()) a[r.size(0, static_cast<int>(a.size()) - 1)] = -std::numeric_limits<double>::infinity();
      double m1 = -1.0, m2 = -1.0;
      const bool f1 = simd::scan_entries(a.data(), rows, cols, ld, m1);
      const bool f2 = simd::scan_entries_scalar(a.data(), rows, cols, ld, m2);
      ASSERT_EQ(f1, f2) << rows << " x " << cols;
      if (f1) ASSERT_EQ(bits(m1), bits(m2)) << rows << " x " << cols;
      const double limit = std::ldexp(1.0, r.size(-2, 21));
      ASSERT_EQ(simd::all_within(a.data(), rows, cols, ld, limit), simd::all_within_scalar(a.data(), rows, cols, ld, limit));
    }
}

template <int kLen>
void check_dots(Random& r, int len) {
  const std::vector<double> a = r.vec(len + 1), b = r.vec(len + 1);
  EXPECT_EQ(bits(simd::dot_pairs<kLen>(a.data(), b.data(), len)), bits(simd::dot_pairs_scalar<kLen>(a.data(), b.data(), len)))
      << "dot_pairs<" << kLen << "> " << len;
  EXPECT_EQ(bits(simd::dot_even_odd<kLen>(a.data(), b.data(), len)),
            bits(simd::dot_even_odd_scalar<kLen>(a.data(), b.data(), len)))
      << "dot_even_odd<" << kLen << "> " << len;
  const double w = r.value();
  std::vector<double> y1 = r.vec(len + 1), y2 = y1;
  simd::sub_scaled<kLen>(y1.data(), w, a.data(), len);
  simd::sub_scaled_scalar<kLen>(y2.data(), w, a.data(), len);
  EXPECT_TRUE(same_bits(y1, y2)) << "sub_scaled<" << kLen << "> " << len;
  std::vector<double> x1 = a, z1 = b, x2 = a, z2 = b;
  for (double c : {1.0, r.value()}) {
    const double s = r.value();
    simd::rotate<kLen>(x1.data(), z1.data(), c, s, len);
    simd::rotate_scalar<kLen>(x2.data(), z2.data(), c, s, len);
    EXPECT_TRUE(same_bits(x1, x2) && same_bits(z1, z2)) << "rotate<" << kLen << "> " << len << " c = " << c;
  }
}

TEST(SimdKernels, DotsAndUpdates) {
  Random r;
  for (int t = 0; t < count(200); ++t) {
    for (int len = 0; len <= kMaxSize; ++len) {
      check_dots<0>(r, len);
      const double s = r.value();
      const std::vector<double> x = r.vec(len);
      std::vector<double> y1(len + 1, 7.0), y2 = y1;
      simd::scale_into(y1.data(), s, x.data(), len);
      simd::scale_into_scalar(y2.data(), s, x.data(), len);
      EXPECT_TRUE(same_bits(y1, y2)) << "scale_into " << len;
      simd::copy(y1.data(), x.data(), len);
      simd::copy_scalar(y2.data(), x.data(), len);
      EXPECT_TRUE(same_bits(y1, y2)) << "copy " << len;
    }
    // The compile-time lengths the library instantiates (fixed_shapes.hpp and the QR's tails).
    check_dots<9>(r, 9);
    check_dots<7>(r, 7);
    check_dots<6>(r, 6);
    check_dots<5>(r, 5);
    check_dots<3>(r, 3);
    check_dots<16>(r, 16);
    check_dots<11>(r, 11);
    check_dots<13>(r, 13);
    check_dots<12>(r, 12);
    check_dots<14>(r, 14);
  }
}

template <int kRows, bool kUpper = false>
void check_matvec(Random& r, int rows, int cols) {
  const int ld = rows + r.size(0, 2);
  std::vector<double> A = r.vec(static_cast<std::size_t>(ld) * cols + 1);
  if (kUpper)  // zeros below the diagonal
    for (int k = 0; k < cols; ++k)
      for (int i = k + 1; i < rows; ++i) A[i + static_cast<std::size_t>(k) * ld] = 0.0;
  const std::vector<double> x = r.vec(cols + 1);
  std::vector<double> y1(rows + 1, 3.0), y2 = y1;
  simd::matvec_columns<kRows, kUpper>(A.data(), ld, rows, cols, x.data(), y1.data());
  simd::matvec_columns_scalar<kRows, kUpper>(A.data(), ld, rows, cols, x.data(), y2.data());
  if (!kUpper) {
    EXPECT_TRUE(same_bits(y1, y2)) << "matvec_columns<" << kRows << "> " << rows << " x " << cols;
  } else {
    // The SSE2 triangular product adds exact zero products the reference skips: the same values, up
    // to the sign of a zero (documented at the kernel).
    for (int i = 0; i <= rows; ++i) EXPECT_EQ(y1[i], y2[i]) << "matvec_columns<" << kRows << ", upper> row " << i;
  }
}

TEST(SimdKernels, MatrixVectorProducts) {
  Random r;
  for (int t = 0; t < count(100); ++t) {
    for (int rows = 0; rows <= kMaxSize; ++rows)
      for (int cols = 0; cols <= kMaxSize; ++cols) {
        check_matvec<0>(r, rows, cols);
        const int ld = rows + r.size(0, 2);
        const std::vector<double> A = r.vec(static_cast<std::size_t>(ld) * (cols + 1) + 1);
        const std::vector<double> x = r.vec(std::max(rows, cols) + 1);
        std::vector<double> y1(cols + 1, 5.0), y2 = y1;
        simd::matvec_transposed(A.data(), ld, rows, cols, x.data(), y1.data());
        simd::matvec_transposed_scalar(A.data(), ld, rows, cols, x.data(), y2.data());
        EXPECT_TRUE(same_bits(y1, y2)) << "matvec_transposed " << rows << " x " << cols;
        if (cols > 0) {
          std::vector<double> z1(rows + 1, 5.0), z2 = z1;
          simd::matvec_rows(A.data(), ld, rows, cols, x.data(), z1.data());
          simd::matvec_rows_scalar(A.data(), ld, rows, cols, x.data(), z2.data());
          EXPECT_TRUE(same_bits(z1, z2)) << "matvec_rows " << rows << " x " << cols;
        }
      }
    for (int cols = 0; cols <= 9; ++cols) {
      check_matvec<9>(r, 9, cols);
      check_matvec<7>(r, 7, cols);
      check_matvec<6>(r, 6, cols);
      check_matvec<7, true>(r, 7, cols);
      check_matvec<5, true>(r, 5, cols);
      check_matvec<6, true>(r, 6, cols);
    }
  }
}

TEST(SimdKernels, MatrixProducts) {
  Random r;
  for (int t = 0; t < count(30); ++t)
    for (int rows = 0; rows <= kMaxSize; ++rows)
      for (int cols = 0; cols <= 9; ++cols)
        for (int inner = 1; inner <= 10; inner += 3) {
          const int ldg = rows + r.size(0, 2), ldt = inner + r.size(0, 2), ldc = rows + r.size(0, 2);
          const std::vector<double> G = r.vec(static_cast<std::size_t>(ldg) * inner + 1);
          const std::vector<double> T = r.vec(static_cast<std::size_t>(ldt) * (cols + 1) + 1);
          std::vector<double> C1(static_cast<std::size_t>(ldc) * cols + 1, 2.0), C2 = C1;
          simd::negated_product(G.data(), ldg, rows, T.data(), ldt, cols, inner, C1.data(), ldc);
          simd::negated_product_scalar(G.data(), ldg, rows, T.data(), ldt, cols, inner, C2.data(), ldc);
          EXPECT_TRUE(same_bits(C1, C2)) << "negated_product " << rows << " x " << inner << " x " << cols;
          // A = −D W with the finiteness check (n = inner), full and upper triangular W.
          for (bool tri : {false, true}) {
            std::vector<double> W = T;
            if (tri)
              for (int c = 0; c < cols; ++c)
                for (int j = c + 1; j < inner; ++j) W[j + static_cast<std::size_t>(c) * ldt] = 0.0;
            std::vector<double> D = G;
            if (t % 5 == 4 && !D.empty()) D[r.size(0, static_cast<int>(D.size()) - 1)] = std::numeric_limits<double>::infinity();
            std::vector<double> A1(static_cast<std::size_t>(ldc) * cols + 1, 2.0), A2 = A1;
            const bool f1 = simd::negated_product_checked(D.data(), ldg, rows, inner, W.data(), ldt, cols, tri, A1.data(), ldc);
            const bool f2 =
                simd::negated_product_checked_scalar(D.data(), ldg, rows, inner, W.data(), ldt, cols, tri, A2.data(), ldc);
            EXPECT_EQ(f1, f2) << "negated_product_checked finiteness " << rows << " x " << inner << " x " << cols;
            // (A non-finite result is refused by the caller; its entries may then differ: the SSE2 kernel
            // adds the exact zero products of a triangular W that the reference skips.)
            if (f1)
              EXPECT_TRUE(same_bits(A1, A2)) << "negated_product_checked " << rows << " x " << inner << " x " << cols
                                           << (tri ? " upper" : "");
          }
        }
}

TEST(SimdKernels, RowSums) {
  Random r;
  for (int t = 0; t < count(300); ++t) {
    const int ng = r.size(0, kMaxSize), nr = r.size(0, kMaxSize), ldg = 2 + r.size(0, 3), ldr = 2 + r.size(0, 3);
    const std::vector<double> G = r.vec(static_cast<std::size_t>(ldg) * ng + 2), R = r.vec(static_cast<std::size_t>(ldr) * nr + 2);
    const std::vector<double> q = r.vec(ng + 1);
    std::vector<double> a1(8), a2(8);
    simd::row_pair_sums(G.data(), ldg, ng, q.data(), R.data(), ldr, nr, &a1[0], &a1[2], &a1[4], &a1[6]);
    simd::row_sums_scalar<2>(G.data(), ldg, ng, q.data(), R.data(), ldr, nr, &a2[0], &a2[2], &a2[4], &a2[6]);
    EXPECT_TRUE(same_bits(a1, a2)) << ng << ", " << nr;
  }
}

TEST(SimdKernels, PointJacobianPair) {
  Random r;
  for (int t = 0; t < count(1000); ++t) {
    const std::vector<double> p = r.vec(3), off = r.vec(3), a = r.vec(6), b = r.vec(6);
    std::vector<double> o1(6), o2(6);
    simd::point_jacobian_pair(p.data(), off.data(), a.data(), b.data(), &o1[0], &o1[3]);
    simd::point_jacobian_pair_scalar(p.data(), off.data(), a.data(), b.data(), &o2[0], &o2[3]);
    EXPECT_TRUE(same_bits(o1, o2));
  }
}

TEST(FixedShapes, Dispatch) {
  // Every listed size reaches its compile-time path, any other the run-time one (0).
  auto value = [](auto k) { return decltype(k)::value; };
  for (int n : {9, 7, 6}) EXPECT_EQ(simd::dispatch(simd::VectorLengths{}, n, value), n);
  for (int n : {0, 1, 5, 8, 10}) EXPECT_EQ(simd::dispatch(simd::VectorLengths{}, n, value), 0);
  auto shape = [](auto r, auto p) { return 100 * decltype(r)::value + decltype(p)::value; };
  EXPECT_EQ(simd::dispatch(simd::DecompositionShapes{}, 9, 7, shape), 907);
  EXPECT_EQ(simd::dispatch(simd::DecompositionShapes{}, 7, 6, shape), 706);
  EXPECT_EQ(simd::dispatch(simd::DecompositionShapes{}, 7, 9, shape), 0);
  EXPECT_EQ(simd::dispatch(simd::DecompositionShapes{}, 12, 7, shape), 0);
  EXPECT_TRUE(simd::contains(simd::TriangularJointMaps{}, 7));
  EXPECT_FALSE(simd::contains(simd::TriangularJointMaps{}, 6));
}

}  // namespace

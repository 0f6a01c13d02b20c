#pragma once
// Byte decoder shared by the libFuzzer harnesses: turns arbitrary bytes into sizes, flags and
// matrices whose entries are drawn from a mix of ordinary values and the ones that break
// numerical code (NaN, ±Inf, huge, tiny, denormal, exact zeros), with repeated rows and columns.
// Reading past the end yields zeros, so every byte string decodes to something.
#include <Eigen/Core>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>

namespace rangeguard_fuzz {

class FuzzInput {
 public:
  FuzzInput(const std::uint8_t* data, std::size_t size) : data_(data), size_(size) {}

  std::uint8_t byte() { return pos_ < size_ ? data_[pos_++] : 0; }
  bool flag() { return (byte() & 1u) != 0; }
  /// An integer in [lo, hi].
  int integer(int lo, int hi) { return lo + static_cast<int>(byte() % static_cast<unsigned>(hi - lo + 1)); }

  /// One value: mostly moderate numbers at a scale of 1e-6 ... 1e6, sometimes a special one.
  double value() {
    const std::uint8_t kind = byte();
    const double mantissa = (static_cast<int>(byte()) - 128) / 64.0;  // [-2, 2)
    switch (kind % 32) {
      case 0: return std::numeric_limits<double>::quiet_NaN();
      case 1: return std::numeric_limits<double>::infinity();
      case 2: return -std::numeric_limits<double>::infinity();
      case 3: return mantissa * 1e300;
      case 4: return mantissa * 1e-300;
      case 5: return mantissa * 4.9e-324 * 1e3;  // denormal
      case 6: return std::numeric_limits<double>::max() * (mantissa > 0 ? 1 : -1);
      case 7: return std::numeric_limits<double>::min() * mantissa;
      case 8: case 9: case 10: return 0.0;
      case 11: {  // raw bits
        std::uint64_t bits = 0;
        for (int i = 0; i < 8; ++i) bits = (bits << 8) | byte();
        double v;
        std::memcpy(&v, &bits, sizeof v);
        return v;
      }
      default: {
        const int exponent = static_cast<int>(kind % 13) - 6;  // 1e-6 ... 1e6
        return mantissa * std::pow(10.0, exponent);
      }
    }
  }

  /// A moderate finite value (for entries that must be usable, e.g. to keep a case interesting).
  double moderate() { return (static_cast<int>(byte()) - 128) / 32.0; }

  /// A rows x cols matrix; a flag byte makes some rows or columns copies of earlier ones, another
  /// scales the whole matrix by 10^k, k in [-8, 8].
  Eigen::MatrixXd matrix(int rows, int cols, bool special = true) {
    Eigen::MatrixXd M(rows, cols);
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < cols; ++j) M(i, j) = special ? value() : moderate();
    const std::uint8_t shape = byte();
    if ((shape & 1u) && rows > 1) M.row(rows - 1) = M.row(integer(0, rows - 2));
    if ((shape & 2u) && cols > 1) M.col(cols - 1) = M.col(integer(0, cols - 2));
    if (shape & 4u) M *= std::pow(10.0, integer(-8, 8));
    if ((shape & 8u) && rows > 0 && cols > 0) M.row(integer(0, rows - 1)).setZero();
    return M;
  }

  Eigen::VectorXd vector(int n, bool special = true) {
    Eigen::VectorXd v(n);
    for (int i = 0; i < n; ++i) v(i) = special ? value() : moderate();
    return v;
  }

 private:
  const std::uint8_t* data_;
  std::size_t size_;
  std::size_t pos_ = 0;
};

/// Aborts (a finding for libFuzzer) with a message when cond is false.
#define RG_FUZZ_CHECK(cond, what)                                                   \
  do {                                                                              \
    if (!(cond)) {                                                                  \
      std::fprintf(stderr, "rangeguard fuzz check failed: %s (%s:%d)\n", what, __FILE__, __LINE__); \
      std::abort();                                                                 \
    }                                                                               \
  } while (0)

}  // namespace rangeguard_fuzz

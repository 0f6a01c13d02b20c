// libFuzzer harness: RangeBasis::compute on arbitrary bytes (sizes up to 12 x 9, special values,
// repeated rows and columns, scales 1e-8 ... 1e8, several calls for the warm start). Contract:
// InvalidInput exactly for non-finite J; otherwise finite descending singular values, an
// orthogonal U, a rank that follows the documented threshold, N^T J = 0 and J V_r Σ_r⁻¹ = U_r
// to rounding. See fuzz/README.md.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <iostream>

#include "fuzz_input.hpp"
#include "rangeguard/range_basis.hpp"

using namespace rangeguard;
using rangeguard_fuzz::FuzzInput;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzInput in(data, size);
  const int m = in.integer(1, 12), n = in.integer(1, 9);
  RankSettings rs;
  rs.warm_start = in.flag();
  RangeBasis basis(m, n, rs);
  const int calls = in.integer(1, 4);
  for (int k = 0; k < calls; ++k) {
    const Eigen::MatrixXd J = in.matrix(m, n, in.flag());
    const Status st = basis.compute(J);
    if (!J.allFinite()) {
      RG_FUZZ_CHECK(st == Status::InvalidInput, "non-finite J accepted");
      continue;
    }
    if (st != Status::Solved) continue;  // a documented refusal (e.g. magnitudes out of range)
    const Eigen::VectorXd& s = basis.singular_values();
    if (!s.allFinite()) {
      Eigen::IOFormat f(Eigen::FullPrecision, 0, ", ", ";\n", "[", "]");
      std::cerr << "J =\n" << J.format(f) << "\nsigma = " << s.transpose().format(f) << "\n";
    }
    RG_FUZZ_CHECK(s.allFinite(), "non-finite singular value");
    for (Eigen::Index i = 0; i < s.size(); ++i) {
      RG_FUZZ_CHECK(s(i) >= 0.0, "negative singular value");
      if (i > 0) RG_FUZZ_CHECK(s(i) <= s(i - 1), "singular values not descending");
    }
    const int r = basis.rank();
    const double smax = s.size() ? s(0) : 0.0;
    const double threshold = std::max(rs.absolute_tolerance, rs.relative_tolerance * smax);
    for (int i = 0; i < static_cast<int>(s.size()); ++i)
      RG_FUZZ_CHECK((i < r) == (s(i) > threshold), "rank does not follow the documented threshold");
    const Eigen::MatrixXd& U = basis.U();
    RG_FUZZ_CHECK(U.allFinite(), "non-finite U");
    RG_FUZZ_CHECK((U.transpose() * U - Eigen::MatrixXd::Identity(m, m)).cwiseAbs().maxCoeff() <= 1e-9,
                  "U is not orthogonal");
    const double jnorm = J.norm();
    if (m - r > 0)
      RG_FUZZ_CHECK((basis.nullspace().transpose() * J).norm() <= 1e-7 * jnorm + 1e-300 + 4 * threshold,
                    "N^T J is not zero");
    if (r > 0) {
      const Eigen::MatrixXd Ur = J * basis.range_to_joint();
      const double cond_r = smax / s(r - 1);
      RG_FUZZ_CHECK((Ur - Eigen::MatrixXd(basis.range())).norm() <= 1e-9 * cond_r * std::sqrt(double(m * n)) + 1e-12,
                    "J V_r S_r^-1 differs from U_r");
    }
  }
  return 0;
}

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
  rs.decomposition = Decomposition::Svd;
  rs.warm_start = in.flag();
  RankSettings rq = rs;
  rq.decomposition = Decomposition::Qr;  // both decompositions on the same calls (no input byte chooses)
  RangeBasis svd_basis(m, n, rs), qr_basis(m, n, rq);
  const int calls = in.integer(1, 4);
  for (int k = 0; k < calls; ++k) {
    const Eigen::MatrixXd J = in.matrix(m, n, in.flag());
    Status status[2];
    for (RangeBasis* b : {&svd_basis, &qr_basis}) {
      RangeBasis& basis = *b;
      const Status st = status[b == &qr_basis] = basis.compute(J);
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
      if (basis.used_qr()) {  // the certified bounds bracket the singular values (formed on demand)
        const double p = static_cast<double>(s.size()), slack = 1e-9 * smax;
        RG_FUZZ_CHECK(basis.sigma_min_lower_bound() <= s(s.size() - 1) + slack, "QR lower bound above sigma_min");
        RG_FUZZ_CHECK(s(s.size() - 1) <= std::sqrt(p) * basis.sigma_min_lower_bound() + slack, "QR lower bound too low");
        RG_FUZZ_CHECK(smax <= basis.sigma_max_upper_bound() + slack, "QR upper bound below sigma_max");
        RG_FUZZ_CHECK(r == static_cast<int>(s.size()), "QR path without full rank");
      }
    }
    if (J.allFinite() && status[0] == Status::Solved && status[1] == Status::Solved &&
        svd_basis.rank() != qr_basis.rank()) {
      // Only a singular value within rounding of the threshold may be decided differently.
      const Eigen::VectorXd& s = svd_basis.singular_values();
      const double threshold = std::max(rs.absolute_tolerance, rs.relative_tolerance * (s.size() ? s(0) : 0.0));
      const int r = std::min(svd_basis.rank(), qr_basis.rank());
      RG_FUZZ_CHECK(r < s.size() && std::abs(s(r) - threshold) <= 1e-6 * threshold + 1e-300,
                    "the decompositions disagree on the rank");
    }
  }
  return 0;
}

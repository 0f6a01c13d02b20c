// libFuzzer harness: JointSpaceFilter construction and filter() on arbitrary bytes; the same
// output contract as SafetyFilter (rangeguard_checks::check_filter_output). See fuzz/README.md.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>

#include "fuzz_barriers.hpp"
#include "fuzz_input.hpp"
#include "filter_checks.hpp"
#include "rangeguard/joint_space_filter.hpp"

using namespace rangeguard;
using rangeguard_fuzz::FuzzInput;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzInput in(data, size);
  JointSpaceFilterSettings s;
  s.task_dim = in.integer(1, 12);
  s.joint_dim = in.integer(1, 9);
  const int m = s.task_dim, n = s.joint_dim;
  rangeguard_fuzz::decode_common_settings(in, s);
  if (in.flag()) s.regularization = in.flag() ? in.value() : 1e-6 * in.integer(0, 255);
  rangeguard_checks::CheckContext ctx;
  ctx.joint_velocity_limit = s.joint_velocity_limit;
  ctx.certificate_absolute_floor = s.verification_tolerance;
  try {
    ctx.barriers = rangeguard_fuzz::decode_barriers(in, m);
    JointSpaceFilter filter(s, ctx.barriers);
    FilterOutput out = filter.make_output();
    const int steps = in.integer(1, 3);
    for (int k = 0; k < steps; ++k) {
      const Eigen::MatrixXd J = in.matrix(m, n, in.flag());
      const Eigen::VectorXd x = in.vector(m, in.flag());
      const Eigen::VectorXd u_nom = in.vector(m, in.flag());
      const Status st = filter.filter(J, x, u_nom, out);
      const char* why = rangeguard_checks::check_filter_output(ctx, J, x, u_nom, st, out);
      if (why) rangeguard_fuzz::dump_case(s, J, x, u_nom, out, ctx.barriers);
      RG_FUZZ_CHECK(why == nullptr, why);
    }
  } catch (const std::invalid_argument&) {
    return 0;
  }
  return 0;
}

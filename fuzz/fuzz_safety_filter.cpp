// libFuzzer harness: SafetyFilter construction and filter() on arbitrary bytes (sizes, mode,
// settings, barriers, J, x, u_nom with NaN/Inf/huge/tiny/denormal entries and repeated rows and
// columns). Configuration errors must be std::invalid_argument; every filter() output must pass
// rangeguard_checks::check_filter_output. See fuzz/README.md.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>

#include "fuzz_barriers.hpp"
#include "fuzz_input.hpp"
#include "filter_checks.hpp"
#include "rangeguard/safety_filter.hpp"

using namespace rangeguard;
using rangeguard_fuzz::FuzzInput;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzInput in(data, size);
  SafetyFilterSettings s;
  s.task_dim = in.integer(1, 12);
  s.joint_dim = in.integer(1, 9);
  const int m = s.task_dim, n = s.joint_dim;
  s.mode = static_cast<FeasibilityMode>(in.integer(0, 3));
  rangeguard_fuzz::decode_common_settings(in, s);
  rangeguard_checks::CheckContext ctx;
  ctx.certifies_execution = s.mode != FeasibilityMode::None;
  ctx.joint_velocity_limit = s.joint_velocity_limit;
  ctx.certificate_absolute_floor = s.verification_tolerance;
  try {
    ctx.barriers = rangeguard_fuzz::decode_barriers(in, m);
    SafetyFilter filter(s, ctx.barriers);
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
    return 0;  // a configuration error, reported as documented
  }
  return 0;
}

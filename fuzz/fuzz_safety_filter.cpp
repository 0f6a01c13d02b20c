// libFuzzer harness: SafetyFilter construction and filter() on arbitrary bytes (sizes, mode,
// singularity damping, settings, barriers, J, x, u_nom with NaN/Inf/huge/tiny/denormal entries and repeated rows and
// columns). Configuration errors must be std::invalid_argument; every filter() output must pass
// rangeguard_checks::check_filter_output. See fuzz/README.md.
#include <cmath>
#include <algorithm>
#include <cstdint>
#include <limits>
#include <stdexcept>

#include "fuzz_barriers.hpp"
#include "fuzz_filter.hpp"
#include "fuzz_input.hpp"
#include "rangeguard/safety_filter.hpp"

using namespace rangeguard;
using rangeguard_fuzz::FuzzInput;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzInput in(data, size);
  SafetyFilterSettings s = rangeguard_fuzz::decode_sizes<SafetyFilterSettings>(in);
  // The mode byte's low two bits give the mode (as in.integer(0, 3) would); its upper bits, in
  // range_space mode, the singularity damping λ = 10^(k − 4) (k = 0..3) and its region (0, or 10 λ)
  // when (bits & 3) == 3, so the corpus's bytes keep their positions. Bit 7 selects the
  // least-violation recovery (InfeasibleResponse::LeastViolation: Relaxed steps with slack).
  const unsigned mode_byte = in.byte();
  if (mode_byte & 0x80u) s.infeasible = InfeasibleResponse::LeastViolation;
  s.mode = static_cast<FeasibilityMode>(mode_byte % 4u);
  if (s.mode == FeasibilityMode::RangeSpace && ((mode_byte >> 2) & 3u) == 3u) {
    s.singularity.damping = std::pow(10.0, static_cast<double>((mode_byte >> 4) & 3u) - 4.0);
    s.singularity.damping_region = (mode_byte >> 6) & 1u ? 10.0 * s.singularity.damping : 0.0;
  }
  rangeguard_fuzz::decode_common_settings(in, s);
  rangeguard_checks::CheckContext ctx = rangeguard_fuzz::check_context(s);
  ctx.certifies_execution = s.mode != FeasibilityMode::None;
  try {
    ctx.barriers = rangeguard_fuzz::decode_barriers(in, s.task_dim);
    // The same calls with both decompositions of the range basis (no input byte chooses it, so the
    // corpus keeps its meaning): each output must pass the contract.
    s.rank.decomposition = Decomposition::Svd;
    SafetyFilterSettings sq = s;
    sq.rank.decomposition = Decomposition::Qr;
    SafetyFilter filter(s, ctx.barriers), filter_qr(sq, ctx.barriers);
    FilterOutput out = filter.make_output(), out_qr = filter_qr.make_output();
    const int steps = in.integer(1, 3);
    for (int k = 0; k < steps; ++k) {
      const rangeguard_fuzz::StepInput step = rangeguard_fuzz::decode_step(in, s);
      rangeguard_fuzz::check_step(filter, ctx, step, out);
      rangeguard_fuzz::check_step(filter_qr, ctx, step, out_qr);
    }
    // After the steps (so that the corpus keeps its meaning: reading past the end yields 0): with a
    // set flag and joint-rate limits, a box within them from one byte per side (set_joint_velocity_bounds;
    // it need not contain 0; ±inf where a limit is inf), then one more step checked against it.
    if (in.flag() && s.joint_velocity_limit.size() > 0) {
      const int n = s.joint_dim;
      const double inf = std::numeric_limits<double>::infinity();
      Eigen::VectorXd lo(n), hi(n);
      for (int i = 0; i < n; ++i) {
        const double lim = s.joint_velocity_limit(i);
        auto side = [&] {
          const double f = in.byte() / 255.0;
          if (std::isfinite(lim)) return lim * (2.0 * f - 1.0);
          return f < 0.1 ? -inf : f > 0.9 ? inf : 10.0 * (2.0 * f - 1.0);
        };
        const double a = side(), b = side();
        lo(i) = std::min(a, b);
        hi(i) = std::max(a, b);
      }
      RG_FUZZ_CHECK(filter.set_joint_velocity_bounds(lo, hi) == Status::Solved, "a box within the limits refused");
      RG_FUZZ_CHECK(filter_qr.set_joint_velocity_bounds(lo, hi) == Status::Solved, "a box within the limits refused");
      ctx.joint_velocity_lower = lo;
      ctx.joint_velocity_upper = hi;
      const rangeguard_fuzz::StepInput step = rangeguard_fuzz::decode_step(in, s);
      rangeguard_fuzz::check_step(filter, ctx, step, out);
      rangeguard_fuzz::check_step(filter_qr, ctx, step, out_qr);
    }
  } catch (const std::invalid_argument&) {
    return 0;  // a configuration error, reported as documented
  }
  return 0;
}

// libFuzzer harness: JointSpaceFilter construction and filter() on arbitrary bytes; the same
// output contract as SafetyFilter (rangeguard_checks::check_filter_output). See fuzz/README.md.
#include <cstdint>
#include <stdexcept>

#include "fuzz_barriers.hpp"
#include "fuzz_filter.hpp"
#include "fuzz_input.hpp"
#include "rangeguard/joint_space_filter.hpp"

using namespace rangeguard;
using rangeguard_fuzz::FuzzInput;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzInput in(data, size);
  JointSpaceFilterSettings s = rangeguard_fuzz::decode_sizes<JointSpaceFilterSettings>(in);
  rangeguard_fuzz::decode_common_settings(in, s);
  if (in.flag()) s.regularization = in.flag() ? in.value() : 1e-6 * in.integer(0, 255);
  rangeguard_checks::CheckContext ctx = rangeguard_fuzz::check_context(s);
  try {
    ctx.barriers = rangeguard_fuzz::decode_barriers(in, s.task_dim);
    JointSpaceFilter filter(s, ctx.barriers);
    FilterOutput out = filter.make_output();
    const int steps = in.integer(1, 3);
    for (int k = 0; k < steps; ++k)
      rangeguard_fuzz::check_step(filter, ctx, rangeguard_fuzz::decode_step(in, s), out);
  } catch (const std::invalid_argument&) {
    return 0;
  }
  return 0;
}

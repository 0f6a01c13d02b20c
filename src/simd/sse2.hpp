#pragma once
// SSE2 intrinsics where the target has them (every x86-64), RANGEGUARD_SSE2 = 0 elsewhere. Only the
// kernel headers of this folder include it: the rest of the library calls the kernels.
#if defined(__SSE2__) || defined(_M_X64)
#include <emmintrin.h>
#define RANGEGUARD_SSE2 1
namespace rangeguard::detail {
/// All bits but the sign: _mm_and_pd(x, abs_mask_pd()) is |x| in both lanes.
inline __m128d abs_mask_pd() noexcept { return _mm_castsi128_pd(_mm_set1_epi64x(0x7fffffffffffffffLL)); }
}  // namespace rangeguard::detail
#else
#define RANGEGUARD_SSE2 0
#endif

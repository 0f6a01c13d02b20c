#pragma once
// SSE2 intrinsics where the target has them (every x86-64; the library's kernels for the small
// fixed shapes use them), RANGEGUARD_SSE2 = 0 and the plain loops elsewhere.
#if defined(__SSE2__) || defined(_M_X64)
#include <emmintrin.h>
#define RANGEGUARD_SSE2 1
#else
#define RANGEGUARD_SSE2 0
#endif

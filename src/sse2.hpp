#pragma once
// Kept for the QP solver's translation unit; the SIMD support lives in src/simd/.
#include "simd/sse2.hpp"

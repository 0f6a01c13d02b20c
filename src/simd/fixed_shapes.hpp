#pragma once
// The matrix shapes with unrolled code paths, in one table, and the dispatchers that pick them (not
// installed).
//
// Why these shapes: they are the Jacobians of the arms the library is measured on (the scenarios of
// `rangeguard bench` and `rangeguard reproduce`, docs/bench.md), where a filter call is a few
// thousand instructions and loop overhead and run-time sizes are a large part of it:
//
//   | J (m × n) | arm and task                                                     | (max, min) |
//   |-----------|------------------------------------------------------------------|------------|
//   | 9 × 7     | 7-joint arm, pose (6) + a link position (3): S3, the controller  | 9 × 7      |
//   | 6 × 5     | 7-joint arm with two joints locked, pose: S1, S2                  | 6 × 5      |
//   | 6 × 7     | 7-joint arm, pose (redundant, wide): the stress sequence          | 7 × 6      |
//   | 6 × 6     | 6-joint arm, pose (square)                                       | 6 × 6      |
//   | 7 × 7     | 7-joint arm, pose + one more task row (square)                   | 7 × 7      |
//
// At a compile-time size the compiler unrolls the loops and keeps the sums in registers (the tall
// product A = J V, the fixed-row products u = U_r z, q̇ = V_r Σ_r⁻¹ z, u_exec = J q̇, which GCC
// leaves scalar at run-time sizes). Every fixed-size path performs the same floating-point
// operations in the same order as the run-time-sized one, so the results are bitwise the same at
// every shape; any other shape takes the run-time-sized path. Adding a shape here adds code, never
// changes a result.
#include <type_traits>
#include <utility>

namespace rangeguard::simd {

template <int... Ks>
struct Sizes {};
template <int R, int P>
struct Shape {};
template <class... S>
struct Shapes {};

/// (max(m, n), min(m, n)) of the Jacobians whose decompositions are unrolled: the Jacobi iteration on
/// A = J V (tall) or Jᵀ U (wide, square), A being max × min, and the Householder QR of J (Jᵀ when wide).
using DecompositionShapes = Shapes<Shape<9, 7>, Shape<6, 5>, Shape<7, 6>, Shape<6, 6>, Shape<7, 7>>;
/// Lengths of task-space vectors (dot products over m) and row counts of the filters' small
/// matrix-vector products (m for u and u_exec, n for q̇): m = 9, 6 and n = 7 of the table.
using VectorLengths = Sizes<9, 7, 6>;
/// Row counts of J in the Jacobi work matrix A = J·Acc (tall) or Jᵀ·Acc (wide): m = 9 and 6.
using WorkMatrixRows = Sizes<9, 6>;
/// Length max(m, n) of the Householder vectors applied to form Q₁ = H_0 ⋯ H_{p−1} [I; 0].
using ReflectorLengths = Sizes<9, 6, 7>;
/// Joint count n of the tall QR path whose joint map R⁻¹ (n × n, upper triangular) is applied with
/// its zeros below the diagonal skipped: the 9 × 7 arm.
using TriangularJointMaps = Sizes<7>;

/// f(std::integral_constant<int, K>{}) for the K of the list equal to n (tried in the list's order),
/// f(std::integral_constant<int, 0>{}) (the run-time-sized path) when none is.
template <class F>
inline decltype(auto) dispatch(Sizes<>, int, F&& f) {
  return std::forward<F>(f)(std::integral_constant<int, 0>{});
}
template <int K, int... Ks, class F>
inline decltype(auto) dispatch(Sizes<K, Ks...>, int n, F&& f) {
  if (n == K) return std::forward<F>(f)(std::integral_constant<int, K>{});
  return dispatch(Sizes<Ks...>{}, n, std::forward<F>(f));
}

/// f(integral_constant<R>, integral_constant<P>) for the shape of the list equal to (rows, p), f with
/// two zeros when none is.
template <class F>
inline decltype(auto) dispatch(Shapes<>, int, int, F&& f) {
  return std::forward<F>(f)(std::integral_constant<int, 0>{}, std::integral_constant<int, 0>{});
}
template <int R, int P, class... S, class F>
inline decltype(auto) dispatch(Shapes<Shape<R, P>, S...>, int rows, int p, F&& f) {
  if (rows == R && p == P) return std::forward<F>(f)(std::integral_constant<int, R>{}, std::integral_constant<int, P>{});
  return dispatch(Shapes<S...>{}, rows, p, std::forward<F>(f));
}

/// Whether n is in the list.
template <int... Ks>
constexpr bool contains(Sizes<Ks...>, int n) noexcept {
  return ((n == Ks) || ...);
}

}  // namespace rangeguard::simd

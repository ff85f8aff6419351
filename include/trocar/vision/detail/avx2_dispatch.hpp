// The one switch of the vision kernels' run-time SIMD dispatch: on x86-64 with GCC or Clang the
// hot loops are also compiled for AVX2 (function-level target attributes) and picked when the CPU
// reports AVX2. Define TROCAR_NO_AVX2_DISPATCH to build the portable loops only.
#pragma once

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && !defined(TROCAR_NO_AVX2_DISPATCH)
/// Set when the AVX2 clones are compiled (the dispatch then asks detail::cpu_has_avx2()).
#define TROCAR_BLINK_AVX2_DISPATCH 1
#include <immintrin.h>
#endif

namespace trocar::vision::detail {

#ifdef TROCAR_BLINK_AVX2_DISPATCH
/// True when the CPU runs AVX2 (asked once).
inline bool cpu_has_avx2() noexcept {
  static const bool has = __builtin_cpu_supports("avx2") != 0;
  return has;
}
#endif

}  // namespace trocar::vision::detail

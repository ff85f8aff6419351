// AVX2 version of the 8-bit field resampling (vision/field_motion.hpp): the portable kernel of
// detail/field_motion_kernels.hpp compiled for AVX2, picked at run time.
#pragma once

#include <cstdint>
#include <cstdlib>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/detail/avx2_dispatch.hpp"
#include "trocar/vision/detail/field_motion_kernels.hpp"

#ifdef TROCAR_BLINK_AVX2_DISPATCH
namespace trocar::vision::detail {

// shift_sads() of 8-bit rows: 32 columns a step (VPSADBW), the rest one by one; the same sums.
[[gnu::target("avx2")]] inline void shift_sads_u8_avx2(const std::uint8_t* __restrict a,
                                                       const std::uint8_t* __restrict b, int n, int mx,
                                                       std::int32_t* out) noexcept {
  const int n32 = n & ~31;
  for (int dx = -mx; dx <= mx; ++dx) {
    const std::uint8_t* q = b + dx;
    __m256i acc = _mm256_setzero_si256();
    for (int i = 0; i < n32; i += 32)
      acc =
          _mm256_add_epi64(acc, _mm256_sad_epu8(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(a + i)),
                                                _mm256_loadu_si256(reinterpret_cast<const __m256i*>(q + i))));
    const __m128i s2 = _mm_add_epi64(_mm256_castsi256_si128(acc), _mm256_extracti128_si256(acc, 1));
    std::int32_t sum = _mm_cvtsi128_si32(_mm_add_epi64(s2, _mm_unpackhi_epi64(s2, s2)));
    for (int i = n32; i < n; ++i)
      sum += std::abs(static_cast<std::int32_t>(a[i]) - static_cast<std::int32_t>(q[i]));
    out[dx + mx] = sum;
  }
}

// compensate_vertical_u8() with 16-bit multiply-adds: the rows' pixels and the Q12 weights as
// 16-bit pairs (r0, r1) and (r2, r3), each pair's products summed in 32 bits; the same integers
// (|u| <= 4096, so every partial sum fits), 16 columns per step.
[[gnu::target("avx2")]] inline void compensate_vertical_u8_avx2(
    const std::uint8_t* __restrict r0, const std::uint8_t* __restrict r1, const std::uint8_t* __restrict r2,
    const std::uint8_t* __restrict r3, std::int32_t* __restrict v, int w, std::int32_t u0, std::int32_t u1,
    std::int32_t u2, std::int32_t u3) noexcept {
  const __m256i w01 = _mm256_set1_epi32(static_cast<std::int32_t>(
      (static_cast<std::uint32_t>(u1) << 16) | (static_cast<std::uint32_t>(u0) & 0xffffU)));
  const __m256i w23 = _mm256_set1_epi32(static_cast<std::int32_t>(
      (static_cast<std::uint32_t>(u3) << 16) | (static_cast<std::uint32_t>(u2) & 0xffffU)));
  int x = 0;
  for (; x + 16 <= w; x += 16) {
    const __m256i a0 = _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(r0 + x)));
    const __m256i a1 = _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(r1 + x)));
    const __m256i a2 = _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(r2 + x)));
    const __m256i a3 = _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(r3 + x)));
    // Per 128-bit lane: columns 0-3 | 8-11 (lo) and 4-7 | 12-15 (hi).
    const __m256i lo = _mm256_add_epi32(_mm256_madd_epi16(_mm256_unpacklo_epi16(a0, a1), w01),
                                        _mm256_madd_epi16(_mm256_unpacklo_epi16(a2, a3), w23));
    const __m256i hi = _mm256_add_epi32(_mm256_madd_epi16(_mm256_unpackhi_epi16(a0, a1), w01),
                                        _mm256_madd_epi16(_mm256_unpackhi_epi16(a2, a3), w23));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(v + x), _mm256_permute2x128_si256(lo, hi, 0x20));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(v + x + 8), _mm256_permute2x128_si256(lo, hi, 0x31));
  }
  for (; x < w; ++x) v[x] = u0 * r0[x] + u1 * r1[x] + u2 * r2[x] + u3 * r3[x];
}

[[gnu::target("avx2")]] inline void compensate_field_u8_avx2(ImageView<const std::uint8_t> in, Field keep,
                                                             const Vec2<double>& d,
                                                             ImageView<std::uint8_t> out, std::int32_t* v,
                                                             int y0, int y1) noexcept {
  compensate_field_u8_body(in, keep, d, out, v, compensate_vertical_u8_avx2, y0, y1);
}

}  // namespace trocar::vision::detail
#endif

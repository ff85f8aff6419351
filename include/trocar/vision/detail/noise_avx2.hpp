// AVX2 versions of the noise estimate's loops (vision/noise_estimate.hpp): the portable ones
// compiled for AVX2, and an 8-bit path for a column step of 4 that filters two rows at once.
#pragma once

#include <cstdint>

#include "trocar/core/image.hpp"
#include "trocar/vision/blink_taps.hpp"
#include "trocar/vision/detail/avx2_dispatch.hpp"
#include "trocar/vision/detail/noise_kernels.hpp"

#ifdef TROCAR_BLINK_AVX2_DISPATCH
namespace trocar::vision::detail {

template <class P>
__attribute__((target("avx2"))) int noise_row_avx2(ImageView<const P> img, int y, BlinkRowBuffers<P> buf,
                                                   int step, BlinkAcc<P>* out) noexcept {
  return noise_row_body<P>(img, y, buf, step, out);
}
template <class A>
__attribute__((target("avx2"))) std::uint32_t count_below_avx2(const A* s, std::uint32_t n, A t) noexcept {
  return count_below_body<A>(s, n, t);
}
/// The horizontal taps at x = 2 + 4 i .. 2 + 4 (i + 7) of the 8-bit row r, in int32: maddubs by
/// 1 4 6 4 on the dwords of bytes 4 i .. 4 i + 31, plus the bytes 4 i + 4, 4 i + 8, ... (the low
/// byte of each dword loaded 4 bytes on). Reads bytes 4 i .. 4 i + 35.
__attribute__((target("avx2"), always_inline)) inline __m256i noise_htaps8_avx2(const std::uint8_t* r,
                                                                                int i) noexcept {
  const __m256i a = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(r + 4 * i));
  const __m256i b = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(r + 4 * i + 4));
  const __m256i taps = _mm256_set1_epi32(0x04060401);  // bytes 1, 4, 6, 4
  return _mm256_add_epi32(_mm256_madd_epi16(_mm256_maddubs_epi16(a, taps), _mm256_set1_epi16(1)),
                          _mm256_and_si256(b, _mm256_set1_epi32(0xFF)));
}

/// |R| from the horizontal taps h0 .. h4 of the five input rows (int32), stored as 8 int16 at out.
__attribute__((target("avx2"), always_inline)) inline void noise_vtaps8_avx2(__m256i h0, __m256i h1,
                                                                             __m256i h2, __m256i h3,
                                                                             __m256i h4,
                                                                             std::int16_t* out) noexcept {
  const __m256i outer = _mm256_add_epi32(h0, h4);
  const __m256i inner = _mm256_add_epi32(h1, h3);
  const __m256i centre3 = _mm256_add_epi32(h2, _mm256_add_epi32(h2, h2));
  const __m256i resp =
      _mm256_sub_epi32(_mm256_add_epi32(outer, _mm256_slli_epi32(centre3, 1)), _mm256_slli_epi32(inner, 2));
  // |R| <= 32640 fits int16: the saturating pack is exact. Lanes 0-3 and 4-7 from qwords 0 and 2.
  const __m256i a = _mm256_abs_epi32(resp);
  const __m256i packed = _mm256_permute4x64_epi64(_mm256_packs_epi32(a, a), 0x08);
  _mm_storeu_si128(reinterpret_cast<__m128i*>(out), _mm256_castsi256_si128(packed));
}

/// |R| of the row whose five input rows are r[0..4], at x = 2 + 4 i, scalar.
inline std::int16_t noise_sample8(const std::uint8_t* const* r, int i) noexcept {
  const int x = 2 + 4 * i;
  std::int32_t h[5];
  for (int k = 0; k < 5; ++k) {
    const std::uint8_t* p = r[k] + x;
    h[k] = (std::int32_t{p[-2]} + p[2]) + 4 * (std::int32_t{p[-1]} + p[1]) + 6 * std::int32_t{p[0]};
  }
  const std::int32_t v = (h[0] + h[4]) + 6 * h[2] - 4 * (h[1] + h[3]);
  return static_cast<std::int16_t>(v < 0 ? -v : v);
}

/// noise_row() for 8-bit frames and a column step of 4 (the detector's step at 1080p), in AVX2. The
/// taps in the other order: first the horizontal taps of each of the five input rows at the
/// sampled columns x = 2 + 4 i only (noise_htaps8_avx2()), then the vertical taps, in int32. The
/// filter is separable and exact in integers, so the values are those of noise_row_body(), with a
/// quarter of its horizontal work and no strided gather. The windows stay inside the row
/// (x - 2 >= 0, x + 2 <= width - 1): no column reflection.
[[gnu::target("avx2")]] inline int noise_row_step4_avx2(ImageView<const std::uint8_t> img, int y,
                                                        std::int16_t* __restrict out) noexcept {
  const int W = img.width();
  const int H = img.height();
  const int n = noise_columns(W, 4);
  const std::uint8_t* r[5];
  for (int k = 0; k < 5; ++k) r[k] = img.row(reflect101(y + k - 2, H));
  int i = 0;
  for (; i + 8 <= n && 4 * i + 36 <= W; i += 8)
    noise_vtaps8_avx2(noise_htaps8_avx2(r[0], i), noise_htaps8_avx2(r[1], i), noise_htaps8_avx2(r[2], i),
                      noise_htaps8_avx2(r[3], i), noise_htaps8_avx2(r[4], i), out + i);
  for (; i < n; ++i) out[i] = noise_sample8(r, i);
  return n;
}

/// noise_row_step4_avx2() of the rows y and y + 1 together (y + 1 < height): their input rows
/// y - 2 .. y + 2 and y - 1 .. y + 3 share four, whose horizontal taps are taken once. Returns
/// the samples per row.
[[gnu::target("avx2")]] inline int noise_rows_step4_pair_avx2(ImageView<const std::uint8_t> img, int y,
                                                              std::int16_t* __restrict out0,
                                                              std::int16_t* __restrict out1) noexcept {
  const int W = img.width();
  const int H = img.height();
  const int n = noise_columns(W, 4);
  const std::uint8_t* r[6];
  for (int k = 0; k < 6; ++k) r[k] = img.row(reflect101(y + k - 2, H));
  int i = 0;
  for (; i + 8 <= n && 4 * i + 36 <= W; i += 8) {
    const __m256i h1 = noise_htaps8_avx2(r[1], i), h2 = noise_htaps8_avx2(r[2], i);
    const __m256i h3 = noise_htaps8_avx2(r[3], i), h4 = noise_htaps8_avx2(r[4], i);
    noise_vtaps8_avx2(noise_htaps8_avx2(r[0], i), h1, h2, h3, h4, out0 + i);
    noise_vtaps8_avx2(h1, h2, h3, h4, noise_htaps8_avx2(r[5], i), out1 + i);
  }
  for (; i < n; ++i) {
    out0[i] = noise_sample8(r, i);
    out1[i] = noise_sample8(r + 1, i);
  }
  return n;
}

}  // namespace trocar::vision::detail
#endif

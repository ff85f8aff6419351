// AVX2 versions of the blink filter's loops (Krupa 2003 §III, Fig. 3): the portable templates of
// detail/blink_kernels.hpp compiled for AVX2, and intrinsics for the 8-bit screening and masks.
#pragma once

#include <algorithm>
#include <cstdint>
#include <type_traits>

#include "trocar/core/image.hpp"
#include "trocar/vision/blink_taps.hpp"
#include "trocar/vision/detail/avx2_dispatch.hpp"
#include "trocar/vision/detail/blink_kernels.hpp"

#ifdef TROCAR_BLINK_AVX2_DISPATCH
namespace trocar::vision::detail {

/// above_mask() of a whole block of 32 int16 from r, in AVX2: two compares, a pack (which
/// interleaves the 128-bit lanes, undone by a permute) and a movemask. Out of line: the row loop
/// that calls it is compiled for the base target too (GCC inlines before it sees the AVX2 clone).
[[gnu::target("avx2")]] inline std::uint32_t above_mask_avx2(const std::int16_t* r, std::int16_t t) noexcept {
  const __m256i tv = _mm256_set1_epi16(t);
  const __m256i a = _mm256_cmpgt_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(r)), tv);
  const __m256i b = _mm256_cmpgt_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(r + 16)), tv);
  const __m256i p = _mm256_permute4x64_epi64(_mm256_packs_epi16(a, b), 0xD8);
  return static_cast<std::uint32_t>(_mm256_movemask_epi8(p));
}

/// The block mask of blink_rows_loop() in AVX2.
struct Avx2BlockMask {
  [[gnu::target("avx2")]] static std::uint32_t mask32(const std::int16_t* r, std::int16_t t) noexcept {
    return above_mask_avx2(r, t);
  }
};

/// The same loops compiled for AVX2 (used only when the CPU reports AVX2).
template <class P, class Sink>
__attribute__((target("avx2"))) bool blink_rows_avx2(ImageView<const P> img, Rect region,
                                                     std::int32_t thr_even, std::int32_t thr_odd,
                                                     BlinkRowBuffers<P> buf, Sink& sink) noexcept {
  return blink_rows_body<P, Sink, Avx2BlockMask>(img, region, thr_even, thr_odd, buf, sink);
}

/// The uint8 screening test of one chunk for both rows of a pair in AVX2 (32 columns per vector,
/// the arithmetic of screen_taps()): d0, d1 are zero exactly at the hits of rows y and y + 1
/// (saturating mc + level - a3 == 0, i.e. a3 >= min(255, mc + level)).
struct ScreenPairAvx2 {
  __m256i d0, d1;
};
__attribute__((target("avx2"), always_inline)) inline ScreenPairAvx2 screen_pair_chunk_avx2(
    const std::uint8_t* p0, const std::uint8_t* p1, const std::uint8_t* p2, const std::uint8_t* p3,
    const std::uint8_t* p4, const std::uint8_t* p5, __m256i lv0, __m256i lv1) noexcept {
  const __m256i r0 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p0));
  const __m256i r1 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p1));
  const __m256i r2 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p2));
  const __m256i r3 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p3));
  const __m256i r4 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p4));
  const __m256i r5 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p5));
  const __m256i a0 = _mm256_avg_epu8(_mm256_avg_epu8(_mm256_avg_epu8(r0, r4), r2), r2);
  const __m256i a1 = _mm256_avg_epu8(_mm256_avg_epu8(_mm256_avg_epu8(r1, r5), r3), r3);
  const __m256i s0 = _mm256_adds_epu8(_mm256_avg_epu8(r1, r3), lv0);
  const __m256i s1 = _mm256_adds_epu8(_mm256_avg_epu8(r2, r4), lv1);
  return {_mm256_subs_epu8(s0, a0), _mm256_subs_epu8(s1, a1)};
}

/// 16 bytes from p widened to int16.
__attribute__((target("avx2"), always_inline)) inline __m256i screen_widen_avx2(
    const std::uint8_t* p) noexcept {
  return _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p)));
}

/// The exact vertical response V = (r0 + r4) + 6 r2 - 4 (r1 + r3) of 16 columns in int16 (|V| <=
/// 8 * 255) from the 8-bit rows at p0 .. p4.
__attribute__((target("avx2"), always_inline)) inline __m256i screen_exact16_avx2(
    const std::uint8_t* p0, const std::uint8_t* p1, const std::uint8_t* p2, const std::uint8_t* p3,
    const std::uint8_t* p4) noexcept {
  const __m256i outer = _mm256_add_epi16(screen_widen_avx2(p0), screen_widen_avx2(p4));
  const __m256i inner = _mm256_add_epi16(screen_widen_avx2(p1), screen_widen_avx2(p3));
  const __m256i centre = _mm256_mullo_epi16(screen_widen_avx2(p2), _mm256_set1_epi16(6));
  return _mm256_sub_epi16(_mm256_add_epi16(outer, centre), _mm256_slli_epi16(inner, 2));
}

/// Bit i set where V of column c + i (i < 32) of the rows q[0..4] exceeds vthr (>= 0): what
/// screen_refine() gives on the columns the bound lets through (the bound never misses one).
__attribute__((target("avx2"), always_inline)) inline std::uint32_t screen_exact32_avx2(
    const std::uint8_t* const* q, int c, std::int32_t vthr) noexcept {
  const __m256i t = _mm256_set1_epi16(static_cast<std::int16_t>(std::min<std::int32_t>(vthr, 32767)));
  const __m256i lo =
      _mm256_cmpgt_epi16(screen_exact16_avx2(q[0] + c, q[1] + c, q[2] + c, q[3] + c, q[4] + c), t);
  const __m256i hi = _mm256_cmpgt_epi16(
      screen_exact16_avx2(q[0] + c + 16, q[1] + c + 16, q[2] + c + 16, q[3] + c + 16, q[4] + c + 16), t);
  // packs interleaves the 128-bit lanes; the permute restores column order.
  return static_cast<std::uint32_t>(
      _mm256_movemask_epi8(_mm256_permute4x64_epi64(_mm256_packs_epi16(lo, hi), 0xD8)));
}

/// The hits of chunk j (columns c .. c + 31) of both rows and their marks: the columns whose exact
/// V exceeds the row's vthr, for the whole chunk in int16 (cheaper than recomputing the bound and
/// refining each column it let through: on a noisy frame a chunk with a hit has several, and
/// the scalar refinement's branches were unpredictable). Out of line: the hot loop keeps only its
/// own registers.
[[gnu::noinline, gnu::target("avx2")]] inline void screen_pair_hits_avx2(const std::uint8_t* const* q, int c,
                                                                         int j, std::int32_t vthr0,
                                                                         std::int32_t vthr1, int nb,
                                                                         std::uint64_t* marks0,
                                                                         std::uint64_t* marks1) noexcept {
  const std::uint32_t h0 = screen_exact32_avx2(q, c, vthr0);
  const std::uint32_t h1 = screen_exact32_avx2(q + 1, c, vthr1);
  if (h0 != 0) screen_mark(marks0, j, h0, nb);
  if (h1 != 0) screen_mark(marks1, j, h1, nb);
}

template <class P>
__attribute__((target("avx2"))) void screen_pair_avx2(ImageView<const P> img, int y, int x0, int width,
                                                      P level0, P level1, std::int32_t vthr0,
                                                      std::int32_t vthr1, std::uint64_t* marks0,
                                                      std::uint64_t* marks1) noexcept {
  if constexpr (std::is_same_v<P, std::uint8_t>) {
    const ScreenChunks ch(img.width(), x0, width);
    std::fill(marks0, marks0 + ch.nw, std::uint64_t{0});
    std::fill(marks1, marks1 + ch.nw, std::uint64_t{0});
    const ScreenRows<P> rs(img, y);
    const std::uint8_t* const* q = rs.q;
    const __m256i lv0 = _mm256_set1_epi8(static_cast<char>(level0));
    const __m256i lv1 = _mm256_set1_epi8(static_cast<char>(level1));
    const __m256i z = _mm256_setzero_si256();
    const std::uint8_t *p0 = q[0], *p1 = q[1], *p2 = q[2], *p3 = q[3], *p4 = q[4], *p5 = q[5];
    // The rows the next pair (y + 4) reads first, prefetched a cache line per step: the frame
    // streams from L3, and each pair starts four new rows.
    const int H = img.height();
    const auto ahead = [&](int r) noexcept {
      return reinterpret_cast<const char*>(img.row(r < H ? r : H - 1));
    };
    const char *f0 = ahead(y + 4), *f1 = ahead(y + 5), *f2 = ahead(y + 6), *f3 = ahead(y + 7);
    int j = ch.j_lo;
    // Two chunks per step: one test (a zero byte in the min of the four differences) for both.
    for (; j + 1 < ch.j_hi; j += 2) {
      const int c = x0 + 32 * j;
      _mm_prefetch(f0 + c, _MM_HINT_T0);
      _mm_prefetch(f1 + c, _MM_HINT_T0);
      _mm_prefetch(f2 + c, _MM_HINT_T0);
      _mm_prefetch(f3 + c, _MM_HINT_T0);
      const ScreenPairAvx2 a =
          screen_pair_chunk_avx2(p0 + c, p1 + c, p2 + c, p3 + c, p4 + c, p5 + c, lv0, lv1);
      const ScreenPairAvx2 b = screen_pair_chunk_avx2(p0 + c + 32, p1 + c + 32, p2 + c + 32, p3 + c + 32,
                                                      p4 + c + 32, p5 + c + 32, lv0, lv1);
      const __m256i m = _mm256_min_epu8(_mm256_min_epu8(a.d0, a.d1), _mm256_min_epu8(b.d0, b.d1));
      if (_mm256_movemask_epi8(_mm256_cmpeq_epi8(m, z)) != 0) [[unlikely]] {
        screen_pair_hits_avx2(q, c, j, vthr0, vthr1, ch.nb, marks0, marks1);
        screen_pair_hits_avx2(q, c + 32, j + 1, vthr0, vthr1, ch.nb, marks0, marks1);
      }
    }
    if (j < ch.j_hi) screen_pair_hits_avx2(q, x0 + 32 * j, j, vthr0, vthr1, ch.nb, marks0, marks1);
    screen_pair_edges<P>(ch, q, q + 1, img.width(), x0, level0, level1, vthr0, vthr1, marks0, marks1);
  } else {
    screen_pair_generic<P>(img, y, x0, width, level0, level1, vthr0, vthr1, marks0, marks1);
  }
}

}  // namespace trocar::vision::detail
#endif

// SSE2 kernels of the combing test (vision/combing.hpp, Krupa 2003 §III, Fig. 4) for 8-bit
// frames: the window's max/min and the four-column resampling fit. Each gives the decisions of its
// portable version in combing.hpp, which picks it at compile time when SSE2 is on.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstring>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

// The tolerance tests and fits below compare doubles exactly: the fast paths give the reference's
// decisions only if every a * b + c is rounded twice, as written. Clang fuses such expressions
// into FMA on FMA targets by default (-ffp-contract=on); that is turned off in these functions.
// GCC fuses with -ffp-contract=fast, its default in gnu++ modes: on an FMA target (-march=haswell
// or later) add -ffp-contract=off to keep the fast paths bit-exact with the reference (without it
// a few decisions at a margin of ~1e-16 grey levels may differ; both are valid roundings).
#if defined(__clang__)
#define TROCAR_COMBING_NO_FP_CONTRACT _Pragma("clang fp contract(off)")
#else
#define TROCAR_COMBING_NO_FP_CONTRACT
#endif

#if defined(__SSE2__)
namespace trocar::vision::detail {

/// window_max_min() of 8-bit rows over 16 columns or more (c1 - c0 + 1 >= 16): 16-column blocks
/// (the last one overlapping the one before, inside c0..c1), the rows combined column by column,
/// reduced once.
inline void window_max_min_u8_sse2(const std::uint8_t* const* rows, int nr, int c0, int c1, int& hi,
                                   int& lo) noexcept {
  const int len = c1 - c0 + 1;
  __m128i vh = _mm_setzero_si128(), vl = _mm_set1_epi8(static_cast<char>(-1));
  for (int r = 0; r < nr; ++r) {
    const std::uint8_t* b = rows[r] + c0;
    for (int c = 0;; c += 16) {
      const int o = std::min(c, len - 16);
      const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(b + o));
      vh = _mm_max_epu8(vh, v);
      vl = _mm_min_epu8(vl, v);
      if (o == len - 16) break;
    }
  }
  vh = _mm_max_epu8(vh, _mm_srli_si128(vh, 8));
  vl = _mm_min_epu8(vl, _mm_srli_si128(vl, 8));
  vh = _mm_max_epu8(vh, _mm_srli_si128(vh, 4));
  vl = _mm_min_epu8(vl, _mm_srli_si128(vl, 4));
  vh = _mm_max_epu8(vh, _mm_srli_si128(vh, 2));
  vl = _mm_min_epu8(vl, _mm_srli_si128(vl, 2));
  vh = _mm_max_epu8(vh, _mm_srli_si128(vh, 1));
  vl = _mm_min_epu8(vl, _mm_srli_si128(vl, 1));
  hi = _mm_cvtsi128_si32(vh) & 0xff;
  lo = _mm_cvtsi128_si32(vl) & 0xff;
  return;
}

/// resample_fits_exact() of exactly four columns of 8-bit pixels (a[0..3] against the cells
/// b0[0..4], b1[0..4]; the detector's one-sided patterns of half_width 3), the four columns at
/// once: the same integer sums (16-bit lanes, products summed in 32 bits) and, per phase, the same
/// double operations in the same order (SSE2 has no fused multiply-add), so the same answer.
inline bool resample_fits_exact4(const std::uint8_t* a, const std::uint8_t* b0, const std::uint8_t* b1,
                                 int sat, double tolerance, double relative_tolerance) noexcept {
  TROCAR_COMBING_NO_FP_CONTRACT
  const __m128i zero = _mm_setzero_si128();
  const auto load4 = [zero](const std::uint8_t* q) noexcept {
    std::int32_t w;
    std::memcpy(&w, q, sizeof(w));
    return _mm_unpacklo_epi8(_mm_cvtsi32_si128(w), zero);  // 16-bit lanes 0..3; 4..7 zero
  };
  const __m128i v = load4(a), p00 = load4(b0), p01 = load4(b0 + 1), p10 = load4(b1), p11 = load4(b1 + 1);
  // Clipped columns (any of the five values >= sat) take no part in the fit nor the check.
  const __m128i vmax = _mm_max_epi16(_mm_max_epi16(_mm_max_epi16(v, p00), _mm_max_epi16(p01, p10)), p11);
  const __m128i clip = _mm_cmpgt_epi16(vmax, _mm_set1_epi16(static_cast<short>(std::min(sat, 256) - 1)));
  const int cm = _mm_movemask_epi8(clip);
  const int clipped = (cm & 1) | ((cm >> 1) & 2) | ((cm >> 2) & 4) | ((cm >> 3) & 8);
  const __m128i keep = _mm_andnot_si128(clip, _mm_set1_epi16(-1));
  const __m128i e = _mm_and_si128(_mm_sub_epi16(v, p00), keep);
  const __m128i g = _mm_and_si128(_mm_sub_epi16(p10, p00), keep);
  const __m128i f0 = _mm_sub_epi16(p01, p00), f1 = _mm_sub_epi16(p11, p10);
  const __m128i f0k = _mm_and_si128(f0, keep);
  const __m128i h = _mm_and_si128(_mm_sub_epi16(f1, f0), keep);
  const auto hsum = [](__m128i q) noexcept {  // lanes 0 and 1 (2, 3 are zero)
    return _mm_cvtsi128_si32(q) + _mm_cvtsi128_si32(_mm_srli_si128(q, 4));
  };
  const std::int32_t s_eg = hsum(_mm_madd_epi16(e, g));
  const std::int32_t s_x = hsum(_mm_sub_epi32(_mm_madd_epi16(e, h), _mm_madd_epi16(f0k, g)));
  const std::int32_t s_dh = hsum(_mm_madd_epi16(f0k, h));
  const std::int32_t s_gg = hsum(_mm_madd_epi16(g, g));
  const std::int32_t s_gh = hsum(_mm_madd_epi16(g, h));
  const std::int32_t s_hh = hsum(_mm_madd_epi16(h, h));
  // Doubles of columns 0, 1 (lo) and 2, 3 (hi) of 16-bit lanes.
  const auto to_pd = [](__m128i q16, bool high) noexcept {
    const __m128i q32 = _mm_srai_epi32(_mm_unpacklo_epi16(q16, q16), 16);
    return _mm_cvtepi32_pd(high ? _mm_srli_si128(q32, 8) : q32);
  };
  const __m128d av_l = to_pd(v, false), av_h = to_pd(v, true);
  const __m128d t0 = _mm_set1_pd(tolerance), rt = _mm_set1_pd(relative_tolerance);
  const __m128d tol_l = _mm_add_pd(t0, _mm_mul_pd(rt, av_l)), tol_h = _mm_add_pd(t0, _mm_mul_pd(rt, av_h));
  const __m128i c00 = _mm_slli_epi16(p00, 2), c10 = _mm_slli_epi16(p10, 2);
  const __m128d quarter = _mm_set1_pd(0.25), sign = _mm_set1_pd(-0.0);
  static constexpr int kOrder[5] = {4, 3, 2, 1, 0};
  for (const int b : kOrder) {
    const std::int32_t num16 = 16 * s_eg + 4 * b * s_x - b * b * s_dh;
    const std::int32_t den16 = 16 * s_gg + 8 * b * s_gh + b * b * s_hh;
    const double alpha =
        den16 > 0 ? std::clamp(static_cast<double>(num16) / static_cast<double>(den16), 0.0, 1.0) : 0.5;
    const __m128d al = _mm_set1_pd(alpha);
    const __m128i bb = _mm_set1_epi16(static_cast<short>(b));
    const __m128i lo16 = _mm_add_epi16(c00, _mm_mullo_epi16(bb, f0));
    const __m128i up16 = _mm_add_epi16(c10, _mm_mullo_epi16(bb, f1));
    int ok = clipped;
    for (int half = 0; half < 2; ++half) {
      const __m128d lo = _mm_mul_pd(quarter, to_pd(lo16, half == 1));
      const __m128d up = _mm_mul_pd(quarter, to_pd(up16, half == 1));
      const __m128d fit = _mm_add_pd(lo, _mm_mul_pd(al, _mm_sub_pd(up, lo)));
      const __m128d dev = _mm_andnot_pd(sign, _mm_sub_pd(half == 1 ? av_h : av_l, fit));
      ok |= _mm_movemask_pd(_mm_cmple_pd(dev, half == 1 ? tol_h : tol_l)) << (2 * half);
    }
    if (ok == 15) return true;
  }
  return false;
}

}  // namespace trocar::vision::detail
#endif

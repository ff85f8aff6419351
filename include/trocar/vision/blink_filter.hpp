// The 5x5 vertical high-pass "blink" filter of Krupa 2003 §III (Fig. 3): separable,
// vertical [1 -4 6 -4 1] (zero response to constant, linear and quadratic vertical content, maximal
// at the vertical Nyquist frequency) times horizontal [1 4 6 4 1]; positive response = the row's field is
// lit.
#pragma once

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>
#include <span>
#include <type_traits>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && !defined(TROCAR_NO_AVX2_DISPATCH)
#include <immintrin.h>
#endif

#include "trocar/core/image.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::vision {

/// A pixel type the blink filter accepts.
template <class P>
concept BlinkPixel =
    std::same_as<std::remove_const_t<P>, std::uint8_t> || std::same_as<std::remove_const_t<P>, std::uint16_t>;

/// Vertical taps (rows y-2 .. y+2). Sum 0, first moment 0, second moment 0: a fourth difference.
inline constexpr std::array<int, 5> kBlinkVertical{1, -4, 6, -4, 1};
/// Horizontal taps (columns x-2 .. x+2): binomial smoothing, sum 16.
inline constexpr std::array<int, 5> kBlinkHorizontal{1, 4, 6, 4, 1};
/// Response at a lit row of a wide flat marker of amplitude 1 (lit rows +1, dark rows 0): 8 * 16.
inline constexpr int kBlinkLitGain = 128;
/// Response to a full-amplitude alternation (+1, -1, +1, ...): 16 * 16, the filter's maximum gain.
inline constexpr int kBlinkNyquistGain = 256;
/// Standard deviation of the response to white pixel noise of unit standard deviation:
/// sqrt(sum of squared taps) = sqrt(70) * sqrt(70).
inline constexpr double kBlinkNoiseGain = 70.0;

/// Accumulator of the filter: int16 suffices for 8-bit pixels (|R| <= 8*255*16 = 32640), int32 for 16-bit.
template <class P>
using BlinkAcc = std::conditional_t<sizeof(std::remove_const_t<P>) == 1, std::int16_t, std::int32_t>;

/// Largest possible |response| for the pixel type.
template <class P>
inline constexpr std::int64_t kBlinkMaxResponse =
    std::int64_t{8} * 16 * static_cast<std::int64_t>(std::numeric_limits<std::remove_const_t<P>>::max());

/// Reflect-101 index (…2 1 | 0 1 2 … n-1 | n-2 …); valid for -n < i < 2n-1 and n >= 2.
[[nodiscard]] constexpr int reflect101(int i, int n) noexcept {
  if (i < 0) return -i;
  if (i >= n) return 2 * n - 2 - i;
  return i;
}

/// Checks that a frame can be filtered: non-empty, at least 8x8, an even number of rows (two
/// complete fields), a stride not smaller than a row and a whole number of pixels.
template <class P>
[[nodiscard]] Status check_frame(ImageView<const P> img) noexcept {
  if (img.empty() || img.data() == nullptr) return fail(Errc::kEmptyInput, "blink filter: empty image");
  if (img.stride_bytes() < static_cast<std::ptrdiff_t>(img.width()) * static_cast<std::ptrdiff_t>(sizeof(P)))
    return fail(Errc::kInvalidArgument, "blink filter: stride smaller than a row");
  if (img.stride_bytes() % static_cast<std::ptrdiff_t>(sizeof(P)) != 0)
    return fail(Errc::kInvalidArgument, "blink filter: stride not a multiple of the pixel size");
  if (img.width() < 8 || img.height() < 8)
    return fail(Errc::kInvalidArgument, "blink filter: image smaller than 8x8");
  if (img.height() % 2 != 0)
    return fail(Errc::kInvalidArgument,
                "blink filter: odd number of rows (an interlaced frame has two whole fields)");
  return ok();
}

/// Reference implementation: the response at one pixel, borders reflected (reflect-101, which
/// keeps a row in its own field). Slow; for tests and for sparse evaluation.
template <class P>
[[nodiscard]] std::int32_t blink_response_at(ImageView<const P> img, int x, int y) noexcept {
  std::int32_t r = 0;
  for (int j = 0; j < 5; ++j) {
    const auto* row = img.row(reflect101(y + j - 2, img.height()));
    std::int32_t h = 0;
    for (int i = 0; i < 5; ++i)
      h += kBlinkHorizontal[i] * static_cast<std::int32_t>(row[reflect101(x + i - 2, img.width())]);
    r += kBlinkVertical[j] * h;
  }
  return r;
}

namespace detail {

// The hot loops. They are plain loops over restrict pointers with a fixed operation count per
// pixel, so GCC and Clang vectorise them for whatever the target offers (SSE2, AVX2, NEON...);
// the same code is the scalar fallback. blink_rows_avx2() below is the same template compiled
// for AVX2 and picked at run time on x86-64.

/// v[i] = (r0 + r4) + 6 r2 - 4 (r1 + r3) for i in [0, n): the vertical taps, using their symmetry.
template <class P, class A>
[[gnu::always_inline]] inline void vertical_taps(const P* __restrict r0, const P* __restrict r1,
                                                 const P* __restrict r2, const P* __restrict r3,
                                                 const P* __restrict r4, A* __restrict v, int n) noexcept {
  for (int i = 0; i < n; ++i) {
    const A outer = static_cast<A>(r0[i] + r4[i]);
    const A inner = static_cast<A>(r1[i] + r3[i]);
    const A centre = static_cast<A>(r2[i]);
    v[i] = static_cast<A>(outer + centre * 6 - inner * 4);
  }
}

/// r[i] = (v[i] + v[i+4]) + 4 (v[i+1] + v[i+3]) + 6 v[i+2]: the horizontal taps.
template <class A>
[[gnu::always_inline]] inline void horizontal_taps(const A* __restrict v, A* __restrict r, int n) noexcept {
  for (int i = 0; i < n; ++i) {
    r[i] = static_cast<A>((v[i] + v[i + 4]) + (v[i + 1] + v[i + 3]) * 4 + v[i + 2] * 6);
  }
}

/// Largest element of r[0, n).
template <class A>
[[gnu::always_inline]] inline A max_of(const A* __restrict r, int n) noexcept {
  A m = std::numeric_limits<A>::min();
  for (int i = 0; i < n; ++i) m = r[i] > m ? r[i] : m;
  return m;
}

}  // namespace detail

/// Receives the pixels whose response exceeds their field's threshold, in raster order.
/// `push` returns false when the sink is full (the scan then stops recording).
template <class S>
concept BlinkSink = requires(S s, int x, int y, std::int32_t r) {
  { s.push(x, y, r) } -> std::same_as<bool>;
};

/// Row workspace of the filter: two accumulator rows of the widest region (allocated once).
template <class P>
struct BlinkRowBuffers {
  using A = BlinkAcc<P>;
  std::span<A> vertical;  ///< at least width + 4 + 32
  std::span<A> response;  ///< at least width + 32
};

namespace detail {

/// Bit i set where r[i] > t, i < n <= 32.
template <class A>
[[gnu::always_inline]] inline std::uint32_t above_mask(const A* __restrict r, int n, A t) noexcept {
  std::uint32_t m = 0;
  for (int i = 0; i < n; ++i) m |= static_cast<std::uint32_t>(r[i] > t ? 1 : 0) << i;
  return m;
}

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && !defined(TROCAR_NO_AVX2_DISPATCH)
#define TROCAR_BLINK_AVX2_DISPATCH 1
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
#endif

template <class P, class Sink, bool kAvx2 = false>
[[gnu::always_inline]] inline bool blink_rows_loop(ImageView<const P> img, Rect region, std::int32_t thr_even,
                                                   std::int32_t thr_odd, BlinkRowBuffers<P> buf,
                                                   Sink& sink) noexcept {
  using A = BlinkAcc<P>;
  const int W = img.width();
  const int H = img.height();
  // Columns whose vertical taps are needed: region +- 2, clipped to the image; the rest by reflection.
  const int c0 = std::max(0, region.x - 2);
  const int c1 = std::min(W, region.right() + 2);
  const int n = region.width;
  A* v = buf.vertical.data();  // v[j] <-> column region.x - 2 + j
  A* r = buf.response.data();
  const int off = c0 - (region.x - 2);
  constexpr int kBlock = 32;
  for (int y = region.y; y < region.bottom(); ++y) {
    const P* p0 = img.row(reflect101(y - 2, H));
    const P* p1 = img.row(reflect101(y - 1, H));
    const P* p2 = img.row(y);
    const P* p3 = img.row(reflect101(y + 1, H));
    const P* p4 = img.row(reflect101(y + 2, H));
    vertical_taps<P, A>(p0 + c0, p1 + c0, p2 + c0, p3 + c0, p4 + c0, v + off, c1 - c0);
    // Reflected columns at the image borders.
    for (int j = 0; j < off; ++j) v[j] = v[reflect101(region.x - 2 + j, W) - (region.x - 2)];
    for (int j = off + (c1 - c0); j < n + 4; ++j) v[j] = v[reflect101(region.x - 2 + j, W) - (region.x - 2)];
    horizontal_taps<A>(v, r, n);
    const std::int32_t t = (y & 1) == 0 ? thr_even : thr_odd;
    const A ta = static_cast<A>(
        std::clamp<std::int32_t>(t, std::numeric_limits<A>::min(), std::numeric_limits<A>::max()));
    // Per block, the pixels above the threshold as a bit mask, taken by their set bits (no branch
    // per pixel: a marker's candidates are unpredictable for the branch predictor). With AVX2 and
    // int16 a whole block's mask comes from three vector instructions.
    [[maybe_unused]] constexpr bool kMasks = kAvx2 && sizeof(A) == 2;
    for (int b = 0; b < n; b += kBlock) {
      const int len = std::min(kBlock, n - b);
      std::uint32_t m = 0;
      bool done = false;
#ifdef TROCAR_BLINK_AVX2_DISPATCH
      if constexpr (kMasks) {
        if (len == kBlock) {
          m = above_mask_avx2(r + b, static_cast<std::int16_t>(ta));
          done = true;
        }
      }
#endif
      if (!done) {
        if (max_of<A>(r + b, len) <= ta) continue;
        m = above_mask<A>(r + b, len, ta);
      }
      while (m != 0) {
        const int i = b + std::countr_zero(m);
        m &= m - 1;
        if (!sink.push(region.x + i, y, static_cast<std::int32_t>(r[i]))) return false;
      }
    }
  }
  return true;
}

/// blink_rows_loop() on a local copy of a trivially copyable sink, written back at the end: the
/// sink's count then lives in a register (the stores of the candidates could alias it in place).
template <class P, class Sink, bool kAvx2 = false>
[[gnu::always_inline]] inline bool blink_rows_body(ImageView<const P> img, Rect region, std::int32_t thr_even,
                                                   std::int32_t thr_odd, BlinkRowBuffers<P> buf,
                                                   Sink& sink) noexcept {
  if constexpr (std::is_trivially_copyable_v<Sink> && std::is_copy_assignable_v<Sink>) {
    Sink local = sink;
    const bool ok = blink_rows_loop<P, Sink, kAvx2>(img, region, thr_even, thr_odd, buf, local);
    sink = local;
    return ok;
  } else {
    return blink_rows_loop<P, Sink, kAvx2>(img, region, thr_even, thr_odd, buf, sink);
  }
}

#ifdef TROCAR_BLINK_AVX2_DISPATCH
/// The same loops compiled for AVX2 (used only when the CPU reports AVX2).
template <class P, class Sink>
__attribute__((target("avx2"))) bool blink_rows_avx2(ImageView<const P> img, Rect region,
                                                     std::int32_t thr_even, std::int32_t thr_odd,
                                                     BlinkRowBuffers<P> buf, Sink& sink) noexcept {
  return blink_rows_body<P, Sink, true>(img, region, thr_even, thr_odd, buf, sink);
}
inline bool cpu_has_avx2() noexcept {
  static const bool has = __builtin_cpu_supports("avx2") != 0;
  return has;
}
#endif

template <class P, class Sink>
bool blink_rows_generic(ImageView<const P> img, Rect region, std::int32_t thr_even, std::int32_t thr_odd,
                        BlinkRowBuffers<P> buf, Sink& sink) noexcept {
  return blink_rows_body<P, Sink>(img, region, thr_even, thr_odd, buf, sink);
}

}  // namespace detail

/// Filters the rows of `region` (frame coordinates, inside `img`) and hands every pixel whose
/// response exceeds its field's threshold (`thr_even` for even rows, `thr_odd` for odd rows, both
/// >= 1) to `sink`, in raster order. Only positive responses are reported: a marker lit in a field
/// shows up on that field's rows. Returns false when the sink refused a pixel (it was full).
/// `buf` must hold region.width + 36 accumulators in each row. Unchecked; the detector validates.
template <BlinkPixel P, BlinkSink Sink>
bool blink_scan(ImageView<const P> img, Rect region, std::int32_t thr_even, std::int32_t thr_odd,
                BlinkRowBuffers<P> buf, Sink& sink) noexcept {
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if (detail::cpu_has_avx2())
    return detail::blink_rows_avx2<P, Sink>(img, region, thr_even, thr_odd, buf, sink);
#endif
  return detail::blink_rows_generic<P, Sink>(img, region, thr_even, thr_odd, buf, sink);
}

/// Screening level of blink_screen_rows() for a response threshold `thr`: with v = floor(thr / 16)
/// (R > thr needs a vertical response V > v, i.e. V >= v + 1, see blink_screen_rows()) and
/// V / 8 <= a3 - mc + 1/2 (detail::screen_taps()), such a column has the integer a3 - mc >=
/// (v + 1) / 8 - 1/2, so >= ceil((v - 3) / 8): the level. At least 0, at most the pixel type's maximum.
template <BlinkPixel P>
[[nodiscard]] constexpr std::int32_t blink_screen_level(std::int32_t thr) noexcept {
  const std::int32_t v = thr < 0 ? 0 : thr / 16;
  const std::int32_t t = v <= 3 ? 0 : (v - 3 + 7) / 8;
  const std::int32_t top = static_cast<std::int32_t>(std::numeric_limits<std::remove_const_t<P>>::max());
  return t < top ? t : top;
}

namespace detail {

/// The screening test per column, in the pixel type (8-bit lanes for uint8): with rounding-up
/// averages a3 = avg(avg(avg(r0, r4), r2), r2) >= (r0 + r4 + 6 r2) / 8 and mc = avg(r1, r3) <=
/// (r1 + r3) / 2 + 1/2, the vertical response V = (r0 + r4) + 6 r2 - 4 (r1 + r3) satisfies
/// V / 8 <= a3 - mc + 1/2. So V > floor(thr / 16) implies a3 >= mc + level (integers, level =
/// blink_screen_level(thr)), and the test "hit = a3 >= min(max, mc + level)" never misses such a column.
template <class P>
[[gnu::always_inline]] inline void screen_taps(const P* __restrict r0, const P* __restrict r1,
                                               const P* __restrict r2, const P* __restrict r3,
                                               const P* __restrict r4, P level, P* __restrict hit,
                                               int n) noexcept {
  constexpr P kTop = std::numeric_limits<P>::max();
  const P room = static_cast<P>(kTop - level);
  for (int i = 0; i < n; ++i) {
    const P a1 = static_cast<P>((unsigned{r0[i]} + r4[i] + 1u) >> 1);
    const P a2 = static_cast<P>((unsigned{a1} + r2[i] + 1u) >> 1);
    const P a3 = static_cast<P>((unsigned{a2} + r2[i] + 1u) >> 1);
    const P mc = static_cast<P>((unsigned{r1[i]} + r3[i] + 1u) >> 1);
    const P s = mc > room ? kTop : static_cast<P>(mc + level);
    hit[i] = static_cast<P>(a3 >= s ? 1 : 0);
  }
}

/// The columns of `m` (bit i = column c + i) whose vertical response V exceeds `vthr` (exact,
/// scalar; only for the few columns the bound let through).
template <class P>
[[gnu::always_inline]] inline std::uint32_t screen_refine(const P* const* q, int c, std::uint32_t m,
                                                          std::int32_t vthr) noexcept {
  std::uint32_t out = 0;
  while (m != 0) {
    const int i = std::countr_zero(m);
    m &= m - 1;
    const int x = c + i;
    const std::int32_t v =
        (std::int32_t{q[0][x]} + q[4][x]) + 6 * std::int32_t{q[2][x]} - 4 * (std::int32_t{q[1][x]} + q[3][x]);
    if (v > vthr) out |= std::uint32_t{1} << i;
  }
  return out;
}

/// Columns of [c, c + 32) (all inside the image) whose vertical response V exceeds `vthr`, as a
/// mask (bit i = column c + i): the bound of screen_taps() on all of them, the exact V on its hits.
template <class P>
[[gnu::always_inline]] inline std::uint32_t screen_chunk(const P* const* q, int c, P level,
                                                         std::int32_t vthr) noexcept {
  alignas(64) P hit[32];
  screen_taps<P>(q[0] + c, q[1] + c, q[2] + c, q[3] + c, q[4] + c, level, hit, 32);
  std::uint64_t w[sizeof(hit) / 8];
  std::memcpy(w, hit, sizeof(hit));
  std::uint64_t any = 0;
  for (std::size_t i = 0; i < sizeof(hit) / 8; ++i) any |= w[i];
  if (any == 0) return 0;
  std::uint32_t m = 0;
  for (int i = 0; i < 32; ++i) m |= std::uint32_t{hit[i] != 0} << i;
  return screen_refine<P>(q, c, m, vthr);
}

/// The same for a chunk that reaches past the image: columns outside [0, W) are zero (no hit).
template <class P>
[[gnu::noinline]] inline std::uint32_t screen_chunk_padded(const P* const* q, int c, int W, P level,
                                                           std::int32_t vthr) noexcept {
  alignas(64) P pad[5][32];
  for (int k = 0; k < 5; ++k)
    for (int i = 0; i < 32; ++i) {
      const int x = c + i;
      pad[k][i] = x >= 0 && x < W ? q[k][x] : P{0};
    }
  const P* const rows[5] = {pad[0], pad[1], pad[2], pad[3], pad[4]};
  return screen_chunk<P>(rows, 0, level, vthr);
}

/// Row pointers y-2 .. y+3 (reflect-101 at the top and bottom): the vertical taps of row y are
/// q[0..4], those of row y+1 are q[1..5].
template <class P>
struct ScreenRows {
  const P* q[6];
  ScreenRows(ImageView<const P> img, int y) noexcept
      : q{img.row(reflect101(y - 2, img.height())),
          img.row(reflect101(y - 1, img.height())),
          img.row(y),
          img.row(reflect101(y + 1, img.height())),
          img.row(reflect101(y + 2, img.height())),
          img.row(reflect101(y + 3, img.height()))} {}
};

// The loop over a row pair. Chunk j holds the columns [x0 + 32 j, x0 + 32 j + 32), j in [-1, nb]
// (nb blocks). A response at column x uses the vertical taps at x-2 .. x+2 (reflected at the side
// borders onto columns of the same range), so block b is marked when chunk b, or the two columns
// on either side of it (bits 30-31 of chunk b-1, bits 0-1 of chunk b+1), hold a hit. Chunks (and
// the last block) may reach past the region: more marks, never fewer. Hits are rare: marks are set
// per chunk with a hit, not per block.

/// Marks the blocks that chunk j's hit mask h (nonzero) reaches, among the blocks [0, nb).
[[gnu::always_inline]] inline void screen_mark(std::uint64_t* marks, int j, std::uint32_t h,
                                               int nb) noexcept {
  const auto set = [&](int b) noexcept {
    if (b >= 0 && b < nb) marks[b >> 6] |= std::uint64_t{1} << (b & 63);
  };
  set(j);
  if ((h >> 30) != 0) set(j + 1);
  if ((h & 3u) != 0) set(j - 1);
}

/// The chunks j in [-1, nb] inside the image are [j_lo, j_hi); the others reach past a side border.
struct ScreenChunks {
  int nb, nw, j_lo, j_hi;
  ScreenChunks(int W, int x0, int width) noexcept {
    constexpr int kChunk = 32;
    nb = (width + kChunk - 1) / kChunk;
    nw = (nb + 63) / 64;
    // x0 + 32 j >= 0 and x0 + 32 j + 32 <= W.
    j_lo = std::max(-1, x0 >= 0 ? -(x0 / kChunk) : 0);
    j_hi = std::min(nb + 1, W - kChunk - x0 >= 0 ? (W - kChunk - x0) / kChunk + 1 : -1);
    j_hi = std::max(j_hi, j_lo);
  }
};

/// The chunks that reach past a side border (padded with zeros: no hit there).
template <class P>
[[gnu::noinline]] inline void screen_pair_edges(const ScreenChunks& ch, const P* const* q0,
                                                const P* const* q1, int W, int x0, P level0, P level1,
                                                std::int32_t vthr0, std::int32_t vthr1, std::uint64_t* marks0,
                                                std::uint64_t* marks1) noexcept {
  for (int j = -1; j <= ch.nb; ++j) {
    if (j == ch.j_lo) j = ch.j_hi;
    if (j > ch.nb) break;
    const int c = x0 + 32 * j;
    if (c + 32 <= 0 || c >= W) continue;
    const std::uint32_t h0 = screen_chunk_padded<P>(q0, c, W, level0, vthr0);
    const std::uint32_t h1 = screen_chunk_padded<P>(q1, c, W, level1, vthr1);
    if (h0 != 0) screen_mark(marks0, j, h0, ch.nb);
    if (h1 != 0) screen_mark(marks1, j, h1, ch.nb);
  }
}

template <class P>
void screen_pair_generic(ImageView<const P> img, int y, int x0, int width, P level0, P level1,
                         std::int32_t vthr0, std::int32_t vthr1, std::uint64_t* marks0,
                         std::uint64_t* marks1) noexcept {
  const ScreenChunks ch(img.width(), x0, width);
  std::fill(marks0, marks0 + ch.nw, std::uint64_t{0});
  std::fill(marks1, marks1 + ch.nw, std::uint64_t{0});
  const ScreenRows<P> rs(img, y);
  for (int j = ch.j_lo; j < ch.j_hi; ++j) {
    const int c = x0 + 32 * j;
    const std::uint32_t h0 = screen_chunk<P>(rs.q, c, level0, vthr0);
    const std::uint32_t h1 = screen_chunk<P>(rs.q + 1, c, level1, vthr1);
    if (h0 != 0) screen_mark(marks0, j, h0, ch.nb);
    if (h1 != 0) screen_mark(marks1, j, h1, ch.nb);
  }
  screen_pair_edges<P>(ch, rs.q, rs.q + 1, img.width(), x0, level0, level1, vthr0, vthr1, marks0, marks1);
}

#ifdef TROCAR_BLINK_AVX2_DISPATCH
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
#endif

}  // namespace detail

/// Screening bound of the filter on the rows y and y + 1 (y + 1 < height), far cheaper than the
/// filter: sets bit b of `marks0` (row y) and `marks1` (row y + 1) (words of 64 bits,
/// ceil(ceil(width / 32) / 64) of each, all written) for every 32-column block b of the columns
/// [x0, x0 + width) that may hold a pixel whose response exceeds the row's threshold (`thr0`,
/// `thr1`), and never leaves such a block unmarked. Why: the horizontal taps are positive and sum
/// to 16, so R(x) > thr needs V(x') > thr / 16 at some x' in [x-2, x+2], V the vertical response;
/// the test (detail::screen_taps) bounds V / 8 from above with averages in the pixel type against
/// blink_screen_level(thr). The two rows share five of their six input rows. Noise and
/// horizontal texture mark some blocks (the bound ignores the horizontal smoothing): filter the
/// marked blocks exactly (blink_scan) to get the candidates. Unchecked (the frame must have passed
/// check_frame; the columns lie inside it).
template <BlinkPixel P>
void blink_screen_rows(ImageView<const P> img, int y, int x0, int width, std::int32_t thr0, std::int32_t thr1,
                       std::uint64_t* marks0, std::uint64_t* marks1) noexcept {
  using Q = std::remove_const_t<P>;
  const Q l0 = static_cast<Q>(blink_screen_level<Q>(thr0));
  const Q l1 = static_cast<Q>(blink_screen_level<Q>(thr1));
  const std::int32_t v0 = thr0 < 0 ? 0 : thr0 / 16, v1 = thr1 < 0 ? 0 : thr1 / 16;
  bool done = false;
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if (detail::cpu_has_avx2()) {
    detail::screen_pair_avx2<Q>(ImageView<const Q>(img), y, x0, width, l0, l1, v0, v1, marks0, marks1);
    done = true;
  }
#endif
  if (!done)
    detail::screen_pair_generic<Q>(ImageView<const Q>(img), y, x0, width, l0, l1, v0, v1, marks0, marks1);
  // A negative threshold lets R > thr hold with every V <= 0: the bound says nothing, mark all.
  const auto mark_all = [&](std::uint64_t* m) noexcept {
    const int nb = (width + 31) / 32;
    for (int w = 0; 64 * w < nb; ++w) {
      const int bits = nb - 64 * w < 64 ? nb - 64 * w : 64;
      m[w] = bits == 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << bits) - 1;
    }
  };
  if (thr0 < 0) mark_all(marks0);
  if (thr1 < 0) mark_all(marks1);
}

/// The whole response image (for inspection, tests and display); `out` has the frame's size.
/// Allocation-free; `buf` as for blink_scan() with the frame's width.
template <BlinkPixel P>
Status blink_filter(ImageView<const P> img, ImageView<std::int32_t> out, BlinkRowBuffers<P> buf) noexcept {
  TROCAR_TRY(check_frame(img));
  if (out.width() != img.width() || out.height() != img.height())
    return fail(Errc::kInvalidArgument, "blink_filter: output size differs from the input");
  if (static_cast<int>(buf.vertical.size()) < img.width() + 36 ||
      static_cast<int>(buf.response.size()) < img.width() + 36)
    return fail(Errc::kInvalidArgument, "blink_filter: row buffers too small");
  for (int y = 0; y < img.height(); ++y) {
    struct RowSink {
      bool push(int, int, std::int32_t) noexcept { return true; }
    } none;
    // A threshold above any response: the scan only fills the response row.
    const std::int32_t never = static_cast<std::int32_t>(std::numeric_limits<BlinkAcc<P>>::max());
    detail::blink_rows_generic<P, RowSink>(img, Rect{0, y, img.width(), 1}, never, never, buf, none);
    std::int32_t* o = out.row(y);
    for (int x = 0; x < img.width(); ++x)
      o[x] = static_cast<std::int32_t>(buf.response[static_cast<std::size_t>(x)]);
  }
  return ok();
}

namespace detail {

/// The noise estimate's bin widths Q, finest first: `robust_sigma(integral_constant<Q>)` (NaN when
/// the median lies beyond its 2048 bins) for Q = 2 (8 bits) or 16 (16 bits; white noise of 1 grey
/// level gives median |R| ~ 47), then coarser (8 bits: pixel noise above ~85 grey levels; 16 bits:
/// above ~700) up to bins that hold the type's whole response range (32640 / 16 and 8388480 / 8192
/// are below 2047 bins). Returns the first result that is not NaN, else NaN.
template <BlinkPixel P, class F>
[[gnu::always_inline]] inline double over_bin_widths(F& robust_sigma) noexcept {
  double sigma = 0.0;
  if constexpr (sizeof(P) == 1) {
    sigma = robust_sigma(std::integral_constant<std::uint32_t, 2>{});
    if (std::isnan(sigma)) sigma = robust_sigma(std::integral_constant<std::uint32_t, 16>{});
  } else {
    sigma = robust_sigma(std::integral_constant<std::uint32_t, 16>{});
    if (std::isnan(sigma)) sigma = robust_sigma(std::integral_constant<std::uint32_t, 512>{});
    if (std::isnan(sigma)) sigma = robust_sigma(std::integral_constant<std::uint32_t, 8192>{});
  }
  return sigma;
}

/// Adds |r[x]| / Q (clamped to the last of `bins` bins) to `hist` for x = begin, begin + step, ...
/// < end; returns the number of samples. Out of line: a small loop with its own registers.
template <class A, std::uint32_t Q>
[[gnu::noinline]] inline std::uint32_t histogram_abs(const A* __restrict r, int begin, int end, int step,
                                                     std::uint32_t* __restrict hist, int bins) noexcept {
  const auto last = static_cast<std::uint32_t>(bins - 1);
  std::uint32_t n = 0;
  for (int x = begin; x < end;) {
    // |R| <= kBlinkMaxResponse: the absolute value fits, and / Q of a non-negative value is a shift.
    const auto a = static_cast<std::uint32_t>(std::abs(static_cast<std::int32_t>(r[x]))) / Q;
    ++hist[a < last ? a : last];
    ++n;
    if (step >= end - x) break;  // x + step would reach end (or overflow for a huge step)
    x += step;
  }
  return n;
}

}  // namespace detail

namespace detail {

/// The k-th of the nrows rows of `field` the noise estimate samples (the histogram path's rows).
inline int noise_sample_row(int k, int nrows, int field_rows, Field field) noexcept {
  const int fr = static_cast<int>((static_cast<std::int64_t>(2 * k + 1) * field_rows) / (2 * nrows));
  return 2 * fr + first_row(field);
}

/// The input checks of both noise-estimate paths.
template <BlinkPixel P>
[[nodiscard]] Status check_noise_inputs(ImageView<const P> img, int rows, BlinkRowBuffers<P> buf,
                                        int column_step) noexcept {
  TROCAR_TRY(check_frame(img));
  if (rows < 1) return fail(Errc::kInvalidArgument, "estimate_response_noise: rows must be >= 1");
  if (column_step < 1)
    return fail(Errc::kInvalidArgument, "estimate_response_noise: column_step must be >= 1");
  if (static_cast<int>(buf.vertical.size()) < img.width() + 36 ||
      static_cast<int>(buf.response.size()) < img.width() + 36)
    return fail(Errc::kInvalidArgument, "estimate_response_noise: row buffers too small");
  return ok();
}

/// The first implementation of estimate_response_noise(): the sampled |R| / Q counted into a
/// fixed histogram of 2048 bins, the rows filtered again for each coarser bin width. Used when no
/// sample workspace is given (or it is too small); the reference the sample path is tested against.
template <BlinkPixel P>
[[nodiscard]] Result<double> estimate_response_noise_histogram(ImageView<const P> img, Field field, int rows,
                                                               BlinkRowBuffers<P> buf,
                                                               int column_step = 2) noexcept {
  TROCAR_TRY(detail::check_noise_inputs<P>(img, rows, buf, column_step));
  constexpr int kBins = 2048;
  std::array<std::uint32_t, kBins> hist;
  const int field_rows = img.height() / 2;
  const int nrows = std::min(rows, field_rows);
  struct NoSink {
    bool push(int, int, std::int32_t) noexcept { return true; }
  } none;
  const std::int32_t never = static_cast<std::int32_t>(std::numeric_limits<BlinkAcc<P>>::max());
  // 1.4826 * the median of |R| from a histogram of bin width Q; NaN when the median lies in the
  // last bin (|R| beyond the histogram's range: a coarser bin is needed).
  const auto robust_sigma = [&]<std::uint32_t Q>(std::integral_constant<std::uint32_t, Q>) noexcept {
    hist.fill(0);
    std::uint32_t total = 0;
    for (int k = 0; k < nrows; ++k) {
      const int y = noise_sample_row(k, nrows, field_rows, field);
      blink_scan<P>(img, Rect{0, y, img.width(), 1}, never, never, buf, none);
      total += detail::histogram_abs<BlinkAcc<P>, Q>(buf.response.data(), 2, img.width() - 2, column_step,
                                                     hist.data(), kBins);
    }
    if (total == 0) return -1.0;
    const std::uint32_t half = (total + 1) / 2;
    std::uint32_t acc = 0;
    int bin = 0;
    double frac = 0.5;
    for (; bin < kBins; ++bin) {
      if (acc + hist[static_cast<std::size_t>(bin)] >= half) {
        frac = (static_cast<double>(half - acc) - 0.5) /
               static_cast<double>(hist[static_cast<std::size_t>(bin)]);
        break;
      }
      acc += hist[static_cast<std::size_t>(bin)];
    }
    if (bin >= kBins - 1) return std::numeric_limits<double>::quiet_NaN();
    return 1.4826 * (static_cast<double>(bin) + std::clamp(frac, 0.0, 1.0)) * static_cast<double>(Q);
  };
  // The rows are histogrammed again with coarser bins while the median lies beyond the histogram.
  const double sigma = over_bin_widths<P>(robust_sigma);
  if (sigma < 0.0) return fail(Errc::kInsufficientData, "estimate_response_noise: no samples");
  if (std::isnan(sigma)) return fail(Errc::kOutOfRange, "estimate_response_noise: response beyond range");
  return sigma;
}

}  // namespace detail

namespace detail {

/// The noise estimate's sampled columns of a row `width` wide: x = 2, 2 + step, ... <= width - 3
/// (the filter's window inside the row). Their number.
[[nodiscard]] constexpr int noise_columns(int width, int step) noexcept {
  return width <= 4 ? 0 : (width - 5) / step + 1;
}

/// out[i] = |r[2 + i step]| for 2 + i step < width - 2 (step = S when S > 0); returns their number.
template <class A, int S>
[[gnu::always_inline]] inline int gather_abs(const A* __restrict r, int width, int step,
                                             A* __restrict out) noexcept {
  const int s = S > 0 ? S : step;
  const int n = noise_columns(width, s);
  // |R| <= kBlinkMaxResponse fits A.
  for (int i = 0; i < n; ++i) {
    const std::int32_t v = r[2 + s * i];
    out[i] = static_cast<A>(v < 0 ? -v : v);
  }
  return n;
}

/// |R(x)| of row y for x = 2, 2 + step, ... < width - 2 (the same taps and border reflection as
/// blink_scan() on the whole row) into out; returns their number. No thresholded block pass.
template <class P>
[[gnu::always_inline]] inline int noise_row_body(ImageView<const P> img, int y, BlinkRowBuffers<P> buf,
                                                 int step, BlinkAcc<P>* __restrict out) noexcept {
  using A = BlinkAcc<P>;
  const int W = img.width();
  const int H = img.height();
  A* v = buf.vertical.data();  // v[j] <-> column j - 2
  A* r = buf.response.data();  // r[j] <-> column j
  vertical_taps<P, A>(img.row(reflect101(y - 2, H)), img.row(reflect101(y - 1, H)), img.row(y),
                      img.row(reflect101(y + 1, H)), img.row(reflect101(y + 2, H)), v + 2, W);
  for (int j = 0; j < 2; ++j) v[j] = v[reflect101(j - 2, W) + 2];
  for (int j = W + 2; j < W + 4; ++j) v[j] = v[reflect101(j - 2, W) + 2];
  horizontal_taps<A>(v, r, W);
  // The detector's steps as constants: the strided gather then vectorises (packs).
  switch (step) {
    case 2:
      return gather_abs<A, 2>(r, W, 2, out);
    case 4:
      return gather_abs<A, 4>(r, W, 4, out);
    case 8:
      return gather_abs<A, 8>(r, W, 8, out);
    default:
      return gather_abs<A, 0>(r, W, step, out);
  }
}

/// The number of s[0, n) below t. Counted in blocks of 2^15 with counters of the element's width,
/// so that the loop vectorises without widening.
template <class A>
[[gnu::always_inline]] inline std::uint32_t count_below_body(const A* __restrict s, std::uint32_t n,
                                                             A t) noexcept {
  using C = std::conditional_t<sizeof(A) == 2, std::uint16_t, std::uint32_t>;
  // Blocks of up to 2^16 elements counted as two halves side by side: two independent vector
  // accumulators, each lane counting at most 2^15 / lanes.
  constexpr std::uint32_t kHalf = 1u << 15;
  std::uint32_t total = 0;
  for (std::uint32_t b = 0; b < n;) {
    const std::uint32_t len = std::min(n - b, 2 * kHalf);
    const std::uint32_t h = len / 2;
    const A* __restrict p = s + b;
    const A* __restrict q = s + b + h;
    C c0 = 0, c1 = 0;
    for (std::uint32_t i = 0; i < h; ++i) {
      c0 = static_cast<C>(c0 + (p[i] < t ? 1 : 0));
      c1 = static_cast<C>(c1 + (q[i] < t ? 1 : 0));
    }
    total += std::uint32_t{c0} + std::uint32_t{c1};
    if (len % 2 != 0) total += s[b + len - 1] < t ? 1u : 0u;
    b += len;
  }
  return total;
}

#ifdef TROCAR_BLINK_AVX2_DISPATCH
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
#endif
template <class P>
int noise_row_generic(ImageView<const P> img, int y, BlinkRowBuffers<P> buf, int step,
                      BlinkAcc<P>* out) noexcept {
  return noise_row_body<P>(img, y, buf, step, out);
}
template <class A>
std::uint32_t count_below_generic(const A* s, std::uint32_t n, A t) noexcept {
  return count_below_body<A>(s, n, t);
}

template <class P>
int noise_row(ImageView<const P> img, int y, BlinkRowBuffers<P> buf, int step, BlinkAcc<P>* out) noexcept {
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if (cpu_has_avx2()) {
    if constexpr (std::is_same_v<std::remove_const_t<P>, std::uint8_t>)
      if (step == 4) return noise_row_step4_avx2(ImageView<const std::uint8_t>(img), y, out);
    return noise_row_avx2<P>(img, y, buf, step, out);
  }
#endif
  return noise_row_generic<P>(img, y, buf, step, out);
}
template <class A>
std::uint32_t count_below(const A* s, std::uint32_t n, A t) noexcept {
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if (cpu_has_avx2()) return count_below_avx2<A>(s, n, t);
#endif
  return count_below_generic<A>(s, n, t);
}

}  // namespace detail

namespace detail {

/// estimate_response_noise() from the sampled |R| s[0, total): the median bin's search.
template <BlinkPixel P>
[[nodiscard]] Result<double> noise_from_samples(const BlinkAcc<P>* s, std::uint32_t total,
                                                int* bin_hint) noexcept {
  using A = BlinkAcc<P>;
  if (total == 0) return fail(Errc::kInsufficientData, "estimate_response_noise: no samples");
  constexpr int kBins = 2048;
  // The histogram's median bin with bins min(|R| / Q, kBins - 1): the first bin b whose count
  // below b + 1, C(b + 1) = #{|R| < (b + 1) Q} (b + 1 < kBins), reaches half. NaN when it is the
  // last bin (a coarser bin is needed).
  bool finest = true;  // the first call: the bin width bin_hint refers to
  const auto robust_sigma = [&]<std::uint32_t Q>(std::integral_constant<std::uint32_t, Q>) noexcept {
    const std::uint32_t half = (total + 1) / 2;
    int lo = 0, hi = kBins - 1;               // the bin lies in [lo, hi]
    std::uint32_t c_lo = 0, c_hi = total;     // C(lo), C(hi + 1)
    const auto count = [&](int b) noexcept {  // C(b), 0 < b <= kBins - 1
      return count_below<A>(s, total, static_cast<A>(static_cast<std::uint32_t>(b) * Q));
    };
    const bool hinted = finest && bin_hint != nullptr && *bin_hint >= 0 && *bin_hint < kBins - 1;
    if (hinted) {
      // The bin is >= h exactly when C(h) < half. Gallop from h in that direction, keeping the
      // invariant (c_lo = C(lo), c_hi = C(hi + 1)); the bisection below finishes.
      const int h = *bin_hint;
      const std::uint32_t c = h == 0 ? 0u : count(h);
      if (c < half) {
        lo = h;
        c_lo = c;
        for (int step = 1; lo < hi; step *= 2) {
          const int t = std::min(h + step, kBins - 1);
          const std::uint32_t ct = count(t);
          if (ct >= half) {
            hi = t - 1;
            c_hi = ct;
            break;
          }
          lo = t;
          c_lo = ct;
        }
      } else {
        hi = h - 1;
        c_hi = c;
        for (int step = 1; lo < hi; step *= 2) {
          const int t = std::max(h - step, 1);
          const std::uint32_t ct = count(t);
          if (ct < half) {
            lo = t;
            c_lo = ct;
            break;
          }
          hi = t - 1;
          c_hi = ct;
        }
      }
    }
    while (lo < hi) {
      const int mid = (lo + hi) / 2;
      const std::uint32_t c = count(mid + 1);
      if (c >= half) {
        hi = mid;
        c_hi = c;
      } else {
        lo = mid + 1;
        c_lo = c;
      }
    }
    if (finest && bin_hint != nullptr) *bin_hint = lo < kBins - 1 ? lo : -1;
    finest = false;
    if (lo >= kBins - 1) return std::numeric_limits<double>::quiet_NaN();
    const double frac = (static_cast<double>(half - c_lo) - 0.5) / static_cast<double>(c_hi - c_lo);
    return 1.4826 * (static_cast<double>(lo) + std::clamp(frac, 0.0, 1.0)) * static_cast<double>(Q);
  };
  // Bin widths as in the histogram path; (kBins - 1) Q fits A (8 bits: 2047 * 16 = 32752).
  const double sigma = over_bin_widths<P>(robust_sigma);
  if (std::isnan(sigma)) return fail(Errc::kOutOfRange, "estimate_response_noise: response beyond range");
  return sigma;
}

}  // namespace detail

/// Size of the sample workspace estimate_response_noise() needs for a frame `width` pixels wide,
/// `rows` rows per field and a column step `column_step` (>= 1): rows * the columns 2, 2 + step,
/// ... below width - 2.
[[nodiscard]] constexpr std::size_t estimate_response_noise_samples(int width, int rows,
                                                                    int column_step) noexcept {
  if (rows < 1 || column_step < 1) return 0;
  return static_cast<std::size_t>(rows) * static_cast<std::size_t>(detail::noise_columns(width, column_step));
}

/// Robust noise level of the response on one field: 1.4826 * median |R| over `rows` rows of the
/// field spread over the frame (every `column_step`-th column, from column 2), the median bin of
/// width Q interpolated linearly. Returns the standard deviation of the response (pixel noise
/// sigma * kBlinkNoiseGain for white noise). The estimate's relative standard error is about
/// 1.2 / sqrt(n) for n independent samples (responses two or more columns apart are nearly so).
///
/// With a workspace `samples` of at least estimate_response_noise_samples(width, min(rows,
/// height / 2), column_step) elements, the sampled |R| are stored once and the median bin b is
/// found by bisection on the counts below b Q (11 vectorised counting passes); the bin's count
/// below and its own count are those of a 2048-bin histogram, so the result is the same double as
/// without the workspace (then: a fixed histogram, rows filtered again for a coarser bin width).
/// No allocation either way.
///
/// `bin_hint` (optional, sample path only): where the search for the median bin of the finest bin
/// width starts, and on return that bin (-1 when it was not found there). With the last frame's
/// bin, which video noise keeps, the search takes 2 counting passes instead of 11; from a wrong
/// or out-of-range hint it gallops (at most twice as many passes). The result is the same double
/// with any hint or none: the hint only decides which counts are taken.
template <BlinkPixel P>
[[nodiscard]] Result<double> estimate_response_noise(ImageView<const P> img, Field field, int rows,
                                                     BlinkRowBuffers<P> buf, int column_step,
                                                     std::span<BlinkAcc<P>> samples,
                                                     int* bin_hint = nullptr) noexcept {
  TROCAR_TRY(detail::check_noise_inputs<P>(img, rows, buf, column_step));
  const int field_rows = img.height() / 2;
  const int nrows = std::min(rows, field_rows);
  if (samples.size() < estimate_response_noise_samples(img.width(), nrows, column_step) ||
      samples.size() > std::numeric_limits<std::uint32_t>::max())
    return detail::estimate_response_noise_histogram<P>(img, field, rows, buf, column_step);
  std::uint32_t total = 0;
  for (int k = 0; k < nrows; ++k) {
    total += static_cast<std::uint32_t>(
        detail::noise_row<P>(img, detail::noise_sample_row(k, nrows, field_rows, field), buf, column_step,
                             samples.data() + total));
  }
  return detail::noise_from_samples<P>(samples.data(), total, bin_hint);
}

/// estimate_response_noise() of both fields at once: index 0 the even field (workspace
/// `samples_even`, hint (*bin_hints)[0]), index 1 the odd one. The k-th sampled rows of the two
/// fields are neighbours (2 fr and 2 fr + 1) and share four of their five input rows: on 8-bit
/// frames at a column step of 4 (with AVX2) the two are filtered together and those rows' taps
/// are taken once; otherwise (also when the two workspaces overlap) this is two calls. The same
/// doubles, errors and hints as two calls of estimate_response_noise() with the same arguments.
template <BlinkPixel P>
[[nodiscard]] std::array<Result<double>, 2> estimate_response_noise_fields(
    ImageView<const P> img, int rows, BlinkRowBuffers<P> buf, int column_step,
    std::span<BlinkAcc<P>> samples_even, std::span<BlinkAcc<P>> samples_odd,
    std::array<int, 2>* bin_hints = nullptr) noexcept {
  int* const hint0 = bin_hints != nullptr ? bin_hints->data() : nullptr;
  int* const hint1 = bin_hints != nullptr ? bin_hints->data() + 1 : nullptr;
  bool joint = false;
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if constexpr (std::is_same_v<std::remove_const_t<P>, std::uint8_t>)
    joint = column_step == 4 && detail::cpu_has_avx2();
#endif
  const int nrows = std::min(rows, img.height() / 2);
  const std::size_t need = estimate_response_noise_samples(img.width(), nrows, column_step);
  constexpr std::size_t kMaxSamples = std::numeric_limits<std::uint32_t>::max();
  // std::less: a total order on pointers into unrelated arrays (the built-in < is unspecified there).
  const std::less<const BlinkAcc<P>*> before;
  const bool overlap = before(samples_even.data(), samples_odd.data() + samples_odd.size()) &&
                       before(samples_odd.data(), samples_even.data() + samples_even.size());
  if (!joint || !detail::check_noise_inputs<P>(img, rows, buf, column_step) || samples_even.size() < need ||
      samples_odd.size() < need || samples_even.size() > kMaxSamples || samples_odd.size() > kMaxSamples ||
      overlap)
    return {estimate_response_noise<P>(img, Field::Even, rows, buf, column_step, samples_even, hint0),
            estimate_response_noise<P>(img, Field::Odd, rows, buf, column_step, samples_odd, hint1)};
  std::uint32_t total = 0;
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if constexpr (std::is_same_v<std::remove_const_t<P>, std::uint8_t>) {
    const int field_rows = img.height() / 2;
    for (int k = 0; k < nrows; ++k) {
      // The even field's row y, the odd field's row y + 1 (< height: the height is even).
      const int y = detail::noise_sample_row(k, nrows, field_rows, Field::Even);
      total += static_cast<std::uint32_t>(detail::noise_rows_step4_pair_avx2(
          ImageView<const std::uint8_t>(img), y, samples_even.data() + total, samples_odd.data() + total));
    }
  }
#endif
  return {detail::noise_from_samples<P>(samples_even.data(), total, hint0),
          detail::noise_from_samples<P>(samples_odd.data(), total, hint1)};
}

/// estimate_response_noise() without a sample workspace (the histogram path).
template <BlinkPixel P>
[[nodiscard]] Result<double> estimate_response_noise(ImageView<const P> img, Field field, int rows,
                                                     BlinkRowBuffers<P> buf, int column_step = 2) noexcept {
  return detail::estimate_response_noise_histogram<P>(img, field, rows, buf, column_step);
}

}  // namespace trocar::vision

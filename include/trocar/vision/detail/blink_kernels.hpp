// Portable hot loops of the blink filter (Krupa 2003 §III, Fig. 3) and of its screening bound:
// plain loops the compiler vectorises for the target; detail/blink_avx2.hpp compiles them for AVX2.
#pragma once

#include <algorithm>
#include <bit>
#include <cstdint>
#include <cstring>
#include <limits>
#include <type_traits>

#include "trocar/core/image.hpp"
#include "trocar/vision/blink_taps.hpp"

namespace trocar::vision::detail {

// The hot loops. They are plain loops over restrict pointers with a fixed operation count per
// pixel, so GCC and Clang vectorise them for whatever the target offers (SSE2, AVX2, NEON...);
// the same code is the scalar fallback. detail/blink_avx2.hpp compiles the same templates for AVX2.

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

/// Bit i set where r[i] > t, i < n <= 32.
template <class A>
[[gnu::always_inline]] inline std::uint32_t above_mask(const A* __restrict r, int n, A t) noexcept {
  std::uint32_t m = 0;
  for (int i = 0; i < n; ++i) m |= static_cast<std::uint32_t>(r[i] > t ? 1 : 0) << i;
  return m;
}

/// BlockMask: void (portable), or a type whose mask32(r, t) gives above_mask() of 32 int16.
template <class P, class Sink, class BlockMask = void>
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
    constexpr bool kMasks = !std::is_void_v<BlockMask> && sizeof(A) == 2;
    for (int b = 0; b < n; b += kBlock) {
      const int len = std::min(kBlock, n - b);
      std::uint32_t m = 0;
      bool done = false;
      if constexpr (kMasks) {
        if (len == kBlock) {
          m = BlockMask::mask32(r + b, static_cast<std::int16_t>(ta));
          done = true;
        }
      }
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
template <class P, class Sink, class BlockMask = void>
[[gnu::always_inline]] inline bool blink_rows_body(ImageView<const P> img, Rect region, std::int32_t thr_even,
                                                   std::int32_t thr_odd, BlinkRowBuffers<P> buf,
                                                   Sink& sink) noexcept {
  if constexpr (std::is_trivially_copyable_v<Sink> && std::is_copy_assignable_v<Sink>) {
    Sink local = sink;
    const bool ok = blink_rows_loop<P, Sink, BlockMask>(img, region, thr_even, thr_odd, buf, local);
    sink = local;
    return ok;
  } else {
    return blink_rows_loop<P, Sink, BlockMask>(img, region, thr_even, thr_odd, buf, sink);
  }
}

template <class P, class Sink>
bool blink_rows_generic(ImageView<const P> img, Rect region, std::int32_t thr_even, std::int32_t thr_odd,
                        BlinkRowBuffers<P> buf, Sink& sink) noexcept {
  return blink_rows_body<P, Sink>(img, region, thr_even, thr_odd, buf, sink);
}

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

}  // namespace trocar::vision::detail

// Portable kernels of the field resampling (vision/field_motion.hpp): Catmull-Rom weights and the
// 8-bit fixed-point resampling of one field; detail/field_motion_avx2.hpp compiles it for AVX2.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdlib>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"

namespace trocar::vision::detail {

// Catmull-Rom weights of the samples at -1, 0, 1, 2 for a position t in [0, 1).
inline std::array<float, 4> catmull_rom(double t) noexcept {
  const double t2 = t * t, t3 = t2 * t;
  return {static_cast<float>(0.5 * (-t3 + 2 * t2 - t)), static_cast<float>(0.5 * (3 * t3 - 5 * t2 + 2)),
          static_cast<float>(0.5 * (-3 * t3 + 4 * t2 + t)), static_cast<float>(0.5 * (t3 - t2))};
}

// The shift search's sums of absolute differences of one cell: out[dx + mx] = sum over
// i < n of |a[i] - b[i + dx]| for every dx in [-mx, mx].
template <class P>
inline void shift_sads(const P* __restrict a, const P* __restrict b, int n, int mx,
                       std::int32_t* out) noexcept {
  for (int dx = -mx; dx <= mx; ++dx) {
    const P* q = b + dx;
    std::int32_t sum = 0;  // (a SAD of 8-bit rows: one instruction per 16 pixels)
    for (int i = 0; i < n; ++i)
      sum += std::abs(static_cast<std::int32_t>(a[i]) - static_cast<std::int32_t>(q[i]));
    out[dx + mx] = sum;
  }
}

// The vertical pass of the 8-bit resampling: v[x] = u0 r0[x] + u1 r1[x] + u2 r2[x] + u3 r3[x]
// (Q12 weights, exact in int32).
using CompensateVerticalU8 = void (*)(const std::uint8_t*, const std::uint8_t*, const std::uint8_t*,
                                      const std::uint8_t*, std::int32_t*, int, std::int32_t, std::int32_t,
                                      std::int32_t, std::int32_t) noexcept;

inline void compensate_vertical_u8(const std::uint8_t* __restrict r0, const std::uint8_t* __restrict r1,
                                   const std::uint8_t* __restrict r2, const std::uint8_t* __restrict r3,
                                   std::int32_t* __restrict v, int w, std::int32_t u0, std::int32_t u1,
                                   std::int32_t u2, std::int32_t u3) noexcept {
  for (int x = 0; x < w; ++x) v[x] = u0 * r0[x] + u1 * r1[x] + u2 * r2[x] + u3 * r3[x];
}

// compensate_field() of an 8-bit frame in fixed point: Catmull-Rom weights in Q12 across the rows
// and Q8 along them (|sum| < 2^31 for 8-bit values), rounded once at the end (within one grey
// level of the float version). Integer loops vectorise fully (the float one converts twice).
[[gnu::always_inline]] inline void compensate_field_u8_body(
    ImageView<const std::uint8_t> in, Field keep, const Vec2<double>& d, ImageView<std::uint8_t> out,
    std::int32_t* __restrict v, CompensateVerticalU8 vertical, int y0, int y1) noexcept {
  const int w = in.width(), h = in.height();
  const int kf = keep == Field::Even ? 0 : 1, of = 1 - kf;
  const int last = (h - 1 - of) / 2;
  const double ix = std::floor(d.x());
  const int sx = static_cast<int>(ix);
  const auto wxf = catmull_rom(d.x() - ix);
  std::array<std::int32_t, 4> wx{};
  for (std::size_t j = 0; j < 4; ++j) wx[j] = static_cast<std::int32_t>(std::lround(wxf[j] * 256.0));
  for (int y = std::max(y0, 0); y < std::min(y1, h); ++y) {
    std::uint8_t* o = out.row(y);
    if ((y & 1) == kf) {
      std::copy(in.row(y), in.row(y) + w, o);
      continue;
    }
    const double t = (y + d.y() - of) / 2.0;
    const double it = std::floor(t);
    const int k = static_cast<int>(it);
    const auto wyf = catmull_rom(t - it);
    const std::int32_t u0 = static_cast<std::int32_t>(std::lround(wyf[0] * 4096.0));
    const std::int32_t u1 = static_cast<std::int32_t>(std::lround(wyf[1] * 4096.0));
    const std::int32_t u2 = static_cast<std::int32_t>(std::lround(wyf[2] * 4096.0));
    const std::int32_t u3 = static_cast<std::int32_t>(std::lround(wyf[3] * 4096.0));
    const std::uint8_t* __restrict r0 = in.row(2 * std::clamp(k - 1, 0, last) + of);
    const std::uint8_t* __restrict r1 = in.row(2 * std::clamp(k, 0, last) + of);
    const std::uint8_t* __restrict r2 = in.row(2 * std::clamp(k + 1, 0, last) + of);
    const std::uint8_t* __restrict r3 = in.row(2 * std::clamp(k + 2, 0, last) + of);
    vertical(r0, r1, r2, r3, v, w, u0, u1, u2, u3);
    const int x_lo = std::clamp(1 - sx, 0, w), x_hi = std::clamp(w - 2 - sx, x_lo, w);
    const auto clamped = [&](int x) noexcept {
      std::int64_t s = 0;
      for (int j = 0; j < 4; ++j)
        s += static_cast<std::int64_t>(wx[static_cast<std::size_t>(j)]) *
             v[std::clamp(x + sx - 1 + j, 0, w - 1)];
      o[x] = static_cast<std::uint8_t>(std::clamp<std::int64_t>((s + (1 << 19)) >> 20, 0, 255));
    };
    for (int x = 0; x < x_lo; ++x) clamped(x);
    const std::int32_t* __restrict q = v + sx - 1;
    std::uint8_t* __restrict ov = o;
    const std::int32_t w0 = wx[0], w1 = wx[1], w2 = wx[2], w3 = wx[3];
    for (int x = x_lo; x < x_hi; ++x) {
      const std::int32_t s = w0 * q[x] + w1 * q[x + 1] + w2 * q[x + 2] + w3 * q[x + 3];
      ov[x] = static_cast<std::uint8_t>(std::clamp((s + (1 << 19)) >> 20, 0, 255));
    }
    for (int x = x_hi; x < w; ++x) clamped(x);
  }
}

// Rows y0 <= y < y1 of the output (the others are left as they are).
inline void compensate_field_u8_generic(ImageView<const std::uint8_t> in, Field keep, const Vec2<double>& d,
                                        ImageView<std::uint8_t> out, std::int32_t* v, int y0,
                                        int y1) noexcept {
  compensate_field_u8_body(in, keep, d, out, v, compensate_vertical_u8, y0, y1);
}

}  // namespace trocar::vision::detail

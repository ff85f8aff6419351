// The laser-spot fit's normal equations (vision/spot_fit.hpp): sums over a window's lit-row pixels,
// written as four-lane vectors the compiler maps to SSE2 or AVX; detail/spot_sums_avx2.hpp has the
// AVX2 build.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"

namespace trocar::vision::detail {

/// ln(k / 2): a table for 8-bit pixels (k = 2 m, |k| <= 510, the same value std::log gives), std::log
/// otherwise.
template <class Pixel>
[[nodiscard]] double log_half(int k) noexcept {
  if constexpr (sizeof(Pixel) == 1) {
    static const std::array<double, 511> table = [] {
      std::array<double, 511> t{};
      for (std::size_t i = 1; i < t.size(); ++i) t[i] = std::log(0.5 * static_cast<double>(i));
      return t;
    }();
    if (k > 0 && k < 511) return table[static_cast<std::size_t>(k)];
  }
  return std::log(0.5 * k);
}

/// The sums of the spot fit's normal equations over the unclipped lit-row pixels of window r
/// (rows of `parity`) with m > floor_m, features f = (1, x, y, q = x^2 + y^2) about `c`, weight
/// w = m^2: a[0][j] = sum w f_j, a[i][j] = sum (w f_i) f_j (i = 1..3), a[4][j] = sum (w ln m) f_j,
/// each summed in pixel order, so the same doubles as seventeen scalar sums. Written as rows of
/// four lanes (the compiler makes them vector operations; no FMA contraction: none of these
/// targets has FMA). The 8-bit build is also compiled for AVX2 and picked at run time.
struct SpotSums {
  std::array<std::array<double, 4>, 5> a;
  int used;
};
template <class Pixel>
[[gnu::always_inline]] inline void spot_sums_body(ImageView<const Pixel> frame, const Rect& r, int parity,
                                                  const Vec2<double>& c, int sat, double floor_m,
                                                  SpotSums& out) noexcept {
#if defined(__GNUC__) || defined(__clang__)
  // GCC/Clang vector extension: lane-wise IEEE operations (two SSE2 or one AVX operation).
  using L4 = double __attribute__((vector_size(32)));
#else
  struct L4 {
    double v[4];
    double operator[](int j) const noexcept { return v[j]; }
    L4& operator+=(const L4& o) noexcept {
      for (int j = 0; j < 4; ++j) v[j] += o.v[j];
      return *this;
    }
    friend L4 operator*(double s, const L4& o) noexcept {
      return L4{{s * o.v[0], s * o.v[1], s * o.v[2], s * o.v[3]}};
    }
  };
#endif
  L4 a0{}, a1{}, a2{}, a3{}, a4{};
  int used = 0;
  for (int y = r.y + (((r.y & 1) != parity) ? 1 : 0); y < r.bottom(); y += 2) {
    const Pixel* up = frame.row(y - 1);
    const Pixel* row = frame.row(y);
    const Pixel* dn = frame.row(y + 1);
    const double yy = y - c.y();
    for (int x = r.x; x < r.right(); ++x) {
      const int av = row[x], u = up[x], d = dn[x];
      if (av >= sat || u >= sat || d >= sat) continue;
      const int twice_m = 2 * av - u - d;  // m = twice_m / 2 exactly
      const double m = 0.5 * twice_m;
      if (m <= floor_m) continue;
      const double xx = x - c.x();
      const L4 f{1.0, xx, yy, xx * xx + yy * yy};
      const double w = m * m;
      const double wl = w * log_half<Pixel>(twice_m);
      const L4 wf = w * f;
      a0 += wf;
      a1 += wf[1] * f;
      a2 += wf[2] * f;
      a3 += wf[3] * f;
      a4 += wl * f;
      ++used;
    }
  }
  for (int j = 0; j < 4; ++j) {
    const std::size_t k = static_cast<std::size_t>(j);
    out.a[0][k] = a0[j];
    out.a[1][k] = a1[j];
    out.a[2][k] = a2[j];
    out.a[3][k] = a3[j];
    out.a[4][k] = a4[j];
  }
  out.used = used;
}

}  // namespace trocar::vision::detail

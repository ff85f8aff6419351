// The scene's motion between the two fields of an interlaced frame, and the frame with one field
// resampled to the other's pose: the blink filter of Krupa 2003 §III then sees only what blinks.
// The shift is a SAD search over integer shifts on a few sampled rows, refined by a parabola fit.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <type_traits>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/detail/avx2_dispatch.hpp"
#include "trocar/vision/detail/field_motion_avx2.hpp"
#include "trocar/vision/detail/field_motion_kernels.hpp"

namespace trocar::vision {

/// Settings of estimate_field_shift().
struct FieldShiftParams {
  int max_dx{12};  ///< horizontal search range, frame pixels, [0, 32]
  int max_dy{4};   ///< vertical search range, frame rows, [0, 8]
  int rows{16};    ///< sampled rows of the kept field, [1, 16]
  int span{256};   ///< columns compared per sampled row (four cells), [16, 4096] (fewer on narrow frames)
  int second_max_dy{9};  ///< vertical range of the second motion (an instrument's own), frame rows, [0, 15]
};

/// The other field's content at frame position (x + d.x, y + d.y) is the kept field's at (x, y).
struct FieldShift {
  Vec2<double> d{0.0, 0.0};       ///< frame pixels (horizontal) and frame rows (vertical)
  double cost{0.0};               ///< mean |difference| per compared pixel at the best integer shift
  double cost_zero{0.0};          ///< the same without motion
  int samples{0};                 ///< compared pixels per shift (0: frame too small, d = 0)
  bool on_border{false};          ///< the best shift is on the search range's border (no estimate)
  Vec2<double> second{0.0, 0.0};  ///< a second motion (an object moving on its own), sub-pixel
  bool has_second{false};         ///< a minority of the sampled cells moves by `second`
  /// Whether compensating pays: the residual at the shift is below `gain` of the residual
  /// without motion and the shift is at least `min_shift` long.
  [[nodiscard]] bool worth(double gain, double min_shift) const noexcept {
    return samples > 0 && !on_border && cost < gain * cost_zero && d.norm() >= min_shift;
  }
};

namespace detail {

// Parabola through (-1, a), (0, b), (1, c): the offset of its minimum, within [-0.5, 0.5].
inline double parabola_min(double a, double b, double c) noexcept {
  const double den = a - 2.0 * b + c;
  if (!(den > 0.0)) return 0.0;
  return std::clamp(0.5 * (a - c) / den, -0.5, 0.5);
}

}  // namespace detail

/// Settings-independent bounds of estimate_field_shift()'s search.
inline constexpr int kFieldShiftMaxCells = 64;
inline constexpr int kFieldShiftCostsPerCell = (2 * 32 + 1) * ((8 | 1) + 1);

/// Workspace size of estimate_field_shift() in int32 elements (the cells' costs; any width).
[[nodiscard]] inline std::size_t field_shift_workspace(int /*width*/) noexcept {
  return static_cast<std::size_t>(kFieldShiftMaxCells) * kFieldShiftCostsPerCell;
}

/// The scene's shift between the fields (`keep` is the reference field): on cells of a few rows
/// of the kept field (`rows` rows, four segments of span / 4 columns each), the sum of absolute
/// differences with the other field's rows shifted by every whole dx in [-max_dx, max_dx] and
/// every odd dy in [-(max_dy | 1), max_dy | 1] (the other field's own rows); per shift the median
/// over the cells (a moving instrument, a highlight or the markers fill a minority of them); the
/// best shift refined by a fit through its neighbours in x and in y. Allocates nothing; `work`
/// holds field_shift_workspace(width) elements.
template <class P>
[[nodiscard]] FieldShift estimate_field_shift(ImageView<const P> frame, Field keep, const FieldShiftParams& p,
                                              std::span<std::int32_t> work) noexcept {
  FieldShift out;
  const int w = frame.width(), h = frame.height();
  const int kf = keep == Field::Even ? 0 : 1;
  const int mx = std::clamp(p.max_dx, 0, 32), my = std::clamp(p.max_dy, 0, 8);
  // Only the other field's own rows are compared (odd dy): between them the mean of two rows
  // would halve the noise there and pull the estimate to even dy.
  const int odd = my | 1;
  const int ny = odd + 1;  // cost rows: dy = 2 j - odd
  const int nx = 2 * mx + 1;
  constexpr int kSegs = 4;
  const int seg = std::min(std::clamp(p.span, 16, 4096) / kSegs, (w - 2 * mx - 4) / kSegs);
  const int y_lo = odd + 2, y_hi = h - odd - 3;
  const int nrows = std::clamp(p.rows, 1, kFieldShiftMaxCells / kSegs);
  if (seg < 4 || y_hi - y_lo < 8 || work.size() < field_shift_workspace(w)) return out;
  std::int32_t* cells = work.data();  // [cell][j][dx]
  const int per_cell = ny * nx;
  const int stride = (w - 2 * mx - 4) / kSegs;  // segment starts spread over the usable width
  const auto row_y = [&](int k) noexcept {
    const int y = y_lo + static_cast<int>((static_cast<long long>(y_hi - y_lo) * (2 * k + 1)) / (2 * nrows));
    return (y & 1) != kf ? y + 1 : y;
  };
  const auto cell_x0 = [&](int sgi) noexcept { return mx + 2 + sgi * stride + (stride - seg) / 2; };
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  const bool avx2 = detail::cpu_has_avx2();
#endif
  for (int k = 0; k < nrows; ++k) {
    const int y = row_y(k);  // y - odd >= 2 and y + odd <= h - 2: every compared row is inside
    for (int j = 0; j < ny; ++j) {
      const P* other = frame.row(y + 2 * j - odd);
      for (int sgi = 0; sgi < kSegs; ++sgi) {
        const int x0 = cell_x0(sgi);
        std::int32_t* c = cells + (k * kSegs + sgi) * per_cell + j * nx;
        const P* a = frame.row(y) + x0;
#ifdef TROCAR_BLINK_AVX2_DISPATCH
        if constexpr (std::is_same_v<P, std::uint8_t>) {
          if (avx2) {
            detail::shift_sads_u8_avx2(a, other + x0, seg, mx, c);
            continue;
          }
        }
#endif
        detail::shift_sads(a, other + x0, seg, mx, c);
      }
    }
  }
  // Per shift the median over the cells: a moving instrument, a highlight or the markers fill a
  // minority of them.
  const int ncells = nrows * kSegs;
  constexpr int kMaxDx = 2 * 32 + 1, kMaxDy = (8 | 1) + 1;
  const auto median = [&](int i, int j) noexcept {
    std::array<std::int32_t, kFieldShiftMaxCells> v{};
    for (int c = 0; c < ncells; ++c) v[static_cast<std::size_t>(c)] = cells[c * per_cell + j * nx + i];
    const auto mid = v.begin() + ncells / 2;
    std::nth_element(v.begin(), mid, v.begin() + ncells);
    return static_cast<double>(*mid);
  };
  // The median is needed only where it can be the minimum: a shift with fewer than
  // ncells / 2 + 1 cells at or below a median already found has a larger median, and skipping
  // it leaves the argmin (ties included) as the full search gives it. The bound starts at the
  // median of the shift with the least total cost (a good guess, one selection); the two
  // still shifts' medians are always taken (cost_zero).
  std::array<std::array<double, kMaxDx>, kMaxDy> cost{};
  const int need = ncells / 2 + 1;
  const auto at_most = [&](int i, int j, double bound) noexcept {
    int n = 0;
    for (int c = 0; c < ncells; ++c) n += cells[c * per_cell + j * nx + i] <= bound ? 1 : 0;
    return n >= need;
  };
  int gi = 0, gj = 0;
  {
    long long least = std::numeric_limits<long long>::max();
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        long long sum = 0;
        for (int c = 0; c < ncells; ++c) sum += cells[c * per_cell + j * nx + i];
        if (sum < least) {
          least = sum;
          gi = i;
          gj = j;
        }
      }
  }
  double bound = median(gi, gj);
  const auto at = [&](int dx, int j) noexcept {
    return cost[static_cast<std::size_t>(j)][static_cast<std::size_t>(dx + mx)];
  };
  int bx = 0, bj = 0;
  double best = std::numeric_limits<double>::infinity();
  for (int j = 0; j < ny; ++j)
    for (int dx = -mx; dx <= mx; ++dx) {
      const std::size_t sj = static_cast<std::size_t>(j), si = static_cast<std::size_t>(dx + mx);
      const bool still = dx == 0 && (j == (odd - 1) / 2 || j == (odd + 1) / 2);
      if (!still && !at_most(dx + mx, j, std::min(bound, best))) {
        cost[sj][si] = std::numeric_limits<double>::infinity();  // above the minimum: not needed
        continue;
      }
      const double c = median(dx + mx, j);
      cost[sj][si] = c;
      if (c < best || (c == best && std::abs(dx) < std::abs(bx))) {
        best = c;
        bx = dx;
        bj = j;
      }
    }
  // Sub-pixel: parabolas through the median over the cells of the sum of squared differences at
  // the best shift and its neighbours (a squared cost is a parabola about its minimum where the
  // texture is locally linear; an absolute one is not).
  const auto ssd = [&](int dx, int j) noexcept {
    std::array<double, kFieldShiftMaxCells> e{};
    for (int k = 0; k < nrows; ++k) {
      const int y = row_y(k);
      for (int sgi = 0; sgi < kSegs; ++sgi) {
        const int x0 = cell_x0(sgi);
        const P* a = frame.row(y) + x0;
        const P* b = frame.row(y + 2 * j - odd) + x0 + dx;
        double sum = 0.0;
        for (int i = 0; i < seg; ++i) {
          const double d = static_cast<double>(a[i]) - static_cast<double>(b[i]);
          sum += d * d;
        }
        e[static_cast<std::size_t>(k * kSegs + sgi)] = sum;
      }
    }
    const auto mid = e.begin() + ncells / 2;
    std::nth_element(e.begin(), mid, e.begin() + ncells);
    return *mid;
  };
  double sx = 0.0, sy = 0.0;
  const double c0 = ssd(bx, bj);
  if (bx > -mx && bx < mx) sx = detail::parabola_min(ssd(bx - 1, bj), c0, ssd(bx + 1, bj));
  if (bj > 0 && bj + 1 < ny) sy = detail::parabola_min(ssd(bx, bj - 1), c0, ssd(bx, bj + 1));
  out.samples = ncells * seg;
  // A best shift on the border of the range is no estimate (the scene moved farther, or it has no
  // texture to measure it by): reported, but never worth compensating.
  out.on_border = bx == -mx || bx == mx || bj == 0 || bj + 1 == ny;
  const double norm = seg;  // per compared pixel
  out.d = Vec2<double>(bx + sx, 2 * bj - odd + 2.0 * sy);
  out.cost = best / norm;
  // Without motion the other field's value at a kept row is between its rows: the mean of the
  // costs one row up and one down.
  out.cost_zero = 0.5 * (at(0, (odd - 1) / 2) + at(0, (odd + 1) / 2)) / norm;
  // A second motion: the cells the scene's shift leaves with more than twice the median residual
  // (an instrument moving on its own) and the shift that explains them together best.
  std::array<bool, kFieldShiftMaxCells> outlier{};
  int n_out = 0;
  for (int c = 0; c < ncells; ++c)
    if (cells[c * per_cell + bj * nx + bx + mx] > 2.0 * best + seg) {
      outlier[static_cast<std::size_t>(c)] = true;
      ++n_out;
    }
  if (n_out >= 2 && 2 * n_out <= ncells) {
    // The outlier cells' costs over the second motion's own range (an instrument moves farther
    // than the scene, vertically too): whole dx in [-max_dx, max_dx], odd dy in
    // [-(second_max_dy | 1), second_max_dy | 1] (rows outside the frame are clamped: a poor match).
    const int odd2 = std::clamp(p.second_max_dy, 0, 15) | 1;
    const int last_other = (h - 1 - (1 - kf)) / 2;  // the other field's last row index
    const auto other_row = [&](int y, int dy) noexcept {
      const int k = std::clamp((y + dy - (1 - kf)) / 2, 0, last_other);
      return frame.row(2 * k + (1 - kf));
    };
    const auto outlier_cost = [&](int dx, int dy, bool squared) noexcept {
      double sum = 0.0;
      for (int c = 0; c < ncells; ++c) {
        if (!outlier[static_cast<std::size_t>(c)]) continue;
        const int y = row_y(c / kSegs), x0 = cell_x0(c % kSegs);
        const P* a = frame.row(y) + x0;
        const P* b = other_row(y, dy) + x0 + dx;
        if (squared) {
          for (int i = 0; i < seg; ++i) {
            const double e = static_cast<double>(a[i]) - static_cast<double>(b[i]);
            sum += e * e;
          }
        } else {
          std::int32_t s = 0;
          for (int i = 0; i < seg; ++i)
            s += std::abs(static_cast<std::int32_t>(a[i]) - static_cast<std::int32_t>(b[i]));
          sum += s;
        }
      }
      return sum;
    };
    const double at_scene = [&] {
      double sum = 0.0;
      for (int c = 0; c < ncells; ++c)
        if (outlier[static_cast<std::size_t>(c)]) sum += cells[c * per_cell + bj * nx + bx + mx];
      return sum;
    }();
    int b2x = 0, b2y = 1;
    double best2 = std::numeric_limits<double>::infinity();
    for (int dy = -odd2; dy <= odd2; dy += 2) {
      // outlier_cost(dx, dy, false) for every dx at once: the cells' sums added in the same order.
      std::array<double, kMaxDx> sum{};
      std::array<std::int32_t, kMaxDx> one{};
      for (int c = 0; c < ncells; ++c) {
        if (!outlier[static_cast<std::size_t>(c)]) continue;
        const int y = row_y(c / kSegs), x0 = cell_x0(c % kSegs);
#ifdef TROCAR_BLINK_AVX2_DISPATCH
        if constexpr (std::is_same_v<P, std::uint8_t>) {
          if (avx2)
            detail::shift_sads_u8_avx2(frame.row(y) + x0, other_row(y, dy) + x0, seg, mx, one.data());
          else
            detail::shift_sads(frame.row(y) + x0, other_row(y, dy) + x0, seg, mx, one.data());
        } else
#endif
          detail::shift_sads(frame.row(y) + x0, other_row(y, dy) + x0, seg, mx, one.data());
        for (int i = 0; i < nx; ++i) sum[static_cast<std::size_t>(i)] += one[static_cast<std::size_t>(i)];
      }
      for (int dx = -mx; dx <= mx; ++dx)
        if (const double c = sum[static_cast<std::size_t>(dx + mx)]; c < best2) {
          best2 = c;
          b2x = dx;
          b2y = dy;
        }
    }
    // Sub-pixel, as the scene's shift: parabolas through the squared costs about the best.
    double s2x = 0.0, s2y = 0.0;
    const double q0 = outlier_cost(b2x, b2y, true);
    if (b2x > -mx && b2x < mx)
      s2x = detail::parabola_min(outlier_cost(b2x - 1, b2y, true), q0, outlier_cost(b2x + 1, b2y, true));
    if (b2y > -odd2 && b2y < odd2)
      s2y = detail::parabola_min(outlier_cost(b2x, b2y - 2, true), q0, outlier_cost(b2x, b2y + 2, true));
    const Vec2<double> d2(b2x + s2x, b2y + 2.0 * s2y);
    // It must explain those cells clearly better than the scene's shift, and be another motion.
    if (best2 < 0.7 * at_scene && (d2 - out.d).norm() > 1.0) {
      out.second = d2;
      out.has_second = true;
    }
  }
  return out;
}

/// How much the fields differ where the scene stands still: the median over the cells of
/// estimate_field_shift() of the mean |kept row - mean of the other field's rows above and below|,
/// grey levels. A frame whose value is near its noise does not comb: no shift to estimate.
template <class P>
[[nodiscard]] double field_still_cost(ImageView<const P> frame, Field keep,
                                      const FieldShiftParams& p) noexcept {
  const int w = frame.width(), h = frame.height();
  const int kf = keep == Field::Even ? 0 : 1;
  const int mx = std::clamp(p.max_dx, 0, 32), odd = std::clamp(p.max_dy, 0, 8) | 1;
  constexpr int kSegs = 4;
  const int seg = std::min(std::clamp(p.span, 16, 4096) / kSegs, (w - 2 * mx - 4) / kSegs);
  const int y_lo = odd + 2, y_hi = h - odd - 3;
  const int nrows = std::clamp(p.rows, 1, kFieldShiftMaxCells / kSegs);
  if (seg < 4 || y_hi - y_lo < 8) return std::numeric_limits<double>::infinity();
  const int stride = (w - 2 * mx - 4) / kSegs;
  std::array<std::int32_t, kFieldShiftMaxCells> e{};
  for (int k = 0; k < nrows; ++k) {
    int y = y_lo + static_cast<int>((static_cast<long long>(y_hi - y_lo) * (2 * k + 1)) / (2 * nrows));
    if ((y & 1) != kf) ++y;
    const P *a = frame.row(y), *u = frame.row(y - 1), *d = frame.row(y + 1);
    for (int sgi = 0; sgi < kSegs; ++sgi) {
      const int x0 = mx + 2 + sgi * stride + (stride - seg) / 2;
      std::int32_t sum = 0;
      for (int i = x0; i < x0 + seg; ++i)
        sum += std::abs(2 * static_cast<std::int32_t>(a[i]) - static_cast<std::int32_t>(u[i]) -
                        static_cast<std::int32_t>(d[i]));
      e[static_cast<std::size_t>(k * kSegs + sgi)] = sum;
    }
  }
  const int n = nrows * kSegs;
  std::nth_element(e.begin(), e.begin() + n / 2, e.begin() + n);
  return e[static_cast<std::size_t>(n / 2)] / (2.0 * seg);
}

/// Workspace of compensate_field() in floats (or int32 for the 8-bit fixed-point overload).
[[nodiscard]] inline std::size_t compensate_workspace(int width) noexcept {
  return static_cast<std::size_t>(std::max(width, 0) + 8);
}

/// `out` = `in` with the rows of the field other than `keep` replaced by that field resampled at
/// (x + d.x, y + d.y) (Catmull-Rom across its rows and along them, clamped at the borders and to
/// the pixel range): the scene then stands still between the fields, and what the other field
/// showed at p appears at p - d. `out` has the frame's size; `tmp` holds compensate_workspace()
/// floats. Allocates nothing.
template <class P>
void compensate_field(ImageView<const P> in, Field keep, const Vec2<double>& d, ImageView<P> out,
                      std::span<float> tmp) noexcept {
  const int w = in.width(), h = in.height();
  if (out.width() != w || out.height() != h || tmp.size() < compensate_workspace(w)) return;
  const int kf = keep == Field::Even ? 0 : 1, of = 1 - kf;
  const int last = (h - 1 - of) / 2;  // the other field's last row index
  const double ix = std::floor(d.x());
  const int sx = static_cast<int>(ix);
  const auto wx = detail::catmull_rom(d.x() - ix);
  const float top = static_cast<float>(std::numeric_limits<P>::max());
  for (int y = 0; y < h; ++y) {
    P* o = out.row(y);
    if ((y & 1) == kf) {
      std::copy(in.row(y), in.row(y) + w, o);
      continue;
    }
    const double t = (y + d.y() - of) / 2.0;  // position in the other field's rows
    const double it = std::floor(t);
    const int k = static_cast<int>(it);
    const auto wy = detail::catmull_rom(t - it);
    const P* r[4];
    for (int j = 0; j < 4; ++j) r[j] = in.row(2 * std::clamp(k - 1 + j, 0, last) + of);
    // __restrict: 8-bit rows may alias anything, which would keep these loops scalar.
    float* __restrict v = tmp.data();
    const P* __restrict r0 = r[0];
    const P* __restrict r1 = r[1];
    const P* __restrict r2 = r[2];
    const P* __restrict r3 = r[3];
    const float u0 = wy[0], u1 = wy[1], u2 = wy[2], u3 = wy[3];
    for (int x = 0; x < w; ++x)
      v[x] = u0 * static_cast<float>(r0[x]) + u1 * static_cast<float>(r1[x]) +
             u2 * static_cast<float>(r2[x]) + u3 * static_cast<float>(r3[x]);
    // Along the row: samples sx - 1 .. sx + 2 around x; the interior without clamping.
    const int x_lo = std::clamp(1 - sx, 0, w), x_hi = std::clamp(w - 2 - sx, x_lo, w);
    const auto put = [&](int x, float s) noexcept {
      o[x] = static_cast<P>(static_cast<std::int32_t>(std::min(std::max(s, 0.0f), top) + 0.5f));
    };
    const auto clamped = [&](int x) noexcept {
      float s = 0.0f;
      for (int j = 0; j < 4; ++j)
        s += wx[static_cast<std::size_t>(j)] * v[std::clamp(x + sx - 1 + j, 0, w - 1)];
      put(x, s);
    };
    for (int x = 0; x < x_lo; ++x) clamped(x);
    const float* __restrict q = v + sx - 1;
    P* __restrict ov = o;
    const float w0 = wx[0], w1 = wx[1], w2 = wx[2], w3 = wx[3];
    for (int x = x_lo; x < x_hi; ++x) {
      const float t = w0 * q[x] + w1 * q[x + 1] + w2 * q[x + 2] + w3 * q[x + 3];
      ov[x] = static_cast<P>(static_cast<std::int32_t>(std::min(std::max(t, 0.0f), top) + 0.5f));
    }
    for (int x = x_hi; x < w; ++x) clamped(x);
  }
}

/// Rows y0 <= y < y1 of compensate_field()'s 8-bit output, the others left as they are (each row
/// depends on the input only: a caller that reads a few rows resamples only those).
inline void compensate_field_rows(ImageView<const std::uint8_t> in, Field keep, const Vec2<double>& d,
                                  ImageView<std::uint8_t> out, std::span<std::int32_t> tmp, int y0,
                                  int y1) noexcept {
  const int w = in.width(), h = in.height();
  if (out.width() != w || out.height() != h || tmp.size() < compensate_workspace(w)) return;
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if (detail::cpu_has_avx2()) {
    detail::compensate_field_u8_avx2(in, keep, d, out, tmp.data(), y0, y1);
    return;
  }
#endif
  detail::compensate_field_u8_generic(in, keep, d, out, tmp.data(), y0, y1);
}

/// compensate_field() of an 8-bit frame in fixed point (AVX2 on x86-64 when the CPU has it; within
/// one grey level of the float version). `tmp` holds compensate_workspace() int32. Allocates nothing.
inline void compensate_field(ImageView<const std::uint8_t> in, Field keep, const Vec2<double>& d,
                             ImageView<std::uint8_t> out, std::span<std::int32_t> tmp) noexcept {
  compensate_field_rows(in, keep, d, out, tmp, 0, in.height());
}

}  // namespace trocar::vision

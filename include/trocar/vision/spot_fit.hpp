// Laser-spot centres (Krupa 2003 §III: the spot's centre of mass, refined): the sums of the
// log-linear Gaussian fit on the demodulated lit rows, and the split of a spot merged with combing
// by a Levenberg-Marquardt fit of a Gaussian on a plane.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <numbers>
#include <span>

#include <Eigen/Cholesky>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/blob.hpp"
#include "trocar/vision/detail/avx2_dispatch.hpp"
#include "trocar/vision/detail/spot_sums.hpp"
#include "trocar/vision/detail/spot_sums_avx2.hpp"

namespace trocar::vision {

/// The sums of the log-linear Gaussian fit of a laser spot (Guo's weighting, m^2) over the lit rows
/// (`parity`) of window r about c: pixels below `sat` in the row and its neighbours, m > floor_m.
template <class Pixel>
void spot_sums(ImageView<const Pixel> frame, const Rect& r, int parity, const Vec2<double>& c, int sat,
               double floor_m, detail::SpotSums& out) noexcept {
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if constexpr (sizeof(Pixel) == 1) {
    if (detail::cpu_has_avx2()) return detail::spot_sums_avx2<Pixel>(frame, r, parity, c, sat, floor_m, out);
  }
#endif
  detail::spot_sums_body<Pixel>(frame, r, parity, c, sat, floor_m, out);
}

/// The noise of the demodulated amplitude m as the fit's residuals show it: sqrt(sum w (ln m -
/// f.c)^2 / (n - 4)) over the pixels spot_sums() used (w = m^2, so each term is about the squared
/// residual of m): the pixel noise plus what of the background the demodulation leaves (texture,
/// curvature). `c` the fit's coefficients about `centre` (spot_sums()'s c). 0 with fewer than 5 pixels.
template <class Pixel>
[[nodiscard]] double spot_fit_residual_sigma(ImageView<const Pixel> frame, const Rect& r, int parity,
                                             const Vec2<double>& centre, int sat, double floor_m,
                                             const Eigen::Vector4d& c) noexcept {
  double s = 0.0;
  int n = 0;
  for (int y = r.y + (((r.y & 1) != parity) ? 1 : 0); y < r.bottom(); y += 2) {
    const Pixel* up = frame.row(y - 1);
    const Pixel* row = frame.row(y);
    const Pixel* dn = frame.row(y + 1);
    const double yy = y - centre.y();
    for (int x = r.x; x < r.right(); ++x) {
      const int av = row[x], u = up[x], d = dn[x];
      if (av >= sat || u >= sat || d >= sat) continue;
      const int twice_m = 2 * av - u - d;
      const double m = 0.5 * twice_m;
      if (m <= floor_m) continue;
      const double xx = x - centre.x();
      const double e =
          detail::log_half<Pixel>(twice_m) - (c(0) + c(1) * xx + c(2) * yy + c(3) * (xx * xx + yy * yy));
      s += m * m * e * e;
      ++n;
    }
  }
  return n > 4 ? std::sqrt(s / (n - 4)) : 0.0;
}

/// The 1-sigma of a log-linear spot fit's centre along its least certain direction (px). The fit
/// ln m = c0 + c1 x + c2 y + c3 (x^2 + y^2) weighted by m^2 has cov(c) = sigma_m^2 N^-1 (N the
/// weighted normal matrix, sigma_m the noise of the demodulated amplitude m), and the centre
/// (-c1 / 2 c3, -c2 / 2 c3) its gradient G: cov = G cov(c) G^T. Infinity when N is singular.
/// A template (S deduced from the arguments) so that only a caller compiles its LDLT solve.
template <typename S>
[[nodiscard]] S spot_centre_sigma(const Eigen::Matrix<S, 4, 4>& N, const Eigen::Matrix<S, 4, 1>& c,
                                  S sigma_m) noexcept {
  using M4 = Eigen::Matrix<S, 4, 4>;
  const Eigen::LDLT<M4> ldlt(N);
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > S(0)))
    return std::numeric_limits<S>::infinity();
  const M4 inv = ldlt.solve(M4::Identity());
  Eigen::Matrix<S, 2, 4> G = Eigen::Matrix<S, 2, 4>::Zero();
  const S k = S(-0.5) / c(3);
  G(0, 1) = k;
  G(1, 2) = k;
  G(0, 3) = S(0.5) * c(1) / (c(3) * c(3));
  G(1, 3) = S(0.5) * c(2) / (c(3) * c(3));
  const Eigen::Matrix<S, 2, 2> cov = sigma_m * sigma_m * (G * inv * G.transpose());
  const S tr = cov.trace(), det = cov.determinant();
  const S l1 = S(0.5) * tr + std::sqrt(std::max(S(0), S(0.25) * tr * tr - det));
  return std::isfinite(l1) ? std::sqrt(std::max(S(0), l1)) : std::numeric_limits<S>::infinity();
}

/// One fit of split_merged_spot() around `seed`; true when a compact spot was found and the blob was
/// cut (its S/N verdict is the caller's to renew).
template <class Pixel>
bool fit_split_spot(ImageView<const Pixel> frame, Blob& b, BlobPixel* base, double pix_sigma, int sat,
                    const Vec2<double>& seed) noexcept {
  const double x0 = seed.x(), y0 = seed.y();
  using V7 = Eigen::Matrix<double, 7, 1>;
  using M7 = Eigen::Matrix<double, 7, 7>;
  V7 p = V7::Zero();
  double lo = std::numeric_limits<double>::infinity();
  for (const BlobPixel& q : b.pixels)
    if ((q.x - x0) * (q.x - x0) + (q.y - y0) * (q.y - y0) <= 144.0)
      lo = std::min(lo, static_cast<double>(frame(q.x, q.y)));
  const double peak = frame(static_cast<int>(x0), static_cast<int>(y0));
  if (!(lo < peak)) return false;
  p << peak - lo, x0, y0, 3.0, lo, 0.0, 0.0;
  double window = 12.0;
  int used = 0;
  double rms = 0.0;
  // Each pass visits only the blob's rows within the window (the pixels are in raster order), so
  // a fit costs in proportion to the window, not to the blob: a long band of combing is cheap.
  const bool by_rows =
      std::is_sorted(b.pixels.begin(), b.pixels.end(),
                     [](const BlobPixel& u, const BlobPixel& v) noexcept { return u.y < v.y; });
  const auto rows_near = [&](double yc) noexcept {
    if (!by_rows) return b.pixels;
    const auto lo_it = std::lower_bound(b.pixels.begin(), b.pixels.end(), yc - window,
                                        [](const BlobPixel& q, double y) noexcept { return q.y < y; });
    const auto hi_it = std::upper_bound(lo_it, b.pixels.end(), yc + window,
                                        [](double y, const BlobPixel& q) noexcept { return y < q.y; });
    return b.pixels.subspan(static_cast<std::size_t>(lo_it - b.pixels.begin()),
                            static_cast<std::size_t>(hi_it - lo_it));
  };
  const auto cost = [&](const V7& q, bool accumulate, M7* JtJ, V7* Jtr) noexcept {
    double c = 0.0;
    int n = 0;
    const double cx = q(1), cy = q(2), s2 = q(3) * q(3);
    for (const BlobPixel& px : rows_near(p(2))) {
      const double dxs = px.x - p(1), dys = px.y - p(2);  // window around the current estimate
      if (dxs * dxs + dys * dys > window * window) continue;
      const int v = frame(px.x, px.y);
      if (v >= sat) continue;
      const double dx = px.x - cx, dy = px.y - cy, r2 = dx * dx + dy * dy;
      const double e = std::exp(-0.5 * r2 / s2);
      const double model = q(0) * e + q(4) + q(5) * (px.x - x0) + q(6) * (px.y - y0);
      const double r = v - model;
      c += r * r;
      ++n;
      if (accumulate) {
        V7 J;
        J << e, q(0) * e * dx / s2, q(0) * e * dy / s2, q(0) * e * r2 / (s2 * q(3)), 1.0, px.x - x0,
            px.y - y0;
        JtJ->noalias() += J * J.transpose();
        *Jtr += J * r;
      }
    }
    used = n;
    return c;
  };
  for (int stage = 0; stage < 2; ++stage) {
    double lambda = 1e-2;
    for (int it = 0; it < 15; ++it) {
      M7 JtJ = M7::Zero();
      V7 Jtr = V7::Zero();
      const double c0 = cost(p, true, &JtJ, &Jtr);
      if (used < 12) return false;
      M7 H = JtJ;
      H.diagonal() += lambda * JtJ.diagonal().cwiseMax(1e-9);
      const V7 step = H.ldlt().solve(Jtr);
      if (!step.allFinite()) return false;
      V7 q = p + step;
      q(3) = std::clamp(std::abs(q(3)), 0.7, 20.0);
      const V7 keep = p;
      const double c1 = cost(q, false, nullptr, nullptr);
      if (c1 < c0) {
        p = q;
        lambda = std::max(1e-6, lambda * 0.3);
        if (step.head<4>().norm() < 1e-3) break;
      } else {
        p = keep;
        lambda *= 10.0;
      }
    }
    window = std::clamp(3.0 * p(3), 5.0, 30.0);
  }
  M7 JtJ_end = M7::Zero();
  V7 Jtr_end = V7::Zero();
  rms = std::sqrt(cost(p, true, &JtJ_end, &Jtr_end) / std::max(1, used));
  if (used < 12) return false;  // the final window holds too few unclipped pixels to judge the fit
  // A compact bright spot: amplitude well above the noise and the fit residual, centre near
  // the seed, a plausible width, and at least a third of its core present in the blob.
  const double amp = p(0), sg = p(3);
  const Vec2<double> c(p(1), p(2));
  if (!p.allFinite() || !(amp > std::max(10.0, 8.0 * pix_sigma)) || !(amp > 4.0 * rms) || !(sg > 0.8) ||
      !(sg < 15.0) || (c - Vec2<double>(x0, y0)).norm() > 2.0 * sg + 2.0)
    return false;
  const double core2 = 2.25 * sg * sg, keep2 = 6.25 * sg * sg;
  int core = 0;
  for (const BlobPixel& q : b.pixels)
    core += (q.x - c.x()) * (q.x - c.x()) + (q.y - c.y()) * (q.y - c.y()) <= core2 ? 1 : 0;
  // The core disc of radius 1.5 s covers ~ pi (1.5 s)^2 / 2 pixels of one field.
  if (3.0 * core < 0.5 * std::numbers::pi * core2) return false;
  // Cut the blob to the spot: its pixels within 2.5 s first (in place, no buffer), then the new statistics.
  BlobPixel* first = base + (b.pixels.data() - base);
  BlobPixel* last = first + b.pixels.size();
  BlobPixel* mid = std::partition(first, last, [&](const BlobPixel& q) noexcept {
    return (q.x - c.x()) * (q.x - c.x()) + (q.y - c.y()) * (q.y - c.y()) <= keep2;
  });
  const int n = static_cast<int>(mid - first);
  if (n <= 0) return false;
  double sw = 0.0, swx = 0.0, swy = 0.0;
  int bx0 = first->x, bx1 = first->x, by0 = first->y, by1 = first->y;
  for (BlobPixel* q = first; q != mid; ++q) {
    sw += q->response;
    swx += q->response * q->x;
    swy += q->response * q->y;
    bx0 = std::min(bx0, q->x);
    bx1 = std::max(bx1, q->x);
    by0 = std::min(by0, q->y);
    by1 = std::max(by1, q->y);
  }
  if (!(sw > 0.0)) return false;
  b.pixels = std::span<const BlobPixel>(first, static_cast<std::size_t>(n));
  b.pixel_count = n;
  b.response_sum = sw;
  b.centroid = Vec2<double>(swx / sw, swy / sw);
  b.centre = c;
  b.bbox = Rect{bx0, by0, bx1 - bx0 + 1, by1 - by0 + 1};
  b.elongation = 1.0;  // cut to a disc
  // The centre's covariance: the residual's variance (at least the pixel noise) times (J^T J)^-1.
  const Eigen::Matrix2d cov =
      (JtJ_end.ldlt().solve(M7::Identity())).block<2, 2>(1, 1) * std::max(rms * rms, pix_sigma * pix_sigma);
  const double tr = cov.trace(), det = cov.determinant();
  const double l1 = 0.5 * tr + std::sqrt(std::max(0.0, 0.25 * tr * tr - det));
  b.centre_sigma = std::isfinite(l1) ? std::sqrt(std::max(0.0, l1)) : std::numeric_limits<double>::infinity();
  return true;
}

/// Splits a laser spot out of a blob merged with combing. Where a moving instrument's edge
/// crosses a spot, the lit field sees the tissue (plus the spot) and the other field the
/// instrument: the demodulated amplitude has a step there, but the lit field's own intensity is
/// the smooth tissue plus the round spot. Fits I = A exp(-|p - c|^2 / 2 s^2) + b0 + b1 x + b2 y to
/// the blob's unclipped pixels around a seed (Levenberg-Marquardt, two windows); on success the
/// blob is cut to the pixels within 2.5 s of c and true is returned. `base`: the writable array
/// b.pixels lies in; `sat`: the clip level.
template <class Pixel>
bool split_merged_spot(ImageView<const Pixel> frame, Blob& b, BlobPixel* base, double pix_sigma, int sat,
                       int max_pixels) noexcept {
  if (b.pixel_count > max_pixels) return false;
  // Seeds: the blob pixels where the lit field stands out most from two rings around them in
  // the same field (radius ~5 and ~9 px), against the ring's second-brightest point: a round
  // bump (the spot) stands out from every side; a band, an edge or the highlight's flank (clipped
  // ring points count as the maximum) have bright ring points. Up to three, 12 px apart.
  const int W = frame.width(), H = frame.height();
  const auto bump = [&](const BlobPixel& q) noexcept {
    static constexpr int kRing[2][8][2] = {
        {{5, 0}, {-5, 0}, {0, 4}, {0, -4}, {4, 4}, {-4, 4}, {4, -4}, {-4, -4}},
        {{9, 0}, {-9, 0}, {0, 8}, {0, -8}, {6, 6}, {-6, 6}, {6, -6}, {-6, -6}}};
    const int v = frame(q.x, q.y);
    if (v >= sat) return -1.0;
    double best = -1.0;
    for (const auto& ring : kRing) {
      int m1 = 0, m2 = 0;  // largest and second largest ring values
      bool inside = true;
      for (const auto& o : ring) {
        const int x = q.x + o[0], y = q.y + o[1];
        if (x < 0 || y < 0 || x >= W || y >= H) {
          inside = false;
          break;
        }
        const int r = frame(x, y);
        if (r > m1) {
          m2 = m1;
          m1 = r;
        } else if (r > m2) {
          m2 = r;
        }
      }
      if (inside) best = std::max(best, static_cast<double>(v - m2));
    }
    return best;
  };
  std::array<Vec2<double>, 3> seeds{};
  for (int k = 0; k < 3; ++k) {
    const BlobPixel* best = nullptr;
    double best_v = 0.0;
    for (const BlobPixel& q : b.pixels) {
      const double bv = bump(q);
      if (!(bv > best_v)) continue;
      bool far = true;
      for (int j = 0; j < k; ++j)
        far = far && (Vec2<double>(q.x, q.y) - seeds[static_cast<std::size_t>(j)]).squaredNorm() > 144.0;
      if (far) {
        best = &q;
        best_v = bv;
      }
    }
    if (best == nullptr) return false;
    seeds[static_cast<std::size_t>(k)] = Vec2<double>(best->x, best->y);
    if (fit_split_spot<Pixel>(frame, b, base, pix_sigma, sat, seeds[static_cast<std::size_t>(k)]))
      return true;
  }
  return false;
}

}  // namespace trocar::vision

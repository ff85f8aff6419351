// Faint markers on steep flanks (MarkerDetectorConfig::faint_rescue): weak candidates the combing
// test of Krupa 2003 §III (Fig. 4) dropped are asked again per connected set: kept when the lit
// field shows a compact bump on a plane that no motion of the other field explains.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>

#include <Eigen/Cholesky>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/blink_taps.hpp"
#include "trocar/vision/blob.hpp"
#include "trocar/vision/combing.hpp"
#include "trocar/vision/labelling.hpp"

namespace trocar::vision {

/// Step 2: a candidate that is_combing() dropped is asked again, with its set, when it is weak and
/// outside the side-border band (`band` px; decided there by the border test). Weak: response at
/// most max_thresholds times its field's threshold thr[y & 1].
/// Only lit pixels are asked: the row must exceed the mean of the other field's rows y - 1 and
/// y + 1 by more than the combing tolerance (the filter's support reaches a little beyond a
/// marker's light; is_combing() drops such pixels without any motion, and so they stay dropped).
template <class Pixel>
[[nodiscard]] bool faint_candidate(ImageView<const Pixel> frame, const BlobPixel& c, const CombingParams& cp,
                                   int band, const std::array<std::int32_t, 2>& thr,
                                   double max_thresholds) noexcept {
  if (c.x < band || c.x >= frame.width() - band) return false;
  if (!(static_cast<double>(c.response) <=
        max_thresholds * static_cast<double>(thr[static_cast<std::size_t>(c.y & 1)])))
    return false;
  const double v = frame.row(c.y)[c.x];
  return demodulated(frame, c.x, c.y) > cp.tolerance + cp.relative_tolerance * v;
}

/// A set this large (px, box side) or larger is not one faint spot.
inline constexpr int kFaintMaxBox = 48;
/// The fit window: the set's box grown by this (px).
inline constexpr int kFaintMargin = 6;
/// Sets fitted per frame at most (bounded time).
inline constexpr int kFaintMaxSets = 32;

/// The cheap part: a set that could be one marker (enough pixels on two rows or more of its field,
/// smaller than kFaintMaxBox, round). Such a set always lies on a screened row (screen_rows), so
/// the screened and the exact path ask the same sets.
[[nodiscard]] inline bool faint_shape(const CandidateSet& s, int min_pixels, double max_elongation) noexcept {
  if (s.n < min_pixels || s.y1 <= s.y0) return false;
  if (s.x1 - s.x0 >= kFaintMaxBox || s.y1 - s.y0 >= kFaintMaxBox) return false;
  return set_elongation(s) <= max_elongation;  // longer: a band of combing, not a round marker
}

/// The second opinion for one connected set of provisional candidates (`s`: box, counts, moments,
/// response-weighted centroid; all on the rows of one field; its runs in runs[0, nruns) carry
/// acc == set).
/// Physics: a marker adds light to its field only, so (1) its demodulated amplitude
/// m = I(y) - (I(y-1) + I(y+1)) / 2 is a compact bump on a plane (the scene adds only the small,
/// smooth difference of what the two fields saw), and (2) no motion of the other field explains
/// the lit field there: combing is the other field's own content moved, a marker is not in it.
/// (1) m = A exp(-|p - c|^2 / 2 s^2) + b0 + b1 x + b2 y on the set's box grown by kFaintMargin:
/// the plane from the window's rim, c and s from the log-linear fit of the rest (as the spot fit),
/// then A and the plane by linear least squares. (2) Least squares over the lit pixels within
/// 2.5 s of c for every motion d the combing test searches (odd dy: the other field's rows, even
/// dy: the mean of the two rows around, dx on a half-pixel grid): combing says
/// L(p) = O(p + d) + k, a marker L(p) = O(p + d) + k + a g(p), g the fitted bump. Kept when one
/// motion and the bump explain the pixels within the noise while the best motion alone leaves
/// at least three times the residual energy. On success the centre and the squared radius of
/// the pixels to keep (2.5 s) go to (centre, keep2). Scratch: `scratch` (any contents).
template <class Pixel>
bool faint_bump(ImageView<const Pixel> frame, const CandidateSet& s, int set, const CandidateRun* runs,
                int nruns, double pix_sigma, const CombingParams& cp, const std::array<std::int32_t, 2>& thr,
                int sat, std::span<BlobPixel> scratch, Vec2<double>& centre, double& keep2) noexcept {
  const int W = frame.width(), H = frame.height();
  const int parity = s.y0 & 1;
  const int S = std::max(cp.max_shift, 1), V = cp.max_vertical >= 2 ? 3 : 1;
  const int wx0 = std::max(s.x0 - kFaintMargin, S + 1), wx1 = std::min(s.x1 + kFaintMargin, W - S - 3);
  int wy0 = std::max(s.y0 - kFaintMargin, V + 1);
  const int wy1 = std::min(s.y1 + kFaintMargin, H - V - 2);
  if ((wy0 & 1) != parity) ++wy0;
  if (wx1 - wx0 < 4 || wy1 <= wy0) return false;
  const double t = static_cast<double>(thr[static_cast<std::size_t>(parity)]) / kBlinkLitGain;
  const double sigma_m = std::max(0.5, pix_sigma) * std::sqrt(1.5);
  const double x0 = s.swx / s.sw, y0 = s.swy / s.sw;
  // Samples: the window's unclipped lit pixels and their m (in `response`).
  BlobPixel* smp = scratch.data();
  const int cap = static_cast<int>(scratch.size());
  int n = 0;
  for (int y = wy0; y <= wy1; y += 2) {
    const Pixel* a = frame.row(y);
    const Pixel* u = frame.row(y - 1);
    const Pixel* d = frame.row(y + 1);
    for (int x = wx0; x <= wx1 && n < cap; ++x) {
      if (a[x] >= sat || u[x] >= sat || d[x] >= sat) continue;
      smp[n++] = BlobPixel{x, y, static_cast<float>(a[x] - 0.5 * (u[x] + d[x]))};
    }
  }
  if (n < 24) return false;
  // (1a) The plane from the window's rim (2 px and more outside the set's box).
  Eigen::Matrix3d N3 = Eigen::Matrix3d::Zero();
  Eigen::Vector3d r3 = Eigen::Vector3d::Zero();
  int rim = 0;
  for (int i = 0; i < n; ++i) {
    const BlobPixel& q = smp[i];
    if (q.x >= s.x0 - 2 && q.x <= s.x1 + 2 && q.y >= s.y0 - 2 && q.y <= s.y1 + 2) continue;
    const Eigen::Vector3d f(1.0, q.x - x0, q.y - y0);
    N3.noalias() += f * f.transpose();
    r3 += q.response * f;
    ++rim;
  }
  if (rim < 12) return false;
  const Eigen::Vector3d pl = N3.ldlt().solve(r3);
  if (!pl.allFinite()) return false;
  // (1b) c and s: ln (m - plane) = c0 + c1 u + c2 v + c3 (u^2 + v^2), weights (m - plane)^2.
  const double floor_m = std::max(0.5 * t, 2.0 * sigma_m);
  Eigen::Matrix4d N4 = Eigen::Matrix4d::Zero();
  Eigen::Vector4d r4 = Eigen::Vector4d::Zero();
  int lit = 0;
  for (int i = 0; i < n; ++i) {
    const BlobPixel& q = smp[i];
    const double u = q.x - x0, v = q.y - y0;
    const double mm = q.response - (pl(0) + pl(1) * u + pl(2) * v);
    if (!(mm > floor_m)) continue;
    const Eigen::Vector4d f(1.0, u, v, u * u + v * v);
    N4.noalias() += (mm * mm) * f * f.transpose();
    r4 += (mm * mm * std::log(mm)) * f;
    ++lit;
  }
  if (lit < 8) return false;
  const Eigen::Vector4d lc = N4.ldlt().solve(r4);
  if (!lc.allFinite() || !(lc(3) < 0.0)) return false;
  const double sg = std::sqrt(-0.5 / lc(3));
  const Vec2<double> c(x0 - 0.5 * lc(1) / lc(3), y0 - 0.5 * lc(2) / lc(3));
  if (!(sg > 0.8) || !(sg < 15.0) || !c.allFinite()) return false;
  // (1c) A and the plane given c and s, and the residual.
  Eigen::Matrix4d M4 = Eigen::Matrix4d::Zero();
  Eigen::Vector4d q4 = Eigen::Vector4d::Zero();
  const double k2 = -0.5 / (sg * sg);
  for (int i = 0; i < n; ++i) {
    const BlobPixel& q = smp[i];
    const double dx = q.x - c.x(), dy = q.y - c.y();
    const Eigen::Vector4d f(std::exp(k2 * (dx * dx + dy * dy)), 1.0, q.x - x0, q.y - y0);
    M4.noalias() += f * f.transpose();
    q4 += q.response * f;
  }
  const Eigen::Vector4d ab = M4.ldlt().solve(q4);
  if (!ab.allFinite()) return false;
  double rss = 0.0;
  for (int i = 0; i < n; ++i) {
    const BlobPixel& q = smp[i];
    const double dx = q.x - c.x(), dy = q.y - c.y();
    const double r = q.response - (ab(0) * std::exp(k2 * (dx * dx + dy * dy)) + ab(1) + ab(2) * (q.x - x0) +
                                   ab(3) * (q.y - y0));
    rss += r * r;
  }
  const double amp = ab(0), rms = std::sqrt(rss / n);
  // A compact bump well above the noise and the fit residual.
  if (!(amp > t) || !(amp > 4.0 * rms) || !(rms < 2.0 * sigma_m + 0.15 * amp)) return false;
  // Centred on the set itself: the set holds a pixel within max(1.5, s / 2) of the bump's centre.
  // Where the combing test kept a marker's centre, the marker is detected and the set is its rim:
  // it stays dropped, so a detected marker's blob is never changed and never split.
  {
    const double near2 = std::max(2.25, 0.25 * sg * sg);
    bool centred = false;
    for (int k = 0; k < nruns && !centred; ++k) {
      const CandidateRun& r = runs[k];
      if (r.acc != set) continue;
      const double dy = r.y - c.y();
      const double dx = std::max({0.0, r.x0 - c.x(), c.x() - r.x1});
      centred = dx * dx + dy * dy <= near2;
    }
    if (!centred) return false;
  }
  // (2) The motions. Samples: every other column of the unclipped lit pixels within 2.5 s of c
  // (where the bump is; near-clipped ones left out: their value is unknown), g in `response`.
  const int near_sat = sat - static_cast<int>(std::ceil(cp.tolerance + cp.relative_tolerance * sat));
  int ns = 0;
  double sg1 = 0.0, sg2 = 0.0;
  for (int i = 0; i < n; ++i) {
    const BlobPixel q = smp[i];
    const double dx = q.x - c.x(), dy = q.y - c.y(), r2 = dx * dx + dy * dy;
    if (((q.x - wx0) & 1) != 0 || r2 > 6.25 * sg * sg || frame.row(q.y)[q.x] >= near_sat) continue;
    const double g = std::exp(k2 * r2);
    smp[ns++] = BlobPixel{q.x, q.y, static_cast<float>(g)};
    sg1 += g;
    sg2 += g * g;
  }
  if (ns < 24) return false;
  const double gvar = sg2 - sg1 * sg1 / ns;
  if (!(gvar > 0.0)) return false;
  // Residual energies of motion (dy, dx2 half pixels): combing alone and with the bump; false
  // when the motion puts a clipped pixel of the other field onto an unclipped lit one (then it
  // is not the lit field's motion: that pixel would be clipped in both).
  const auto motion = [&](int dy, int dx2, double& rc, double& rb) noexcept {
    const int ya = (dy & 1) != 0 ? dy : dy - 1, yb = (dy & 1) != 0 ? dy : dy + 1;
    const int xa = dx2 >= 0 ? dx2 / 2 : -((1 - dx2) / 2), xb = (dx2 & 1) != 0 ? xa + 1 : xa;
    double s1 = 0.0, s2 = 0.0, sgr = 0.0;
    for (int i = 0; i < ns; ++i) {
      const BlobPixel& q = smp[i];
      const Pixel* row_a = frame.row(q.y + ya);
      const Pixel* row_b = frame.row(q.y + yb);
      const int o00 = row_a[q.x + xa], o01 = row_a[q.x + xb], o10 = row_b[q.x + xa], o11 = row_b[q.x + xb];
      if (std::max(std::max(o00, o01), std::max(o10, o11)) >= sat) return false;
      const double r = frame.row(q.y)[q.x] - 0.25 * (o00 + o01 + o10 + o11);
      s1 += r;
      s2 += r * r;
      sgr += q.response * r;
    }
    rc = s2 - s1 * s1 / ns;
    const double cg = sgr - sg1 * s1 / ns;
    rb = rc - cg * cg / gvar;
    return true;
  };
  // Whole pixels and the other field's rows first, then the half-pixel neighbours of the best
  // motion for each hypothesis. A motion that alone explains the pixels within the noise
  // (residual sigma sqrt(2) per pixel) decides at once: combing.
  const double noise = std::max(0.5, pix_sigma) * std::sqrt(2.0);
  const double explained = noise * noise * ns;
  double best_c = std::numeric_limits<double>::infinity(), best_b = best_c;
  int bc_dy = 0, bc_dx = 0, bb_dy = 0, bb_dx = 0;
  for (int dy = (V & 1) != 0 ? -V : -V + 1; dy <= V; dy += 2)
    for (int dx2 = -2 * S; dx2 <= 2 * S + 2; dx2 += 2) {
      double rc, rb;
      if (!motion(dy, dx2, rc, rb)) continue;
      if (rc <= explained) return false;
      if (rc < best_c) {
        best_c = rc;
        bc_dy = dy;
        bc_dx = dx2;
      }
      if (rb < best_b) {
        best_b = rb;
        bb_dy = dy;
        bb_dx = dx2;
      }
    }
  if (!(best_c < std::numeric_limits<double>::infinity())) return false;
  for (int h = 0; h < 2; ++h) {
    const int cy0 = h == 0 ? bc_dy : bb_dy, cx0 = h == 0 ? bc_dx : bb_dx;
    for (int ddy = -1; ddy <= 1; ++ddy)
      for (int ddx = -1; ddx <= 1; ++ddx) {
        const int dy = cy0 + ddy, dx2 = cx0 + ddx;
        if ((ddy == 0 && ddx == 0) || dy < -V || dy > V || dx2 < -2 * S || dx2 > 2 * S + 2) continue;
        double rc, rb;
        if (!motion(dy, dx2, rc, rb)) continue;
        if (rc <= explained) return false;
        best_c = std::min(best_c, rc);
        best_b = std::min(best_b, rb);
      }
  }
  if (!(best_b <= 4.0 * explained) || !(best_c >= 3.0 * best_b)) return false;
  centre = c;
  keep2 = 6.25 * sg * sg;
  return true;
}

}  // namespace trocar::vision

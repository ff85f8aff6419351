// Blob tests for combing the pixel test of Krupa 2003 §III (Fig. 4) cannot rule out: light that
// came in from beyond a side border, and the (dis)occlusion edges of an object moving on its own.
#pragma once

#include <algorithm>
#include <cmath>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/blink_taps.hpp"
#include "trocar/vision/blob.hpp"
#include "trocar/vision/field_motion.hpp"

namespace trocar::vision {

/// A field's value at frame position (x, y), bilinear across its rows and along them (clamped).
template <class Pixel>
[[nodiscard]] double field_sample(ImageView<const Pixel> im, int f, double x, double y) noexcept {
  const int w = im.width(), rows = (im.height() - f + 1) / 2;
  x = std::clamp(x, 0.0, w - 1.001);
  const double t = std::clamp((y - f) / 2.0, 0.0, rows - 1.001);
  const int k = static_cast<int>(t), x0 = static_cast<int>(x);
  const double a = t - k, b = x - x0;
  const auto row = [&](int kk) noexcept {
    const Pixel* r = im.row(2 * kk + f);
    return (1.0 - b) * static_cast<double>(r[x0]) + b * static_cast<double>(r[std::min(x0 + 1, w - 1)]);
  };
  return (1.0 - a) * row(k) + a * row(std::min(k + 1, rows - 1));
}

/// Combing that the combing test could not rule out near a side border (only a motion out of
/// the image, or one beyond max_shift, explains it) is decided per blob. A blob within the border
/// band is combing when, on any of its field's rows (1) its field is lit at the nearest border
/// column itself (demodulated amplitude above border_fraction of the blob's peak): the moving
/// object's light came in from beyond the border, while a marker's light ends inside the image;
/// or (2) its field is still lit two columns beyond the blob's first or last pixel on that row
/// (above half the peak): the blob is the border end of a lit structure whose pixels farther in
/// were explained as combing (a marker's blob holds all of its lit pixels; its light falls off
/// within a pixel of the blob's edge). Both limits are at least the combing tolerance.
template <class Pixel>
[[nodiscard]] bool border_combing(ImageView<const Pixel> frame, const Blob& b, double tol, int band,
                                  double border_fraction) noexcept {
  const int W = frame.width(), H = frame.height();
  const bool left = b.bbox.x < band;
  const bool right = b.bbox.right() > W - band;
  if (!left && !right) return false;
  double peak = 0.0;
  for (const BlobPixel& q : b.pixels)
    if (q.y >= 1 && q.y + 1 < H) peak = std::max(peak, demodulated(frame, q.x, q.y));
  const double at_border = std::max(tol, border_fraction * peak);
  const double beyond = std::max(tol, 0.5 * peak);
  const auto lit_beyond = [&](int x0, int x1, int y) noexcept {
    return (x0 - 2 >= 0 && demodulated(frame, x0 - 2, y) > beyond) ||
           (x1 + 2 < W && demodulated(frame, x1 + 2, y) > beyond);
  };
  const int parity = first_row(b.field);
  for (int y = b.bbox.y + (((b.bbox.y & 1) != parity) ? 1 : 0); y < b.bbox.bottom(); y += 2) {
    if (y < 1 || y + 1 >= H) continue;
    if (left && demodulated(frame, 0, y) > at_border) return true;
    if (right && demodulated(frame, W - 1, y) > at_border) return true;
  }
  // The pixels are in raster order within the blob: each row's first and last pixel.
  int row = -1, x0 = 0, x1 = 0;
  for (const BlobPixel& q : b.pixels) {
    if (q.y != row) {
      if (row >= 1 && row + 1 < H && lit_beyond(x0, x1, row)) return true;
      row = q.y;
      x0 = x1 = q.x;
    }
    x0 = std::min(x0, q.x);
    x1 = std::max(x1, q.x);
  }
  return row >= 1 && row + 1 < H && lit_beyond(x0, x1, row);
}

/// (Dis)occlusion by an object moving on its own (FieldShift::second): where the object covers in
/// one field what the other field sees, the frame holds content that only one field shows, and
/// no motion of the other field explains it. Such a blob's dark rows show the object (the lit
/// field's view of it moved by the second motion), and the object's support lies beside it:
/// - a laser-field blob at p: the LED field there, O(p + d), is the object seen by the laser field
///   at p + d - d2 (median |difference| within the tolerance), and around that place the laser
///   field is the object's (explained by d2, not by d) for at least a third of the pixels;
/// - an LED-field blob at q: the laser field at q - d is the object, O(q - d + d2), and less than
///   half of the LED field's own pixels around the blob are the object's (an LED on the object
///   sits on its surface, which both fields see: its surroundings move by d2).
/// Blobs are in frame coordinates; `raw` is the frame as it came, `shift` its two motions, `tol` the
/// combing tolerance.
template <class Pixel>
[[nodiscard]] bool occluded_by_second(ImageView<const Pixel> raw, const Blob& b, double tol,
                                      Field laser_field, const FieldShift& shift) noexcept {
  const int W = raw.width(), H = raw.height();
  const int lf = first_row(laser_field), of = 1 - lf;
  const bool laser = first_row(b.field) == lf;
  const Vec2<double> d = shift.d, d2 = shift.second;
  // 1. The dark rows are the object (the median over the blob's pixels, by partial counting).
  int n = 0, close = 0;
  for (const BlobPixel& q : b.pixels) {
    double dark, object;
    if (laser) {
      dark = field_sample(raw, of, q.x + d.x(), q.y + d.y());
      object = field_sample(raw, lf, q.x + d.x() - d2.x(), q.y + d.y() - d2.y());
    } else {
      dark = field_sample(raw, lf, q.x - d.x(), q.y - d.y());
      object = field_sample(raw, of, q.x - d.x() + d2.x(), q.y - d.y() + d2.y());
    }
    ++n;
    close += std::abs(dark - object) <= tol ? 1 : 0;
  }
  if (n == 0 || 2 * close < n) return false;
  // 2. The object's support beside it: the box grown by 4 px.
  const int x0 = b.bbox.x - 4, x1 = b.bbox.right() + 4, y0 = b.bbox.y - 4, y1 = b.bbox.bottom() + 4;
  int ring = 0, object = 0;
  if (laser) {
    const Vec2<double> off = d - d2;  // where the laser field sees the object the LED field shows
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        const int qx = static_cast<int>(std::lround(x + off.x()));
        int qy = static_cast<int>(std::lround(y + off.y()));
        if ((qy & 1) != lf) ++qy;
        if (qx < 2 || qy < 2 || qx >= W - 2 || qy >= H - 2) continue;
        ++ring;
        const double l = raw.row(qy)[qx];
        const bool by2 = std::abs(l - field_sample(raw, of, qx + d2.x(), qy + d2.y())) <= tol;
        const bool by1 = std::abs(l - field_sample(raw, of, qx + d.x(), qy + d.y())) <= 2.0 * tol;
        object += by2 && !by1 ? 1 : 0;
      }
    return ring > 0 && 3 * object >= ring;
  }
  for (int y = y0; y <= y1; ++y) {
    if ((y & 1) != of) continue;
    for (int x = x0; x <= x1; ++x) {
      if (x >= b.bbox.x - 1 && x <= b.bbox.right() && y >= b.bbox.y - 1 && y <= b.bbox.bottom()) continue;
      if (x < 2 || y < 2 || x >= W - 2 || y >= H - 2) continue;
      ++ring;
      const double o = raw.row(y)[x];
      object += std::abs(o - field_sample(raw, lf, x - d2.x(), y - d2.y())) <= tol ? 1 : 0;
    }
  }
  return ring > 0 && 2 * object < ring;
}

/// Combing that no resampling explains: where a moving object uncovers the background, one field
/// sees the background and the other the object. Such a blob's lit rows continue the far side's
/// rows (same surface), and its dark rows continue the near side's dark rows (the object); a
/// marker's lit rows stand out from both sides. Tested per row on bands 2..4 px beside the box;
/// `fraction` of the blob's amplitude is the tolerance (MarkerDetectorConfig::occlusion_fraction).
template <class Pixel>
[[nodiscard]] bool occlusion_like(ImageView<const Pixel> frame, const Blob& b, double fraction) noexcept {
  const int W = frame.width(), H = frame.height();
  const int parity = first_row(b.field);
  const int xl0 = b.bbox.x - 4, xl1 = b.bbox.x - 2, xr0 = b.bbox.right() + 1, xr1 = b.bbox.right() + 3;
  if (xl0 < 0 || xr1 >= W) return false;
  int rows = 0, hits = 0;
  for (int y = b.bbox.y + (((b.bbox.y & 1) != parity) ? 1 : 0); y < b.bbox.bottom(); y += 2) {
    if (y < 1 || y + 1 >= H) continue;
    const Pixel* a = frame.row(y);
    const Pixel* u = frame.row(y - 1);
    const Pixel* d = frame.row(y + 1);
    const auto mean = [](const Pixel* r, int x0, int x1) noexcept {
      double s = 0.0;
      for (int x = x0; x <= x1; ++x) s += r[x];
      return s / (x1 - x0 + 1);
    };
    const double ai = mean(a, b.bbox.x, b.bbox.right() - 1), al = mean(a, xl0, xl1), ar = mean(a, xr0, xr1);
    const double bi = 0.5 * (mean(u, b.bbox.x, b.bbox.right() - 1) + mean(d, b.bbox.x, b.bbox.right() - 1));
    const double bl = 0.5 * (mean(u, xl0, xl1) + mean(d, xl0, xl1));
    const double br = 0.5 * (mean(u, xr0, xr1) + mean(d, xr0, xr1));
    const double m = ai - bi;
    if (!(m > 0.0)) continue;
    ++rows;
    const double k = fraction * m;
    const bool object_left = std::abs(bi - bl) < k && std::abs(ai - ar) < k;
    const bool object_right = std::abs(bi - br) < k && std::abs(ai - al) < k;
    if (object_left || object_right) ++hits;
  }
  return rows >= 2 && hits * 5 >= rows * 3;
}

}  // namespace trocar::vision

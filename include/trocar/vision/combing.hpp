// Motion-artifact (interlace combing) suppression of Krupa et al. 2003 §III (Fig. 4): a detected
// pixel whose horizontal pattern is explained by the other field's lines under some motion is
// combing, not a blinking marker. Extended here to vertical and sub-pixel motion and to clipping.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstdlib>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"

namespace trocar::vision {

/// How detected pixels are tested against the other field.
enum class CombingTest : std::uint8_t {
  Off,              ///< no suppression
  HorizontalShift,  ///< the paper's test: the row's pattern equals line y-1 or y+1 shifted by an integer dx
  Envelope,         ///< the row's pattern lies, pixel by pixel, inside the envelope of two other-field
                    ///< lines (y-3,y-1), (y-1,y+1) or (y+1,y+3) at columns x+dx, x+dx+1: any bilinear
                    ///< (sub-pixel, vertical up to 3 lines) resampling of the other field, clipped or not
};

/// Parameters of the combing test.
struct CombingParams {
  CombingTest test{CombingTest::Envelope};
  int half_width{3};       ///< the pattern is columns x-half_width .. x+half_width
  int max_shift{10};       ///< horizontal motion searched, pixels (both directions)
  int max_vertical{3};     ///< vertical motion searched: 1 (pairs y-1,y+1 only) or 3
  double tolerance{6.0};   ///< allowed difference, grey levels (set from the noise by the detector)
  double relative_tolerance{0.04};  ///< plus this fraction of the pixel value (gain differences)
};

/// True when the detected pixel (x, y) is explained by motion of the other field (drop it).
/// Cost: O(max_shift * half_width) per call with early exits; only detected pixels are tested.
template <class P>
[[nodiscard]] bool is_combing(ImageView<const P> img, int x, int y, const CombingParams& p) noexcept {
  if (p.test == CombingTest::Off) return false;
  const int W = img.width();
  const int H = img.height();
  const int w = p.half_width;
  const int i0 = std::max(-w, -x);
  const int i1 = std::min(w, W - 1 - x);
  const P* a = img.row(y);
  const auto tol_at = [&](int v) noexcept { return p.tolerance + p.relative_tolerance * static_cast<double>(v); };
  if (p.test == CombingTest::HorizontalShift) {
    for (int dy : {-1, 1}) {
      const int yb = y + dy;
      if (yb < 0 || yb >= H) continue;
      const P* b = img.row(yb);
      for (int dx = -p.max_shift; dx <= p.max_shift; ++dx) {
        bool match = true;
        for (int i = i0; i <= i1 && match; ++i) {
          const int xb = x + i + dx;
          if (xb < 0 || xb >= W) continue;
          const int av = a[x + i];
          match = std::abs(av - static_cast<int>(b[xb])) <= tol_at(av);
        }
        if (match) return true;
      }
    }
    return false;
  }
  // Envelope test. Pairs of other-field lines bracketing the scene line y after vertical motion.
  const int pairs[3][2] = {{y - 1, y + 1}, {y - 3, y - 1}, {y + 1, y + 3}};
  const int npairs = p.max_vertical >= 2 ? 3 : 1;
  const int av0 = a[x];
  const double tol0 = tol_at(av0);
  for (int k = 0; k < npairs; ++k) {
    const int ya = pairs[k][0];
    const int yb = pairs[k][1];
    if (ya < 0 || yb >= H) continue;
    const P* b0 = img.row(ya);
    const P* b1 = img.row(yb);
    for (int dx = -p.max_shift; dx < p.max_shift; ++dx) {
      // The centre pixel first: it rejects almost every (pair, shift) for a real marker.
      {
        const int xb = x + dx;
        if (xb < 0 || xb + 1 >= W) continue;
        const int lo = std::min(std::min<int>(b0[xb], b0[xb + 1]), std::min<int>(b1[xb], b1[xb + 1]));
        const int hi = std::max(std::max<int>(b0[xb], b0[xb + 1]), std::max<int>(b1[xb], b1[xb + 1]));
        if (av0 > hi + tol0 || av0 < lo - tol0) continue;
      }
      bool match = true;
      for (int i = i0; i <= i1 && match; ++i) {
        if (i == 0) continue;
        const int xb = x + i + dx;
        if (xb < 0 || xb + 1 >= W) continue;
        const int av = a[x + i];
        const double tol = tol_at(av);
        const int lo = std::min(std::min<int>(b0[xb], b0[xb + 1]), std::min<int>(b1[xb], b1[xb + 1]));
        const int hi = std::max(std::max<int>(b0[xb], b0[xb + 1]), std::max<int>(b1[xb], b1[xb + 1]));
        match = !(av > hi + tol || av < lo - tol);
      }
      if (match) return true;
    }
  }
  return false;
}

}  // namespace trocar::vision

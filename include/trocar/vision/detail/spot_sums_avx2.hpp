// The spot fit's sums (detail/spot_sums.hpp) compiled for AVX2, picked at run time for 8-bit frames.
#pragma once

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/detail/avx2_dispatch.hpp"
#include "trocar/vision/detail/spot_sums.hpp"

#ifdef TROCAR_BLINK_AVX2_DISPATCH
namespace trocar::vision::detail {

/// spot_sums_body() for AVX2.
template <class Pixel>
__attribute__((target("avx2"))) void spot_sums_avx2(ImageView<const Pixel> frame, const Rect& r, int parity,
                                                    const Vec2<double>& c, int sat, double floor_m,
                                                    SpotSums& out) noexcept {
  spot_sums_body<Pixel>(frame, r, parity, c, sat, floor_m, out);
}

}  // namespace trocar::vision::detail
#endif

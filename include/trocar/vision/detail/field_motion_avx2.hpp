// AVX2 version of the 8-bit field resampling (vision/field_motion.hpp): the portable kernel of
// detail/field_motion_kernels.hpp compiled for AVX2, picked at run time.
#pragma once

#include <cstdint>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/detail/avx2_dispatch.hpp"
#include "trocar/vision/detail/field_motion_kernels.hpp"

#ifdef TROCAR_BLINK_AVX2_DISPATCH
namespace trocar::vision::detail {

[[gnu::target("avx2")]] inline void compensate_field_u8_avx2(ImageView<const std::uint8_t> in, Field keep,
                                                             const Vec2<double>& d,
                                                             ImageView<std::uint8_t> out,
                                                             std::int32_t* v) noexcept {
  compensate_field_u8_body(in, keep, d, out, v);
}

}  // namespace trocar::vision::detail
#endif

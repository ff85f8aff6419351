// Camera concepts: the interlaced endoscope camera of Krupa 2003 §III, a progressive mono or colour
// camera with its intrinsics, and a calibrated stereo pair (Tamadazte 2014 §V.A, the stereoscope
// of Gras 2016 §III). grab() is called from the vision thread only.
#pragma once

#include <concepts>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/types.hpp"

namespace trocar::hw {

/// An interlaced video source: the endoscope camera. grab() blocks until the next frame (or
/// fails with Errc::kDeviceError) and is called from one thread, the vision thread. The frame's
/// view stays valid until the next grab(). Pixel type: uint8, uint16 or float.
template <class C>
concept InterlacedCamera = requires(C& cam, const C& ccam) {
  typename C::pixel_type;
  requires PixelType<typename C::pixel_type>;
  { cam.grab() } -> std::same_as<Result<InterlacedFrame<typename C::pixel_type>>>;
  { ccam.width() } -> std::convertible_to<int>;
  { ccam.height() } -> std::convertible_to<int>;
};

/// A progressive camera, mono (uint8, uint16, float) or colour (Rgb8). grab() blocks until the
/// next frame (or fails with kDeviceError), from the vision thread only; the view stays valid
/// until the next grab(). intrinsics() (pixels; size included) does not block.
template <class C>
concept ProgressiveCamera = requires(C& cam, const C& ccam) {
  typename C::pixel_type;
  requires CameraPixel<typename C::pixel_type>;
  { cam.grab() } -> std::same_as<Result<Frame<typename C::pixel_type>>>;
  { ccam.intrinsics() } -> std::convertible_to<Intrinsics<double>>;
};

/// A synchronised stereo pair: grab() returns both frames of one exposure (same rules as
/// ProgressiveCamera); calibration() gives both intrinsics and T_left_right without blocking.
template <class C>
concept StereoCamera = requires(C& cam, const C& ccam) {
  typename C::pixel_type;
  requires CameraPixel<typename C::pixel_type>;
  { cam.grab() } -> std::same_as<Result<StereoFrame<typename C::pixel_type>>>;
  { ccam.calibration() } -> std::convertible_to<StereoCalibration>;
};

}  // namespace trocar::hw

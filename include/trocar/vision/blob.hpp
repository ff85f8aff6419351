// The hand-over type between the marker detector and later stages (LED contours, tracking): a
// connected set of detected pixels of one field, with its bounding box and weighted centroid.
// Pixel lists are non-owning spans into the detector's workspace: valid while the MarkerDetection
// that handed the blob out is current() (until the detector's next frame, reset or destruction).
#pragma once

#include <cstdint>
#include <span>

#include "trocar/core/types.hpp"

namespace trocar::vision {

/// A blob's verdict (Krupa 2003 §III, the S/N check): passed, failed the pixel count, partly
/// unobservable (on a saturated highlight: its observable part does not show enough to pass), or
/// failed only the temporal confirmation.
enum class MarkerVerdict : std::uint8_t { kPassed, kFailedSnr, kPartlyUnobservable, kUnconfirmed };

/// A detected pixel: frame coordinates and its high-pass filter response (positive).
struct BlobPixel {
  std::int32_t x{0};
  std::int32_t y{0};
  float response{0.0f};
};

/// A connected set of detected pixels of one field.
struct Blob {
  Field field{Field::Even};             ///< the field whose rows the pixels lie on
  Rect bbox{};                          ///< frame coordinates, inclusive of every pixel
  int pixel_count{0};                   ///< number of detected pixels
  double response_sum{0.0};             ///< sum of the pixels' filter responses
  Vec2<double> centroid{0.0, 0.0};      ///< response-weighted centre, frame pixels
  std::span<const BlobPixel> pixels{};  ///< the pixels (non-owning)
  Vec2<double> centre{0.0, 0.0};        ///< refined centre (Gaussian fit of a laser spot; else = centroid)
  double elongation{1.0};               ///< sqrt of the ratio of the principal second moments
  bool snr_passed{false};               ///< the S/N check: at least the detector's min_marker_pixels pixels
  bool unconfirmed{false};   ///< failed only the temporal confirmation (nothing near it last frame)
  int unobservable{0};       ///< unobservable pixels (saturated in both fields) the spot touches
  double centre_sigma{0.0};  ///< 1-sigma of `centre` along its least certain direction, px (0: not estimated)
  bool regrown{false};  ///< regrown on its observable pixels next to clipped ones (vision/saturation.hpp)
  bool centre_fitted{false};                         ///< `centre` is the Gaussian fit (else the centroid)
  MarkerVerdict verdict{MarkerVerdict::kFailedSnr};  ///< why it passed or failed (set with snr_passed)
};

}  // namespace trocar::vision

// The hand-over type between the marker detector and later stages (LED contours, tracking): a
// connected set of detected pixels of one field, with its bounding box and weighted centroid.
// Pixel lists are non-owning spans into the detector's workspace: valid while the MarkerDetection
// that handed the blob out is current() (until the detector's next frame, reset or destruction).
#pragma once

#include <cstdint>
#include <span>

#include "trocar/core/types.hpp"

namespace trocar::vision {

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
  bool unconfirmed{false};  ///< failed only the temporal confirmation (nothing near it last frame)
};

}  // namespace trocar::vision

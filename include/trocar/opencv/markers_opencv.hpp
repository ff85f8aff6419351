// cv::Mat adapters for the blinking-marker detector (Krupa 2003 §III): views of 8/16-bit
// single-channel Mats, detection and display removal on Mats, and an annotated drawing.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <span>

#include "trocar/core/image.hpp"
#include "trocar/core/result.hpp"
#include "trocar/vision/blink_filter.hpp"
#include "trocar/vision/marker_detector.hpp"
#include "trocar/vision/marker_removal.hpp"

namespace trocar::cvx {

template <class P>
constexpr int mat_type_of() noexcept {
  return sizeof(P) == 1 ? CV_8UC1 : CV_16UC1;
}

/// A read-only view of a single-channel 8- or 16-bit Mat (no copy); kInvalidArgument for another type.
template <vision::BlinkPixel P>
[[nodiscard]] Result<ImageView<const P>> as_view(const cv::Mat& m) noexcept {
  if (m.empty()) return fail(Errc::kEmptyInput, "as_view: empty cv::Mat");
  if (m.type() != mat_type_of<P>())
    return fail(Errc::kInvalidArgument, "as_view: cv::Mat type differs from the pixel type");
  return ImageView<const P>::create(m.ptr<P>(0), m.cols, m.rows, static_cast<std::ptrdiff_t>(m.step[0]));
}

/// A mutable view of a single-channel 8- or 16-bit Mat (no copy).
template <vision::BlinkPixel P>
[[nodiscard]] Result<ImageView<P>> as_mutable_view(cv::Mat& m) noexcept {
  if (m.empty()) return fail(Errc::kEmptyInput, "as_mutable_view: empty cv::Mat");
  if (m.type() != mat_type_of<P>())
    return fail(Errc::kInvalidArgument, "as_mutable_view: cv::Mat type differs from the pixel type");
  return ImageView<P>::create(m.ptr<P>(0), m.cols, m.rows, static_cast<std::ptrdiff_t>(m.step[0]));
}

/// A Mat header over a view (no copy; the view must outlive it).
template <vision::BlinkPixel P>
[[nodiscard]] cv::Mat as_mat(ImageView<const P> v) {
  return cv::Mat(v.height(), v.width(), mat_type_of<P>(), const_cast<P*>(v.data()),
                 static_cast<std::size_t>(v.stride_bytes()));
}

/// Runs the detector on a Mat.
template <vision::BlinkPixel P>
[[nodiscard]] Result<vision::MarkerDetection> detect(vision::MarkerDetector<P>& det,
                                                     const cv::Mat& frame) noexcept {
  auto v = as_view<P>(frame);
  if (!v) return v.error();
  return det.detect(*v);
}

/// Removes the detected markers (lasers and LEDs, passing or not) from a Mat in place, for
/// display. kSafetyStop when the detection is stale (its detector has run again).
template <vision::BlinkPixel P>
Status remove_markers(cv::Mat& frame, const vision::MarkerDetection& d, int margin = 2) noexcept {
  auto v = as_mutable_view<P>(frame);
  if (!v) return v.error();
  for (const auto& set : {d.passing_lasers(), d.rejected_lasers(), d.passing_leds(), d.rejected_leds()}) {
    if (!set) return set.error();
    TROCAR_TRY(vision::remove_markers<P>(*v, *set, margin));
  }
  return ok();
}

/// An 8-bit BGR drawing of the detection: laser spots in green, LEDs in orange (bounding boxes,
/// centroids), blobs that failed the S/N check in red, the lasers' centre as a cross. A stale
/// detection draws no blobs.
inline cv::Mat draw_detection(const cv::Mat& gray8, const vision::MarkerDetection& d) {
  cv::Mat bgr;
  cv::cvtColor(gray8, bgr, cv::COLOR_GRAY2BGR);
  const auto box = [&](const vision::Blob& b, const cv::Scalar& ok) {
    const cv::Scalar c = b.snr_passed ? ok : cv::Scalar(0, 0, 255);
    cv::rectangle(bgr, cv::Rect(b.bbox.x - 2, b.bbox.y - 2, b.bbox.width + 4, b.bbox.height + 4), c, 1);
    cv::circle(bgr, cv::Point2d(b.centroid.x(), b.centroid.y()), 1, c, -1);
  };
  for (const auto& set : {d.passing_lasers(), d.rejected_lasers()})
    for (const vision::Blob& b : set.value_or(std::span<const vision::Blob>{})) box(b, cv::Scalar(0, 220, 0));
  for (const auto& set : {d.passing_leds(), d.rejected_leds()})
    for (const vision::Blob& b : set.value_or(std::span<const vision::Blob>{}))
      box(b, cv::Scalar(0, 160, 255));
  const auto& c = d.laser_centre_unchecked();
  if (c.spots > 0) {
    const cv::Point2d p(c.uv.x(), c.uv.y());
    cv::drawMarker(bgr, p, cv::Scalar(255, 255, 0), cv::MARKER_CROSS, 16, 2);
    cv::rectangle(bgr, cv::Rect(static_cast<int>(p.x) - 5, static_cast<int>(p.y) - 5, 11, 11),
                  cv::Scalar(255, 255, 0), 1);
  }
  return bgr;
}

}  // namespace trocar::cvx

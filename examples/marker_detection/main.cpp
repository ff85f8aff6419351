// Blinking-marker detection on a simulated interlaced endoscope frame (Krupa et al. 2003 §III):
// writes marker_detection.png (left: the frame annotated with the detected laser spots, LEDs and
// the spots' centre; right: the display image with the markers removed) and a text summary.
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "trocar/opencv/markers_opencv.hpp"
#include "trocar/sim/endoscope.hpp"
#include "trocar/vision/marker_detector.hpp"

int main() {
  using namespace trocar;
  auto scene = sim::EndoscopeScene::make_default(11);
  if (!scene) {
    std::fprintf(stderr, "scene: %s\n", scene.error().message);
    return 1;
  }
  // A marker-less instrument moving across the view: real combing at its edges.
  sim::Cylinder tool;
  tool.tip = Vec3<double>(-0.012, 0.01, 0.1);
  tool.axis = Vec3<double>(-0.3, -1.0, -1.2).normalized();
  tool.velocity = Vec3<double>(0.012, -0.001, 0.0);  // ~2 px per field
  scene->set_instruments({tool});
  const auto& K = scene->camera().intrinsics();
  cv::Mat frame(K.height, K.width, CV_8UC1);
  auto view = cvx::as_mutable_view<std::uint8_t>(frame);
  if (!view) return 1;
  // Video: the detector is fed consecutive frames (25 per second) with the video configuration
  // (temporal confirmation on: a marker must have been seen near the same place in the previous
  // frame, so the first frame passes nothing). The last frame, t = 0.8 s, is annotated.
  auto det = vision::MarkerDetector<std::uint8_t>::create(vision::MarkerDetectorConfig::video());
  if (!det) return 1;
  sim::FrameTruth truth;
  const int frames = 10;
  const double t = 0.8;
  Result<vision::MarkerDetection> d = fail(Errc::kInvalidArgument, "no frame");
  for (int k = frames - 1; k >= 0; --k) {
    if (!scene->render(t - 0.04 * k, *view, &truth)) return 1;
    d = cvx::detect(*det, frame);
    if (!d) {
      std::fprintf(stderr, "detect: %s\n", d.error().message);
      return 1;
    }
  }
  cv::Mat annotated = cvx::draw_detection(frame, *d);
  for (const auto& m : truth.lasers)
    if (m.visible) cv::circle(annotated, cv::Point2d(m.uv.x(), m.uv.y()), 3, cv::Scalar(255, 0, 255), 1);
  for (const auto& m : truth.leds)
    if (m.visible) cv::circle(annotated, cv::Point2d(m.uv.x(), m.uv.y()), 3, cv::Scalar(255, 0, 255), 1);

  cv::Mat display = frame.clone();
  if (!cvx::remove_markers<std::uint8_t>(display, *d)) return 1;
  cv::Mat display_bgr, side;
  cv::cvtColor(display, display_bgr, cv::COLOR_GRAY2BGR);
  cv::hconcat(annotated, display_bgr, side);
  cv::putText(side, "detected: lasers green, LEDs orange, centre cyan, truth magenta", cv::Point(8, 20),
              cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1);
  cv::putText(side, "display: markers removed", cv::Point(K.width + 8, 20), cv::FONT_HERSHEY_SIMPLEX, 0.5,
              cv::Scalar(255, 255, 255), 1);
  cv::imwrite("marker_detection.png", side);

  FILE* out = std::fopen("marker_detection.txt", "w");
  for (FILE* f : {stdout, out}) {
    if (f == nullptr) continue;
    std::fprintf(f, "frame %d of a video, t = %.2f s, thresholds even %d odd %d (robust sigma %.0f / %.0f)\n",
                 frames, t, d->stats.threshold[0], d->stats.threshold[1], d->stats.sigma[0],
                 d->stats.sigma[1]);
    std::fprintf(f, "candidates %d, removed as combing %d\n", d->stats.candidates, d->stats.combing_dropped);
    for (const auto& set : {*d->passing_lasers(), *d->rejected_lasers()})
      for (const auto& b : set)
        std::fprintf(f, "laser blob  (%7.2f, %7.2f) %4d px  S/N %s\n", b.centroid.x(), b.centroid.y(),
                     b.pixel_count, b.snr_passed ? "ok" : "FAILED");
    for (const auto& set : {*d->passing_leds(), *d->rejected_leds()})
      for (const auto& b : set)
        std::fprintf(f, "LED blob    (%7.2f, %7.2f) %4d px  S/N %s\n", b.centroid.x(), b.centroid.y(),
                     b.pixel_count, b.snr_passed ? "ok" : "FAILED");
    for (const auto& m : truth.lasers)
      std::fprintf(f, "truth laser %d (%7.2f, %7.2f) r %.1f px %s\n", m.index, m.uv.x(), m.uv.y(),
                   m.radius_px, m.visible ? "visible" : "hidden");
    for (const auto& m : truth.leds)
      std::fprintf(f, "truth LED   %d (%7.2f, %7.2f) r %.1f px %s\n", m.index, m.uv.x(), m.uv.y(),
                   m.radius_px, m.visible ? "visible" : "hidden");
    auto c = d->laser_centre();
    if (c)
      std::fprintf(f, "laser centre (%.2f, %.2f) from %d spots; truth (%.2f, %.2f)\n", c->uv.x(), c->uv.y(),
                   c->spots, truth.laser_centre_uv.x(), truth.laser_centre_uv.y());
    else
      std::fprintf(f, "laser centre: %s\n", c.error().message);
    const auto leds = d->leds_for_servo();
    std::fprintf(f, "LEDs for the servo: %s\n", leds ? "3 passing" : leds.error().message);
  }
  if (out) std::fclose(out);
  return 0;
}

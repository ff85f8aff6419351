// libFuzzer target for the marker detector: the input chooses the frame size, stride, pixel
// depth and detector parameters, the rest are pixels. Any input must give a value or a clear
// error: no crash, no sanitizer report, no non-finite centre.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <vector>

#include "trocar/vision/marker_detector.hpp"
#include "trocar/vision/marker_removal.hpp"

namespace {

template <class P>
void run(const std::uint8_t* data, std::size_t size, int w, int h, int pad,
         const trocar::vision::MarkerDetectorConfig& c, bool use_roi_call, const trocar::Rect& roi) {
  using namespace trocar;
  const std::size_t stride_px = static_cast<std::size_t>(w + pad);
  std::vector<P> px(stride_px * static_cast<std::size_t>(h > 0 ? h : 0) + 1, P{0});
  for (std::size_t i = 0; i < px.size() && size > 0; ++i) {
    unsigned v = data[(i * sizeof(P)) % size];
    if (sizeof(P) == 2) v |= static_cast<unsigned>(data[(i * sizeof(P) + 1) % size]) << 8;
    px[i] = static_cast<P>(v);
  }
  auto view = ImageView<const P>::create(px.data(), w, h, static_cast<std::ptrdiff_t>(stride_px * sizeof(P)));
  if (!view) return;
  auto det = vision::MarkerDetector<P>::create(c);
  if (!det) return;
  for (int k = 0; k < 2; ++k) {
    auto d = use_roi_call ? det->detect(*view, roi) : det->detect(*view);
    if (!d) continue;
    if (auto centre = d->laser_centre(); centre && !centre->uv.allFinite()) __builtin_trap();
    // Passing spans hold only passing blobs, rejected ones only failing blobs.
    for (const auto& set : {*d->passing_lasers(), *d->passing_leds()})
      for (const auto& b : set)
        if (!b.snr_passed || !b.centroid.allFinite() || !b.centre.allFinite()) __builtin_trap();
    for (const auto& set : {*d->rejected_lasers(), *d->rejected_leds()})
      for (const auto& b : set)
        if (b.snr_passed) __builtin_trap();
    if (auto s = d->lasers_for_servo();
        s && (s->size() < 1 || s->size() > static_cast<std::size_t>(c.expected_lasers)))
      __builtin_trap();
    auto mut = ImageView<P>::create(px.data(), w, h, static_cast<std::ptrdiff_t>(stride_px * sizeof(P)));
    if (mut) {
      for (const auto& set :
           {*d->passing_lasers(), *d->rejected_lasers(), *d->passing_leds(), *d->rejected_leds()})
        (void)vision::remove_markers<P>(*mut, set);
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 12) return 0;
  const int w = 1 + data[0] % 96;
  const int h = 1 + data[1] % 80;
  const int pad = data[2] % 5;
  trocar::vision::MarkerDetectorConfig c;
  c.threshold_even = (data[3] & 1) ? 0 : data[4] * 16;
  c.threshold_odd = (data[3] & 2) ? 0 : data[5] * 16;
  c.combing.test = static_cast<trocar::vision::CombingTest>(data[6] % 4);
  c.combing.max_shift = data[7] % 12;
  c.combing.half_width = data[8] % 5;
  c.combing.max_vertical = data[8] % 4;
  c.min_blob_pixels = 1 + data[9] % 6;
  c.min_marker_pixels = 1 + data[10] % 12;
  c.max_blobs_per_field = 1 + data[11] % 20;
  c.use_roi = (data[3] & 4) != 0;
  c.max_candidates = (data[3] & 8) ? 1 + data[4] : 0;
  c.laser_field = (data[3] & 16) ? trocar::Field::Odd : trocar::Field::Even;
  const trocar::Rect roi{data[4] % 100 - 4, data[5] % 90 - 4, data[6] % 100, data[7] % 90};
  const bool roi_call = (data[3] & 32) != 0;
  if (data[3] & 64)
    run<std::uint16_t>(data + 12, size - 12, w, h, pad, c, roi_call, roi);
  else
    run<std::uint8_t>(data + 12, size - 12, w, h, pad, c, roi_call, roi);
  return 0;
}

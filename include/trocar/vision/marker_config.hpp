// Settings of the blinking-marker detector (Krupa 2003 §III) and its per-frame results: the laser
// pattern's centre and the statistics of each stage.
#pragma once

#include <array>
#include <cstdint>

#include "trocar/core/types.hpp"
#include "trocar/vision/combing.hpp"
#include "trocar/vision/field_motion.hpp"
#include "trocar/vision/saturation.hpp"

namespace trocar::vision {

/// Parameters of the detector (MarkerDetector::check() gives the ranges). Response thresholds are
/// in filter units (kBlinkLitGain per grey level of marker amplitude). docs/markers.md explains
/// each stage's options.
struct MarkerDetectorConfig {
  Field laser_field{Field::Even};  ///< field in which the lasers are lit; the LEDs are lit in the other
  int expected_lasers{4};          ///< laser spots in the pattern [1, 8]
  int expected_leds{3};            ///< LEDs on the instrument [0, 8]

  std::int32_t threshold_even{0};  ///< response threshold on even rows (0: automatic)
  std::int32_t threshold_odd{0};   ///< response threshold on odd rows (0: automatic)
  double threshold_sigmas{7.0};    ///< automatic threshold, in robust sigmas of the field's response
  double min_amplitude{2.0};       ///< automatic threshold at least this marker amplitude (grey levels)
  int noise_rows{16};              ///< rows per field sampled for the noise estimate [1, 4096]
  int noise_row_samples{480};      ///< about this many samples per sampled row (0: every 2nd column)
  int noise_every{1};              ///< estimate the noise on every n-th full-frame search [1, 1e5]

  bool compensate_motion{true};  ///< detect on the frame with the LED field moved to the laser field's pose
  FieldShiftParams motion{};     ///< the field shift search's range and samples
  double motion_gain{0.97};      ///< compensate when the residual at the shift is below this of the still one
  double motion_min_shift{0.25};  ///< and the shift is at least this long (px)
  int compensated_max_shift{2};   ///< the combing test's horizontal range on the compensated frame (px)
  /// The combing test's relative tolerance on the compensated frame [0, 1]: there the fields show
  /// the scene at one pose and differ by noise and resampling error, not by a fraction of the
  /// brightness (raise it to combing.relative_tolerance for a camera whose fields differ in gain).
  double compensated_relative_tolerance{0.0};
  bool match_raw{true};  ///< also ask the combing test on the frame as it came
  bool second_motion_occlusion{
      true};  ///< drop the (dis)occlusion blobs of a second motion (occluded_by_second)

  CombingParams combing{};           ///< the motion-artifact (combing) test
  double combing_sigmas{4.0};        ///< > 0: tolerance = max(combing.tolerance, this * pixel sigma)
  bool border_blob_test{true};       ///< decide candidates near a side border per blob (border_combing)
  double border_fraction{0.25};      ///< of the blob's peak: field lit at the border column [0, 1]
  bool faint_rescue{true};           ///< ask weak dropped candidates again per set (faint_bump)
  double faint_max_thresholds{4.0};  ///< weak: response at most this many thresholds [1, 100]

  int min_blob_pixels{4};      ///< smaller connected sets are noise and are dropped
  double max_elongation{3.0};  ///< sqrt of the ratio of the principal second moments; longer: combing
  bool fit_laser_spots{true};  ///< laser centres by a Gaussian fit that skips clipped pixels
  bool occlusion_test{
      false};  ///< drop blobs that look like a (dis)occlusion (occlusion_like; drops real spots too)
  double occlusion_fraction{0.35};  ///< that test's tolerance, of the blob's amplitude [0, 1]
  int min_marker_pixels{8};         ///< the S/N check (Krupa 2003 §III): fewer pixels fail
  double min_marker_sigma{1.0};     ///< a weak blob needs the pixels of a marker of this sigma (px; 0: off)
  int servo_min_lasers{0};  ///< spots laser_centre() needs passing (0: all expected_lasers, the paper's rule)
  Field first_field{
      Field::Even};               ///< the field the camera exposes first (checked by detect(InterlacedFrame))
  bool split_merged_spots{true};  ///< cut a laser spot out of a blob merged with combing (split_merged_spot)
  int max_split_pixels{4000};     ///< larger blobs are not split (bounds the cost)
  double confirm_radius{0.0};     ///< temporal confirmation radius (px; 0: off, 4 in video())
  int confirm_memory{25};         ///< frames a passing marker stays remembered by the confirmation
  int max_blobs_per_field{16};    ///< blobs kept per field, largest response first [1, 1024]

  bool use_roi{true};        ///< search only around the last detections while all markers are found
  int roi_margin{32};        ///< pixels added around each last bounding box [0, 4096]
  int full_frame_every{25};  ///< a full-frame search at least this often (frames)

  double lowpass_alpha{0.6};  ///< temporal low-pass gain on the laser centre (0, 1] (1: no filtering)
  int max_candidates{0};      ///< capacity for above-threshold pixels (0: width * height / 16)
  bool screen_rows{
      true};  ///< the screened scan (screened_scan): same candidates of passing markers, less time
  bool combing_prefilter{
      true};  ///< decide the combing window rejection per run (combing_window): same result

  SaturationParams saturation{};  ///< laser spots touching saturated pixels (vision/saturation.hpp)

  /// The configuration for video, a detector fed consecutive frames: the defaults plus temporal
  /// confirmation (confirm_radius 4 px), which removes the false markers a moving instrument's
  /// edges leave. The defaults alone suit single, unrelated frames (no frame of latency).
  [[nodiscard]] static MarkerDetectorConfig video() noexcept {
    MarkerDetectorConfig c;
    c.confirm_radius = 4.0;
    return c;
  }
};

/// The laser pattern's centre.
struct LaserCentre {
  Vec2<double> uv{0.0, 0.0};  ///< centre of the spot centroids (frame pixels), corrected for hidden spots
  Vec2<double> uv_filtered{0.0, 0.0};  ///< after the temporal low-pass
  int spots{0};                        ///< spots that passed the S/N check
  bool corrected{false};               ///< some spots were hidden and the remembered pattern was used
};

/// Per-frame statistics.
struct MarkerStats {
  std::array<double, 2> sigma{0.0, 0.0};        ///< robust response sigma per field (even, odd)
  std::array<std::int32_t, 2> threshold{0, 0};  ///< thresholds used per field
  int candidates{0};                            ///< pixels above threshold
  int combing_dropped{0};                       ///< of which removed as motion artifacts
  int combing_prefiltered{0};  ///< candidates the combing prefilter kept without asking is_combing
  int blobs_dropped{0};        ///< connected sets below min_blob_pixels
  int blobs_elongated{0};      ///< connected sets dropped by the shape test
  int blobs_occlusion{0};      ///< connected sets dropped as combing at an occlusion boundary
  int blobs_border{0};         ///< blobs near a side border dropped as combing from beyond it
  int faint_asked{0};        ///< weak candidates the combing test dropped, asked again per set (faint_rescue)
  int faint_kept{0};         ///< of which kept: their set is a bump the other field does not show
  int blobs_unconfirmed{0};  ///< blobs failed because nothing lay near them in the previous frame
  bool full_frame{true};     ///< searched the full frame (false: ROIs only)
  bool overflow{false};      ///< more candidates than capacity (detection unreliable)
  Vec2<double> field_shift{0.0, 0.0};  ///< the scene's shift between the fields (compensate_motion)
  bool compensated{false};             ///< the frame was motion-compensated before detection
  int combing_raw{0};  ///< candidates of the compensated frame dropped as combing of the frame as it came
};

}  // namespace trocar::vision

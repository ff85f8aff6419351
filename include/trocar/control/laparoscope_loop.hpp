// The closed loop of Krupa 2003 Fig. 11 over hardware concepts: interlaced frame -> blinking-marker
// detector (§III) -> LED stage -> cross-ratio depth (Krupa 2003 eq. (2)) -> the §V.B procedure
// (recovery.hpp) -> core/command.hpp's CommandGate (finite, saturated) -> RCM robot.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <optional>
#include <span>
#include <string_view>
#include <utility>

#include "trocar/control/recovery.hpp"
#include "trocar/core/command.hpp"
#include "trocar/core/image.hpp"
#include "trocar/core/result.hpp"
#include "trocar/geometry/cross_ratio.hpp"
#include "trocar/geometry/spot_pattern.hpp"
#include "trocar/geometry/surface_leds.hpp"
#include "trocar/hw/concepts.hpp"
#include "trocar/vision/blink_filter.hpp"
#include "trocar/vision/led_stage.hpp"
#include "trocar/vision/marker_detector.hpp"

namespace trocar::control {

/// Why a cycle's command is a stop.
enum class LoopStop : std::uint8_t {
  None,       ///< a (checked) velocity was sent
  Procedure,  ///< the procedure asked for it (S/N check, timeout, failure)
  NotFinite,  ///< the raw command was not finite
  Camera,     ///< no frame
  Detector,   ///< the detector returned an error
  Robot,      ///< the robot refused the last command (stops answering)
};

/// Settings of the loop.
struct LaparoscopeLoopConfig {
  vision::MarkerDetectorConfig detector{vision::MarkerDetectorConfig::video()};
  vision::LedStageConfig led_stage{};
  geometry::DepthOptions<double> depth{};
  double led_p1p2{0.010};  ///< |P1 P2| on the tool, m
  double led_p1p3{0.025};  ///< |P1 P3| on the tool, m
  ProcedureConfig procedure{};
  int max_robot_failures{3};  ///< consecutive refused commands before the procedure is failed
  /// The point P of the tool axis: the diagonals' intersection of the four spots (spot_axis_point)
  /// when all four pass; with fewer, the spots' centre plus the last measured offset from it to the
  /// axis point, if that offset is at most this old (s); else the spots' centre (Krupa 2003 §IV.A).
  double axis_offset_memory_s{2.0};
  bool axis_from_diagonals{true};  ///< false: P is the spots' centre, as in the paper
  /// Predict the tool's own image from its LEDs (needs depth.surface_leds: the camera and the
  /// shaft radius): a laser blob that touches it is taken as hidden by the tool (not expected)
  /// instead of failing its S/N check, and P comes from the spots that do not touch it. Off: the
  /// paper's rule, every expected spot that fails its check stops the servo.
  bool predict_tool_occlusion{false};
  double led_tip_offset{0.004};            ///< from P1 to the tool's tip along the axis, m
  double tool_image_margin_px{2.0};        ///< added to the shaft's image radius, px
  double tool_image_length{0.1};           ///< length of the predicted shaft from the tip, m
  double tool_image_max_rotation{0.01};    ///< the prediction holds until the tool turned this much, rad
  double tool_image_max_insertion{0.002};  ///< ... or moved this much along its axis, m
  /// Two passing laser blobs closer than this (px) are one spot the detector split (a spot on a
  /// highlight's flank), not a surplus spot; 0: off (with merge_overlapping_spots off too, every
  /// passing blob counts).
  double merge_spot_px{2.0};
  /// Two passing laser blobs whose equivalent discs overlap (radius sqrt(2 n / pi) for n pixels on
  /// one field's rows) are one split spot as well: two spots of the pattern lie many radii apart.
  bool merge_overlapping_spots{true};
  /// A spot with fewer pixels than this fraction of the largest of the four is cut (by the tool, a
  /// highlight) and its centre biased: P then comes from the other three and the remembered pattern,
  /// which it does not update; 0: every passing spot is used as it is.
  double pattern_min_pixel_ratio{0.35};
  /// With a remembered four-spot pattern, two passing spots (the others hidden by the tool or lost
  /// without a failing blob) give P from the pattern matched to them (spot_axis_point_two) instead
  /// of leaving the servo without spots; false: fewer than the required spots are absent.
  bool two_spot_pattern{true};
  /// The tool's tip must stay at least this far from the organ at the depth set-point d0* (the tip
  /// lies led_tip_offset beyond P1): create() and set_target() refuse a smaller d0*, m.
  double min_tip_clearance{0.002};
};

/// What one cycle saw and did (for logs, plots and tests).
struct CycleReport {
  double time_s{0.0};
  Stage stage{Stage::Scan};
  ProcedureInput features{};
  hw::RcmVelocity sent{};  ///< the checked command (zero for a stop)
  bool stop{false};
  LoopStop stop_cause{LoopStop::None};
  bool saturated{false};
  std::string_view reason{};
  Status robot_status{};
};

/// The tool's own image as the loop predicts it from the LEDs (predict_tool_occlusion): a capsule
/// from the tip's image to a point of the shaft tool_image_length back, px.
struct ToolImage {
  Vec2<double> tip_uv{Vec2<double>::Zero()};
  Vec2<double> shaft_uv{Vec2<double>::Zero()};
  double tip_radius_px{0.0};    ///< the shaft's image radius at the tip
  double shaft_radius_px{0.0};  ///< ... and at shaft_uv
};

/// The loop: one cycle() per frame. Not thread-safe; cycle() is noexcept and allocation-free after
/// the first frames (the detector and the LED stage size their workspaces on the first frame).
template <hw::InterlacedCamera Camera, hw::RcmVelocityRobot Robot>
requires std::same_as<typename Camera::pixel_type, std::uint8_t>
class LaparoscopeLoop {
 public:
  [[nodiscard]] static Result<LaparoscopeLoop> create(const LaparoscopeLoopConfig& c, Camera& camera,
                                                      Robot& robot) {
    auto det = vision::MarkerDetector<std::uint8_t>::create(c.detector);
    if (!det) return det.error();
    auto proc = RecoveryProcedure::create(c.procedure);
    if (!proc) return proc.error();
    auto spacing = geometry::LedSpacing<double>::create(c.led_p1p2, c.led_p1p3);
    if (!spacing) return spacing.error();
    auto gate = CommandGate<4>::create(hw::command_limits(robot.limits()), robot.period_s());
    if (!gate) return gate.error();
    if (c.predict_tool_occlusion && !c.depth.surface_leds)
      return fail(
          Errc::kInvalidArgument,
          "LaparoscopeLoop: predict_tool_occlusion needs depth.surface_leds (camera and shaft radius)");
    if (c.predict_tool_occlusion &&
        !(c.led_tip_offset >= 0.0 && c.tool_image_margin_px >= 0.0 && c.tool_image_length > 0.0 &&
          c.tool_image_max_rotation >= 0.0 && c.tool_image_max_insertion >= 0.0 && c.merge_spot_px >= 0.0))
      return fail(Errc::kInvalidArgument, "LaparoscopeLoop: invalid tool-image settings");
    if (!(c.merge_spot_px >= 0.0) || !(c.pattern_min_pixel_ratio >= 0.0 && c.pattern_min_pixel_ratio < 1.0) ||
        !(c.led_tip_offset >= 0.0) || !(c.min_tip_clearance >= 0.0))
      return fail(Errc::kInvalidArgument, "LaparoscopeLoop: invalid spot merging, pattern or tip settings");
    if (!(c.procedure.d0_target > c.led_tip_offset + c.min_tip_clearance))
      return fail(Errc::kInvalidArgument,
                  "LaparoscopeLoop: d0* would put the tool's tip within min_tip_clearance of the organ");
    if (camera.width() < 8 || camera.height() < 8 || camera.height() % 2 != 0)
      return fail(Errc::kInvalidArgument,
                  "LaparoscopeLoop: the camera's frame must be at least 8x8, even height");
    return LaparoscopeLoop(c, camera, robot, std::move(*det), *proc, *spacing, *gate);
  }

  /// Grab, detect, measure, decide, check, send.
  CycleReport cycle() noexcept {
    CycleReport r;
    auto frame = camera_->grab();
    if (!frame) return send_stop(r, LoopStop::Camera, "loop: no frame");
    r.time_s = frame->timestamp_s;
    r.features = measure(frame->image, frame->timestamp_s);
    const ProcedureOutput out = procedure_.step(r.features);
    r.stage = out.stage;
    if (out.stage == Stage::Scan) have_pattern_ = false;  // the tool goes elsewhere: forget the pattern
    if (out.stop) return send_stop(r, LoopStop::Procedure, out.reason);
    const hw::RcmCommand cmd = gate_.check(hw::to_vector(out.velocity));
    if (cmd.is_stop()) return send_stop(r, LoopStop::NotFinite, "loop: non-finite command", cmd);
    r.saturated = cmd.saturated();
    r.sent = hw::rcm_velocity(cmd);
    r.stage = procedure_.stage();
    r.robot_status = robot_->send(cmd);
    note_robot(r);
    return r;
  }

  /// The surgeon's set-points of step 6 (RecoveryProcedure::set_target), refusing first a d0* that
  /// would bring the tool's tip within min_tip_clearance of the organ (kInvalidArgument).
  Status set_target(const Vec2<double>& uv, double d0) noexcept {
    if (!(d0 > cfg_.led_tip_offset + cfg_.min_tip_clearance))
      return fail(Errc::kInvalidArgument,
                  "LaparoscopeLoop: d0* would put the tool's tip within min_tip_clearance of the organ");
    return procedure_.set_target(uv, d0);
  }

  [[nodiscard]] RecoveryProcedure& procedure() noexcept { return procedure_; }
  [[nodiscard]] const RecoveryProcedure& procedure() const noexcept { return procedure_; }
  [[nodiscard]] const vision::MarkerDetection* last_detection() const noexcept {
    return have_detection_ ? &detection_ : nullptr;
  }
  /// The predicted tool image while it holds (the tool has not moved beyond the set bounds since
  /// the LEDs it comes from); nullopt without prediction (for display, logging and tests).
  [[nodiscard]] std::optional<ToolImage> tool_image() const noexcept {
    if (!tool_predicted()) return std::nullopt;
    return ToolImage{tool_a_, tool_b_, tool_ra_, tool_rb_};
  }

 private:
  LaparoscopeLoop(const LaparoscopeLoopConfig& c, Camera& cam, Robot& robot,
                  vision::MarkerDetector<std::uint8_t> det, const RecoveryProcedure& proc,
                  const geometry::LedSpacing<double>& spacing, const CommandGate<4>& gate)
      : cfg_(c),
        camera_(&cam),
        robot_(&robot),
        detector_(std::move(det)),
        procedure_(proc),
        spacing_(spacing),
        gate_(gate),
        led_field_(cam.width(), cam.height() / 2, 0.0f) {
    // A fixed LED-stage workspace: cycle() never allocates for it (a larger LED falls back to the
    // blob centres).
    stage_.reserve(128, 64, 512);
  }

  // `why` is always a string literal (the gate keeps the pointer).
  CycleReport& send_stop(CycleReport& r, LoopStop cause, std::string_view why) noexcept {
    const StopReason reason = cause == LoopStop::Camera || cause == LoopStop::Robot
                                  ? StopReason::kDeviceFault
                                  : StopReason::kSafetyCheck;
    return send_stop(r, cause, why, gate_.stop(reason, why.data()));
  }
  CycleReport& send_stop(CycleReport& r, LoopStop cause, std::string_view why,
                         const hw::RcmCommand& cmd) noexcept {
    r.stop = true;
    r.stop_cause = cause;
    r.reason = why;
    r.stage = procedure_.stage();
    robot_->stop();
    r.sent = hw::rcm_velocity(cmd);
    // A stop command keeps the robot at rest (and a simulated robot's clock running).
    r.robot_status = robot_->send(cmd);
    note_robot(r);
    return r;
  }

  void note_robot(CycleReport& r) noexcept {
    tool_rotation_ += std::hypot(r.sent.wx, r.sent.wy) * robot_->period_s();
    tool_insertion_ += std::abs(r.sent.vz) * robot_->period_s();
    if (r.robot_status) {
      robot_failures_ = 0;
      return;
    }
    robot_->stop();
    if (++robot_failures_ >= cfg_.max_robot_failures) procedure_.restart();
    r.stop = true;
    if (r.stop_cause == LoopStop::None) r.stop_cause = LoopStop::Robot;
    r.sent = hw::rcm_velocity(gate_.stop(StopReason::kDeviceFault, "loop: the robot refused the command"));
  }

  // Absent when no blob of the group failed the check and the group is short only because markers
  // are missing (out of the view, hidden): nothing for the servo, but nothing failing either. A
  // rejected blob, a surplus, an overflow or a stale detection is SnrFailed.
  static Seen missing_or_failed(const vision::MarkerDetection& d,
                                const Result<std::span<const vision::Blob>>& passing,
                                const Result<std::span<const vision::Blob>>& rejected,
                                int required) noexcept {
    if (d.stats.overflow || !passing || !rejected) return Seen::SnrFailed;
    return rejected->empty() && static_cast<int>(passing->size()) < required ? Seen::Absent : Seen::SnrFailed;
  }

  // Detector -> features. Errors and garbage become Seen::SnrFailed (the procedure stops on them in
  // the stages that servo on that marker group).
  ProcedureInput measure(ImageView<const std::uint8_t> img, double t) noexcept {
    ProcedureInput in;
    in.time_s = t;
    auto d = detector_.detect(img);
    if (!d) {
      have_detection_ = false;
      in.spots = Seen::SnrFailed;
      in.leds = Seen::SnrFailed;
      return in;
    }
    detection_ = *d;
    have_detection_ = true;
    // With the tool image predicted, the LED centres come first (they tell where the tool is);
    // else only once the spots passed, since d0 needs both.
    auto leds = d->leds_for_servo();
    geometry::AxisImage<double> ax;
    const bool leds_first = leds && cfg_.predict_tool_occlusion;
    bool have_leds = leds_first && led_centres(img, *leds, ax);
    if (have_leds) predict_tool(*d, ax);
    in.spots = spots(*d, t, in.spot_uv);
    if (in.spots == Seen::Passed) {
      last_spot_ = in.spot_uv;
      have_last_spot_ = true;
    }
    if (!leds) {
      in.leds = missing_or_failed(*d, d->passing_leds(), d->rejected_leds(), cfg_.detector.expected_leds);
      return in;
    }
    if (in.spots == Seen::Passed && !leds_first) have_leds = led_centres(img, *leds, ax);
    if (in.spots != Seen::Passed || !have_leds) {
      in.leds = Seen::Absent;  // d0 needs the spot (and three LED centres)
      return in;
    }
    ax.spot = in.spot_uv;
    order_from(ax, ax.spot);
    in.leds = Seen::SnrFailed;  // a depth that fails its geometric checks is garbage
    auto m = geometry::measure_depth<double>(ax, spacing_, cfg_.depth);
    if (!m) return in;
    in.leds = Seen::Passed;
    in.d0 = m->d0;
    return in;
  }

  // LED centres: the LED stage's ellipses, or the detector's blob centres when the contours are
  // too small to fit (a few rows per field at low resolution). False with fewer than three.
  bool led_centres(ImageView<const std::uint8_t> img, std::span<const vision::Blob> leds,
                   geometry::AxisImage<double>& ax) noexcept {
    const Field f = other(cfg_.detector.laser_field);
    fill_led_response(img, f, leds);
    auto e = stage_.process(led_field_.cview(), f, leds, cfg_.led_stage);
    masked_leds_ = 0;
    if (e) {
      ax.led1 = e->leds[0].center;
      ax.led2 = e->leds[1].center;
      ax.led3 = e->leds[2].center;
      return true;
    }
    if (leds.size() < 3) return false;
    // The blob centres, but an LED whose lit pixels see clipped ones in the blink filter's support
    // (a highlight's edge beside it, whose field difference the filter takes for light) is centred
    // on its observable pixels.
    const int sat = cfg_.detector.combing.saturation > 0 ? cfg_.detector.combing.saturation : 255;
    std::array<Vec2<double>*, 3> p{&ax.led1, &ax.led2, &ax.led3};
    for (std::size_t k = 0; k < 3; ++k) {
      *p[k] = leds[k].centre;
      auto c = vision::masked_led_centre<std::uint8_t>(img, led_field_.cview(), f, leds[k],
                                                       cfg_.led_stage.roi_margin, sat);
      if (c && c->masked > 0) {
        *p[k] = c->centre;
        ++masked_leds_;
      }
    }
    return true;
  }

  // Order p1, p2, p3 along the line: by distance from the spot.
  static void order_from(geometry::AxisImage<double>& ax, const Vec2<double>& spot) noexcept {
    if ((ax.led2 - spot).squaredNorm() < (ax.led1 - spot).squaredNorm()) std::swap(ax.led1, ax.led2);
    if ((ax.led3 - spot).squaredNorm() < (ax.led2 - spot).squaredNorm()) std::swap(ax.led2, ax.led3);
    if ((ax.led2 - spot).squaredNorm() < (ax.led1 - spot).squaredNorm()) std::swap(ax.led1, ax.led2);
  }

  // The tool's own image (predict_tool_occlusion): the 3-D LED line from the LED centres (the
  // metric model's camera and spacing), the tip led_tip_offset beyond P1 on the axis (r from the
  // LED line, away from the camera), the shaft back from it as a capsule of the shaft's radius.
  void predict_tool(const vision::MarkerDetection& d, geometry::AxisImage<double> ax) noexcept {
    if (!cfg_.predict_tool_occlusion || !cfg_.depth.surface_leds) return;
    // P1 is the LED nearest the spots: any laser blob this frame, else the last spot.
    Vec2<double> ref = last_spot_;
    auto pass = d.passing_lasers();
    auto rej = d.rejected_lasers();
    if (pass && rej && pass->size() + rej->size() > 0) {
      Vec2<double> sum = Vec2<double>::Zero();
      for (const auto& b : *pass) sum += b.centre;
      for (const auto& b : *rej) sum += b.centre;
      ref = sum / static_cast<double>(pass->size() + rej->size());
    }
    order_from(ax, ref);
    const auto& model = *cfg_.depth.surface_leds;
    geometry::SurfaceLedTolerances<double> tol;
    tol.max_line_distance = cfg_.depth.max_line_distance;
    auto line = geometry::reconstruct_led_line<double>(ax.led1, ax.led2, ax.led3, spacing_.p1p2(),
                                                       spacing_.p1p3(), model.camera, tol);
    if (!line) return;
    const Vec3<double> w = line->direction;
    Vec3<double> n = -line->led1 - w * w.dot(-line->led1);  // from the LED line towards the camera
    if (!(n.norm() > 0.0)) return;
    n.normalize();
    const Vec3<double> tip = line->led1 + cfg_.led_tip_offset * w - model.radius * n;
    Vec3<double> far = tip - cfg_.tool_image_length * w;
    constexpr double kNear = 1e-3;
    if (!(tip.z() > kNear)) return;
    if (far.z() < kNear) far = tip + (tip.z() - kNear) / (tip.z() - far.z()) * (far - tip);
    const auto project = [&](const Vec3<double>& p) {
      const hw::Intrinsics<double>& k = model.camera;
      const double x = p.x() / p.z(), y = p.y() / p.z(), r2 = x * x + y * y;
      const double f = 1.0 + k.k1 * r2 + k.k2 * r2 * r2;
      return Vec2<double>(k.fx * x * f + k.skew * y * f + k.cx, k.fy * y * f + k.cy);
    };
    const double fmax = std::max(model.camera.fx, model.camera.fy);
    const Vec2<double> tip_uv = project(tip);
    const double tip_r = model.radius * fmax / tip.z();
    // Order along the axis survives the projection: the tip's image lies between P1's and the
    // axis point's (the last P), within the tip's image radius. A reconstruction that puts it
    // elsewhere (LEDs mis-ordered or mis-centred) is not the tool: the last prediction is dropped.
    if (have_last_spot_) {
      const Vec2<double> a = ax.led1, ab = last_spot_ - ax.led1;
      const double L = ab.norm();
      const double s = L > 0.0 ? (tip_uv - a).dot(ab) / (L * L) : 0.0;
      const double slack = L > 0.0 ? tip_r / L : 0.0;
      if (!(s >= -slack && s <= 1.0 + slack)) {
        have_tool_ = false;
        return;
      }
    }
    tool_a_ = tip_uv;
    tool_b_ = project(far);
    tool_ra_ = tip_r;
    tool_rb_ = model.radius * fmax / far.z();
    have_tool_ =
        tool_a_.allFinite() && tool_b_.allFinite() && std::isfinite(tool_ra_) && std::isfinite(tool_rb_);
    tool_rotation_ = 0.0;
    tool_insertion_ = 0.0;
  }

  [[nodiscard]] bool tool_predicted() const noexcept {
    return cfg_.predict_tool_occlusion && have_tool_ && tool_rotation_ <= cfg_.tool_image_max_rotation &&
           tool_insertion_ <= cfg_.tool_image_max_insertion;
  }

  // True when a pixel of the blob lies on the predicted tool image (its margin included).
  [[nodiscard]] bool touches_tool(const vision::Blob& b) const noexcept {
    const Vec2<double> ab = tool_b_ - tool_a_;
    const double L2 = ab.squaredNorm();
    for (const vision::BlobPixel& p : b.pixels) {
      const Vec2<double> q(p.x, p.y);
      const double s = L2 > 0.0 ? std::clamp((q - tool_a_).dot(ab) / L2, 0.0, 1.0) : 0.0;
      const double r = tool_ra_ + s * (tool_rb_ - tool_ra_) + cfg_.tool_image_margin_px;
      if ((q - (tool_a_ + s * ab)).squaredNorm() <= r * r) return true;
    }
    return false;
  }

  // The spots' verdict and P. Without a tool prediction: the detector's rule (laser_centre()).
  // With one, laser blobs touching the tool's image are hidden by it: the others must pass (at
  // least the required number, at most the expected one, none failing), and P comes from them.
  Seen spots(const vision::MarkerDetection& d, double t, Vec2<double>& uv) noexcept {
    const int required =
        cfg_.detector.servo_min_lasers > 0 ? cfg_.detector.servo_min_lasers : cfg_.detector.expected_lasers;
    const int expected = cfg_.detector.expected_lasers;
    auto c = d.laser_centre();
    auto pass = d.passing_lasers();
    auto rej = d.rejected_lasers();
    const bool predicted = tool_predicted();
    const bool merging = cfg_.merge_spot_px > 0.0 || cfg_.merge_overlapping_spots;
    if ((!predicted && !merging) || d.stats.overflow || !pass || !rej) {
      if (!c) return missing_or_failed(d, pass, rej, required);
      uv = axis_point(d, c->uv, t);
      return Seen::Passed;
    }
    // Passing blobs closer than merge_spot_px, or whose discs overlap, are one spot the detector
    // split (weighted centre).
    std::array<Vec2<double>, 8> kept{};
    std::array<double, 8> weight{};
    std::size_t n = 0;
    int touching = 0, merged = 0, pieces = 0;
    for (const vision::Blob& b : *pass) {
      if (predicted && touches_tool(b)) {
        ++touching;
        continue;
      }
      bool joined = false;
      for (std::size_t i = 0; i < n && !joined; ++i) {
        if (!same_spot(kept[i], weight[i], b)) continue;
        const double wb = static_cast<double>(b.pixel_count);
        kept[i] = (weight[i] * kept[i] + wb * b.centre) / (weight[i] + wb);
        weight[i] += wb;
        joined = true;
        ++merged;
      }
      if (joined) continue;
      if (n == kept.size()) return Seen::SnrFailed;
      kept[n] = b.centre;
      weight[n++] = static_cast<double>(b.pixel_count);
    }
    bool failing = false;
    for (const vision::Blob& b : *rej) {
      if (predicted && touches_tool(b)) {
        ++touching;
        continue;
      }
      // A rejected piece of a passing spot (split on a highlight's flank) is not a failing spot.
      bool piece = false;
      for (std::size_t i = 0; i < n && !piece; ++i) piece = same_spot(kept[i], weight[i], b);
      if (piece) ++pieces;
      if (!piece) failing = true;
    }
    // The detector's rule on the spots the tool does not touch (a blob on the tool's image is
    // never used: cut by the tool, its centre is biased).
    const int m = static_cast<int>(n);
    if (m == 2 && m < required && !failing && cfg_.two_spot_pattern && cfg_.axis_from_diagonals) {
      if (const auto a = two_spot_point(std::span<const Vec2<double>>(kept.data(), n))) {
        uv = *a;
        return Seen::Passed;
      }
    }
    if (touching > 0 || merged > 0 || pieces > 0) {
      if (m > expected) return Seen::SnrFailed;
      if (m < required) return failing ? Seen::SnrFailed : Seen::Absent;
      uv = axis_point_of(std::span<const Vec2<double>>(kept.data(), n),
                         std::span<const double>(weight.data(), n));
      return uv.allFinite() ? Seen::Passed : Seen::SnrFailed;
    }
    if (!c) return missing_or_failed(d, pass, rej, required);
    uv = axis_point(d, c->uv, t);
    return Seen::Passed;
  }

  // A three-spot frame moves the remembered pattern to where it is now (its diagonals' parameters
  // stay the last four-spot frame's), so that a later two-spot frame starts from it.
  void follow_pattern(const geometry::ThreeSpotAxisPoint<double>& a) noexcept {
    pattern_.q = a.q;
    pattern_.uv = a.uv;
    pattern_shift_ = Vec2<double>::Zero();
  }

  // P from two spots and the remembered pattern, moved to where the last frames put it.
  std::optional<Vec2<double>> two_spot_point(std::span<const Vec2<double>> p) noexcept {
    if (!have_pattern_ || p.size() != 2) return std::nullopt;
    auto a = geometry::spot_axis_point_two<double>(p, pattern_, pattern_shift_);
    if (!a) return std::nullopt;
    pattern_shift_ = a->uv - pattern_.uv;
    return a->uv;
  }

  // True when blob b is a piece of the spot at c made of w pixels (merge_spot_px,
  // merge_overlapping_spots): a field's blob of n pixels covers about 2 n frame pixels.
  [[nodiscard]] bool same_spot(const Vec2<double>& c, double w, const vision::Blob& b) const noexcept {
    const double dist = (c - b.centre).norm();
    if (dist < cfg_.merge_spot_px) return true;
    if (!cfg_.merge_overlapping_spots) return false;
    constexpr double kTwoOverPi = 0.6366197723675814;
    const double r = std::sqrt(kTwoOverPi * w) + std::sqrt(kTwoOverPi * static_cast<double>(b.pixel_count));
    return dist < r;
  }

  // P, the tool axis on the organ, in the image: see LaparoscopeLoopConfig::axis_from_diagonals.
  // Four spots: the diagonals; three: the complete diagonal at the remembered parameter; else the
  // detector's centre plus the last offset from it to the axis point.
  Vec2<double> axis_point(const vision::MarkerDetection& d, const Vec2<double>& centre, double t) noexcept {
    if (!cfg_.axis_from_diagonals) return centre;
    auto las = d.lasers_for_servo();
    if (las && (las->size() == 4 || las->size() == 3)) {
      std::array<Vec2<double>, 4> p{};
      std::array<double, 4> w{};
      for (std::size_t i = 0; i < las->size(); ++i) {
        p[i] = (*las)[i].centre;
        w[i] = static_cast<double>((*las)[i].pixel_count);
      }
      const auto a = pattern_point(std::span<const Vec2<double>>(p.data(), las->size()),
                                   std::span<const double>(w.data(), las->size()));
      if (a) {
        axis_offset_ = *a - centre;
        axis_offset_time_ = t;
        have_axis_offset_ = true;
        return *a;
      }
    }
    if (have_axis_offset_ && t - axis_offset_time_ <= cfg_.axis_offset_memory_s) return centre + axis_offset_;
    return centre;
  }

  // P from spots known to be the pattern's (none hidden by the tool among them): 3 or 4 spots as
  // above; without a pattern to go on, their centre (Krupa 2003 §IV.A).
  Vec2<double> axis_point_of(std::span<const Vec2<double>> p, std::span<const double> w) noexcept {
    if (cfg_.axis_from_diagonals) {
      const auto a = pattern_point(p, w);
      if (a) return *a;
    }
    Vec2<double> sum = Vec2<double>::Zero();
    for (const auto& q : p) sum += q;
    return sum / static_cast<double>(std::max<std::size_t>(1, p.size()));
  }

  // w: the spots' pixel counts. Four spots, one of them cut (pattern_min_pixel_ratio): the other
  // three and the remembered pattern, which a cut spot never updates.
  std::optional<Vec2<double>> pattern_point(std::span<const Vec2<double>> p,
                                            std::span<const double> w) noexcept {
    if (p.size() == 4 && w.size() == 4) {
      std::size_t small = 0;
      double largest = 0.0;
      for (std::size_t i = 0; i < 4; ++i) {
        largest = std::max(largest, w[i]);
        if (w[i] < w[small]) small = i;
      }
      const bool cut = w[small] < cfg_.pattern_min_pixel_ratio * largest;
      if (cut && have_pattern_) {
        std::array<Vec2<double>, 3> three{};
        for (std::size_t i = 0, k = 0; i < 4; ++i)
          if (i != small) three[k++] = p[i];
        auto a3 = geometry::spot_axis_point_three<double>(std::span<const Vec2<double>>(three), pattern_);
        if (a3) {
          follow_pattern(*a3);
          return a3->uv;
        }
      }
      auto a = geometry::spot_axis_point<double>(p);
      if (!a) return std::nullopt;
      if (!cut || !have_pattern_) {
        pattern_ = *a;
        pattern_shift_ = Vec2<double>::Zero();
        have_pattern_ = true;
      }
      return a->uv;
    }
    if (p.size() == 3 && have_pattern_) {
      auto a = geometry::spot_axis_point_three<double>(p, pattern_);
      if (a) {
        follow_pattern(*a);
        return a->uv;
      }
    }
    return std::nullopt;
  }

  // The detector's high-pass response on the LED field, around each LED blob only.
  void fill_led_response(ImageView<const std::uint8_t> img, Field f,
                         std::span<const vision::Blob> leds) noexcept {
    for (std::size_t i = 0; i < n_cleared_; ++i) clear_rect(cleared_[i]);
    n_cleared_ = 0;
    const int m = cfg_.led_stage.roi_margin + 3;
    for (const vision::Blob& b : leds) {
      const int x0 = std::max(0, b.bbox.x - m), x1 = std::min(img.width(), b.bbox.right() + m);
      const int y0 = std::max(0, b.bbox.y - m), y1 = std::min(img.height(), b.bbox.bottom() + m);
      for (int y = y0; y < y1; ++y) {
        if (((y - first_row(f)) & 1) != 0) continue;
        float* row = led_field_.view().row(y / 2);
        for (int x = x0; x < x1; ++x)
          row[x] = static_cast<float>(std::max(0, vision::blink_response_at<std::uint8_t>(img, x, y)));
      }
      if (n_cleared_ < cleared_.size())
        cleared_[n_cleared_++] = Rect{x0, y0 / 2, x1 - x0, (y1 + 1) / 2 - y0 / 2};
    }
  }
  void clear_rect(const Rect& r) noexcept {
    for (int k = r.y; k < std::min(r.bottom(), led_field_.height()); ++k) {
      float* row = led_field_.view().row(k);
      std::fill(row + r.x, row + std::min(r.right(), led_field_.width()), 0.0f);
    }
  }

  LaparoscopeLoopConfig cfg_;
  Camera* camera_;
  Robot* robot_;
  vision::MarkerDetector<std::uint8_t> detector_;
  RecoveryProcedure procedure_;
  geometry::LedSpacing<double> spacing_;
  CommandGate<4> gate_;
  vision::LedStage stage_{};
  int masked_leds_{0};  // LEDs of the last frame centred on their observable pixels
  Image<float> led_field_;
  std::array<Rect, 8> cleared_{};
  std::size_t n_cleared_{0};
  vision::MarkerDetection detection_{};
  bool have_detection_{false};
  int robot_failures_{0};
  Vec2<double> axis_offset_{Vec2<double>::Zero()};
  double axis_offset_time_{0.0};
  bool have_axis_offset_{false};
  geometry::SpotAxisPoint<double> pattern_{};  // the last four-spot pattern (reset by a scan)
  bool have_pattern_{false};
  Vec2<double> pattern_shift_{Vec2<double>::Zero()};  // where the last frames moved the pattern, px
  Vec2<double> last_spot_{Vec2<double>::Zero()};
  bool have_last_spot_{false};
  // The predicted tool image: a capsule from the tip's image a (radius ra) to b (rb), px, and
  // the motion commanded since it was predicted.
  Vec2<double> tool_a_{Vec2<double>::Zero()}, tool_b_{Vec2<double>::Zero()};
  double tool_ra_{0.0}, tool_rb_{0.0};
  bool have_tool_{false};
  double tool_rotation_{0.0}, tool_insertion_{0.0};
};

}  // namespace trocar::control

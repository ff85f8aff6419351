// The gaze-controlled camera loop of Gras 2016 §II over hw concepts: eye tracker -> intention state
// machine (Gras 2016 Fig. 1) -> panning law (Gras 2016 eq. (1)) -> 3-DoF velocity planner, plus the
// stereo-guided zoom of Gras 2016 §II.C, each twist through a CommandGate to a Cartesian arm.
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <concepts>
#include <optional>
#include <utility>

#include "trocar/control/gaze_panning.hpp"
#include "trocar/control/gaze_zoom.hpp"
#include "trocar/control/velocity_planner.hpp"
#include "trocar/core/command.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/gaze/intention.hpp"
#include "trocar/hw/concepts.hpp"

namespace trocar::gaze {

/// A 3-D point reconstructed at the gaze, in the camera's optical frame (m), and when its images
/// were taken (the loop's clock).
struct GazePoint {
  double timestamp_s{0.0};
  Vec3<double> p_camera{Vec3<double>::Zero()};
};

/// Where the zoom gets its depth: depth_at(gaze, now) returns a new 3-D point at the normalised
/// gaze position when one is ready and std::nullopt otherwise (it may be slow: the paper's stereo
/// reconstruction gives one every 500 ms). It must not block the control cycle; a user's
/// implementation typically runs the stereo match on another thread and hands over its result.
template <class D>
concept GazeDepthSource = requires(D& d, const Vec2<double>& gaze, double t) {
  { d.depth_at(gaze, t) } -> std::same_as<std::optional<GazePoint>>;
};

/// A depth source that never has a depth (the zoom stays still).
struct NoDepth {
  std::optional<GazePoint> depth_at(const Vec2<double>&, double) noexcept { return std::nullopt; }
};

/// Settings of the loop.
struct GazeLoopConfig {
  IntentionConfig intention{};
  control::GazePanningConfig<double> panning{};
  control::VelocityPlannerConfig<double> planner{};
  control::GazeZoomConfig<double> zoom{};
  bool zoom_enabled{true};
  double zoom_acceleration{0.05};       ///< bound on the change of the zoom speed, m/s^2 (> 0)
  double zoom_brake_acceleration{0.2};  ///< the same on OFF, m/s^2 (>= zoom_acceleration)
  /// The camera's optical frame (x right, y down, z forwards) in the arm's tool frame.
  Pose3d T_tool_camera{Pose3d::Identity()};
  /// The fixed point of the panning rotations in the arm's base frame (the trocar of an RCM
  /// setup); without one the camera turns about its own centre.
  std::optional<Vec3<double>> p_base_pivot{};
  int max_samples_per_cycle{64};  ///< tracker samples consumed per cycle at most (> 0)
};

/// What one cycle did.
struct GazeCycle {
  IntentionStep intention{};                       ///< state, transition and checks of this cycle
  int samples{0};                                  ///< tracker samples consumed
  Vec3<double> camera_rate{Vec3<double>::Zero()};  ///< planned angular velocity, optical frame, rad/s
  double zoom_speed{0.0};                          ///< planned optical-axis speed, m/s (forwards > 0)
  control::ZoomOutput<double> zoom{};              ///< the zoom controller's view
  Vec6<double> twist{Vec6<double>::Zero()};        ///< what was sent (after the gate), base frame
  bool stopped{false};                             ///< an explicit stop was sent
  StopReason stop_reason{StopReason::kNone};
  const char* reason{""};    ///< the gate's or the loop's reason (static string)
  bool saturated{false};     ///< the gate changed the command
  bool device_error{false};  ///< the arm refused the command or reported a fault
};

/// The loop. step() runs one control cycle: it drains the tracker (at most max_samples_per_cycle
/// samples) into the state machine, evaluates it at clock.now() with the tracker's connected()
/// status, plans the camera's angular velocity (kTrack on ON with eq. (1) of the mean gaze,
/// kHold on PAUSED, kBrake on OFF), adds the zoom speed while ON, maps both into a tool twist in the
/// base frame (v = w x (p_tool - p_pivot) + v_zoom z_camera) and sends it through the gate. An arm
/// fault, a refused command or a non-finite twist sends an explicit stop and resets the planner.
/// step() is noexcept and allocation-free (given a depth source that does not allocate).
template <hw::EyeTracker Tracker, hw::CartesianArm Arm, hw::Clock Clk, GazeDepthSource Depth = NoDepth>
class GazeLoop {
 public:
  [[nodiscard]] static Result<GazeLoop> create(Tracker& tracker, Arm& arm, const Clk& clock,
                                               const GazeLoopConfig& c, Depth depth = Depth{}) noexcept {
    auto fsm = IntentionRecognizer::create(c.intention);
    if (!fsm) return fsm.error();
    auto pan = control::GazePanning<double>::create(c.panning);
    if (!pan) return pan.error();
    auto planner = control::VelocityPlanner<double>::create(c.planner);
    if (!planner) return planner.error();
    auto zoom = control::GazeZoom<double>::create(c.zoom);
    if (!zoom) return zoom.error();
    if (!std::isfinite(c.zoom_acceleration) || !(c.zoom_acceleration > 0.0) ||
        !std::isfinite(c.zoom_brake_acceleration) || !(c.zoom_brake_acceleration >= c.zoom_acceleration))
      return fail(Errc::kInvalidArgument,
                  "GazeLoop: need 0 < zoom_acceleration <= zoom_brake_acceleration, both finite");
    if (c.max_samples_per_cycle < 1)
      return fail(Errc::kInvalidArgument, "GazeLoop: max_samples_per_cycle must be >= 1");
    if (!c.T_tool_camera.matrix().allFinite() || (c.p_base_pivot && !c.p_base_pivot->allFinite()))
      return fail(Errc::kNotFinite, "GazeLoop: non-finite camera frame or pivot");
    const CommandLimits<6> limits = arm.limits();
    const double w_max = limits.max_velocity.tail<3>().minCoeff();
    const double a_max = limits.max_acceleration.tail<3>().minCoeff();
    if (c.planner.max_velocity > w_max || c.planner.brake_acceleration > a_max)
      return fail(Errc::kInvalidArgument,
                  "GazeLoop: the planner's velocity or braking limit exceeds the arm's angular limits");
    auto gate = CommandGate<6>::create(limits, arm.period_s());
    if (!gate) return gate.error();
    return GazeLoop(tracker, arm, clock, c, std::move(depth), *fsm, *pan, *planner, *zoom, *gate);
  }

  GazeCycle step() noexcept {
    GazeCycle out;
    const double dt = arm_->period_s();
    // 1. Samples into the state machine, then the per-cycle evaluation.
    for (int i = 0; i < c_.max_samples_per_cycle; ++i) {
      const std::optional<hw::GazeSample> s = tracker_->poll();
      if (!s) break;
      (void)fsm_.update(*s);
      ++out.samples;
    }
    const double now = clock_->now();
    out.intention = fsm_.check(now, tracker_->connected());
    const IntentionStep& st = out.intention;

    // 2. The arm's health first.
    const hw::CartesianState arm_state = arm_->state();
    if (arm_state.fault != hw::Fault::kNone)
      return stop(out, StopReason::kDeviceFault, "GazeLoop: arm fault");

    // 3. Panning: desired rate from eq. (1) while ON.
    control::PlannerMode mode = control::PlannerMode::kBrake;
    Vec3<double> desired = Vec3<double>::Zero();
    if (st.state == IntentionState::kOn) {
      mode = control::PlannerMode::kTrack;
      if (st.has_gaze) {
        auto w = pan_.camera_rate(st.gaze);
        if (w) desired = *w;
      }
    } else if (st.state == IntentionState::kPaused) {
      mode = control::PlannerMode::kHold;
    }
    auto planned = planner_.step(desired, mode, dt);
    out.camera_rate = planner_.velocity();
    (void)planned;

    // 4. Zoom while ON, from the depth at the gaze.
    double zoom_target = 0.0;
    if (c_.zoom_enabled && st.state == IntentionState::kOn && st.has_gaze) {
      if (std::optional<GazePoint> p = depth_.depth_at(st.gaze, now))
        (void)zoom_.measure(p->p_camera.z(), p->timestamp_s);
      out.zoom = zoom_.rate(now);
      zoom_target = out.zoom.speed;
    } else {
      out.zoom = zoom_.rate(now);
    }
    const double za =
        (st.state == IntentionState::kOff ? c_.zoom_brake_acceleration : c_.zoom_acceleration) * dt;
    const double dz = std::clamp(zoom_target - zoom_speed_, -za, za);
    zoom_speed_ += dz;
    out.zoom_speed = zoom_speed_;

    // 5. Tool twist in the base frame.
    const Pose3d T_base_camera = arm_state.T_base_tool * c_.T_tool_camera;
    const Mat3<double> R = T_base_camera.linear();
    const Vec3<double> w_base = R * out.camera_rate;
    const Vec3<double> pivot = c_.p_base_pivot ? *c_.p_base_pivot : Vec3<double>(T_base_camera.translation());
    const Vec3<double> r = arm_state.T_base_tool.translation() - pivot;
    Vec6<double> raw;
    raw.head<3>() = w_base.cross(r) + zoom_speed_ * R.col(2);
    raw.tail<3>() = w_base;
    if (!raw.allFinite()) return stop(out, StopReason::kNotFinite, "GazeLoop: non-finite twist");

    const hw::TwistCommand cmd = gate_.check(raw);
    out.twist = cmd.velocity();
    out.saturated = cmd.saturated();
    out.reason = cmd.reason();
    if (cmd.is_stop()) {
      out.stopped = true;
      out.stop_reason = cmd.stop_reason();
      planner_.reset();
      zoom_speed_ = 0.0;
    }
    const Status sent = arm_->send(cmd);
    if (!sent) {
      out.device_error = true;
      planner_.reset();
      zoom_speed_ = 0.0;
      gate_.reset();
      out.reason = sent.error().message;
    } else if (!out.stopped) {
      zoom_.advance(zoom_speed_, dt, now + dt);
    }
    return out;
  }

  [[nodiscard]] const IntentionRecognizer& intention() const noexcept { return fsm_; }
  [[nodiscard]] const control::VelocityPlanner<double>& planner() const noexcept { return planner_; }
  [[nodiscard]] const control::GazeZoom<double>& zoom() const noexcept { return zoom_; }
  [[nodiscard]] const CommandGate<6>& gate() const noexcept { return gate_; }
  [[nodiscard]] const GazeLoopConfig& config() const noexcept { return c_; }
  [[nodiscard]] Depth& depth_source() noexcept { return depth_; }

 private:
  GazeLoop(Tracker& t, Arm& a, const Clk& k, const GazeLoopConfig& c, Depth d, const IntentionRecognizer& f,
           const control::GazePanning<double>& p, const control::VelocityPlanner<double>& v,
           const control::GazeZoom<double>& z, const CommandGate<6>& g)
      : tracker_(&t),
        arm_(&a),
        clock_(&k),
        c_(c),
        depth_(std::move(d)),
        fsm_(f),
        pan_(p),
        planner_(v),
        zoom_(z),
        gate_(g) {}

  GazeCycle& stop(GazeCycle& out, StopReason why, const char* text) noexcept {
    const hw::TwistCommand cmd = gate_.stop(why, text);
    planner_.reset();
    zoom_speed_ = 0.0;
    out.camera_rate.setZero();
    out.zoom_speed = 0.0;
    out.twist.setZero();
    out.stopped = true;
    out.stop_reason = cmd.stop_reason();
    out.reason = cmd.reason();
    const Status sent = arm_->send(cmd);
    out.device_error = why == StopReason::kDeviceFault || !sent;
    return out;
  }

  Tracker* tracker_;
  Arm* arm_;
  const Clk* clock_;
  GazeLoopConfig c_;
  Depth depth_;
  IntentionRecognizer fsm_;
  control::GazePanning<double> pan_;
  control::VelocityPlanner<double> planner_;
  control::GazeZoom<double> zoom_;
  CommandGate<6> gate_;
  double zoom_speed_{0.0};
};

}  // namespace trocar::gaze

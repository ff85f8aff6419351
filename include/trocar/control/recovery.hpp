// The instrument recovery and 3-D positioning procedure of Krupa 2003 §V.B as a state machine:
// open-loop scan, identification of J_omega (Krupa 2003 eq. (9)), centring (eq. (7)), descent, depth
// servo (eq. (8)) with the M_I structure of eq. (10), then the surgeon's set-points (u*, v*, d0*).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <optional>
#include <string_view>

#include "trocar/control/breathing_predictor.hpp"
#include "trocar/control/identification.hpp"
#include "trocar/control/multistage_law.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/concepts.hpp"

namespace trocar::control {

/// The stages of the procedure (Krupa 2003 §V.B, steps 1-6), plus the safety hold and failure.
enum class Stage : std::uint8_t {
  Scan,        ///< step 1: open-loop spiral of the tool axis until the spots appear
  Identify,    ///< step 2: small rotations, J_omega by least squares (eq. (9))
  Centre,      ///< step 3: spot centring by eq. (7), v_z = 0
  Descend,     ///< step 4: v_z constant, centring still running, until the LEDs appear
  DepthServo,  ///< step 5: d0 by eq. (8), centring still running
  Position,    ///< step 6: the surgeon's set-points (u*, v*, d0*), both loops running
  Hold,        ///< a servoed marker failed its S/N check: stopped until it passes again
  Failed,      ///< a timeout or a persistent failure: stopped (latched until restart())
};

[[nodiscard]] constexpr std::string_view to_string(Stage s) noexcept {
  switch (s) {
    case Stage::Scan:
      return "scan";
    case Stage::Identify:
      return "identify";
    case Stage::Centre:
      return "centre";
    case Stage::Descend:
      return "descend";
    case Stage::DepthServo:
      return "depth servo";
    case Stage::Position:
      return "position";
    case Stage::Hold:
      return "hold";
    case Stage::Failed:
      return "failed";
  }
  return "?";
}

/// What the detector said about one marker group this frame.
enum class Seen : std::uint8_t {
  Absent,     ///< no blob of the group
  Passed,     ///< detected, the S/N check passed (and, for the LEDs, d0 was measured)
  SnrFailed,  ///< blobs present but the S/N check (or a sanity check of the feature) failed
};

/// One frame's features for the procedure (image in px, depth in m, time in s).
struct ProcedureInput {
  double time_s{0.0};
  Seen spots{Seen::Absent};
  Vec2<double> spot_uv{0.0, 0.0};  ///< laser centre, when spots == Passed
  Seen leds{Seen::Absent};
  double d0{0.0};  ///< cross-ratio depth |P P1| (eq. (2)), when leds == Passed
};

/// Settings of the procedure. Gains are the loop bandwidths (rad/s); speeds are open-loop.
struct ProcedureConfig {
  int image_width{768};         ///< px; spot coordinates outside a margin are garbage
  int image_height{572};        ///< px
  double gain{1.0};             ///< K = gain I of eq. (7), rad/s (centring bandwidth)
  double depth_gain{1.0};       ///< k of eq. (8), 1/s (depth bandwidth)
  double scan_speed{0.4};       ///< tool-axis angular speed along the spiral, rad/s
  double scan_accept{0.6};      ///< the scan ends once the spot is inside this central fraction of the image
  double scan_pitch{0.3};       ///< angle between two turns of the spiral, rad
  int confirm_frames{2};        ///< consecutive passing frames that end the scan / descent
  double ident_rate{0.25};      ///< rate of each identification move, rad/s
  double ident_move_s{0.12};    ///< duration of each move, s
  double ident_settle_s{0.06};  ///< rest after each move (and before the first), s
  double max_condition{25.0};   ///< largest accepted condition number of Jhat
  double max_ident_residual_px{3.0};  ///< largest accepted RMS residual of the fit, px
  int ident_attempts{3};              ///< identifications before Failed
  double descend_error_px{25.0};      ///< centring error below which the descent starts, px
  bool descend_at_once{true};         ///< the descent starts with the centring (else at descend_error_px)
  /// Plan the set-points as paths: the image set point moves from the spot to (u*, v*) along the
  /// straight line, the depth set point from the first d0 to d0*, each at a constant rate with that
  /// rate as a feedforward (MultistageLaw::tracking); K and k are unchanged. false: steps (the paper).
  bool plan_paths{true};
  double path_rate{0.3};           ///< tool-axis rotation rate along the image path, rad/s (< max_omega)
  double path_accel{1000.0};       ///< its acceleration and braking, rad/s^2 (1000: a step of the rate)
  double depth_path_speed{0.018};  ///< rate of the depth set point, m/s (< max_vz)
  double depth_path_accel{0.1};    ///< its planned acceleration and braking, m/s^2 (< the robot's)
  double descent_speed{0.02};      ///< v_z of the descent, m/s
  double converged_px{3.0};        ///< image error that ends step 5 (and a set-point in step 6), px
  double converged_d0{0.001};      ///< depth error that ends step 5 (and a set-point in step 6), m
  double max_d0{0.2};              ///< larger (or non-positive) depths are garbage, m
  double max_omega{0.5};           ///< the laws' bound on |omega|, scaled uniformly (0: none), rad/s
  double max_vz{0.02};             ///< the laws' bound on |v_z| (0: none), m/s
  double lost_spot_s{0.3};         ///< spots absent this long in a servo stage: back to Scan
  double lost_led_s{1.0};          ///< LEDs absent this long in the depth servo: back to Descend
  double hold_timeout_s{1.0};      ///< S/N failing this long: Failed (the LEDs alone: withdraw)
  double withdraw_s{1.0};          ///< LEDs failing in steps 5-6 past hold_timeout_s: pull out this long
  int max_withdrawals{3};          ///< withdrawals before Failed (counted until step 6 is reached)
  /// Spots failing past hold_timeout_s (partly out of view, a surplus blob): scan again (open loop,
  /// no feature used) this many times before Failed (counted until step 6 is reached).
  int max_rescans{3};
  /// Breathing rejection of the depth feedback: eq. (8) servoes on d0_hat, predicted each cycle by
  /// the commanded insertion and pulled towards the measured d0 with this time constant, s (the
  /// organ's motion reaches the tool low-passed, the tool's own motion without lag); 0: the raw d0
  /// (default; 2 s halves the servo's depth overshoot with breathing, see docs/servo.md).
  double breathing_tau_s{0.0};
  /// The same for the spot in eq. (7) in steps 5-6, predicted by Jhat times the commanded rotation,
  /// s (0: the raw spot; off by default: Jhat, identified before the insertion, overstates J_omega
  /// near the organ, and the prediction then slows the image loop).
  double image_breathing_tau_s{0.0};
  /// Breathing feed-forward (breathing_predictor.hpp): the organ's motion seen in the image,
  /// s - Jhat q (q the integral of the commanded rotation), and along the axis, d0 + the commanded
  /// insertion, are learned and predicted; their predicted rates enter eq. (7) and (8) as feedforward
  /// (K and k unchanged), each only while its predictor reports a good prediction.
  bool breathing_feedforward{false};
  BreathingPredictorConfig breathing{};
  /// After the identification, rest this long at most (s) until the image predictor is on, so that the
  /// breathing is known before the approach (0: no rest; the predictors learn while servoing).
  double breathing_learn_s{0.0};
  double max_cycle_s{0.2};  ///< a larger gap between two inputs: stop for that cycle
  std::array<double, 6> timeout_s{30.0, 4.0, 10.0, 10.0, 10.0, 30.0};  ///< Scan..Position, s
  Vec2<double> spot_target{383.5, 285.5};  ///< (u*, v*) of steps 3-5, px (the image centre)
  double d0_target{0.02};                  ///< d0* of step 5, m
};

/// The identified Jacobian and its quality (Krupa 2003 eq. (9), several moves by least squares).
struct IdentifiedJacobian {
  Mat2<double> J{Mat2<double>::Zero()};  ///< px/rad
  double condition{0.0};                 ///< 2-norm condition number
  double residual_px{0.0};               ///< RMS residual of the moves' fit, px
  int moves{0};
};

/// One cycle's command: the raw velocity (to be checked by the command gate) or an explicit stop.
struct ProcedureOutput {
  hw::RcmVelocity velocity{};  ///< zero when stop
  bool stop{false};
  Stage stage{Stage::Scan};
  std::string_view reason{};  ///< why the stop (static text)
};

/// Condition number of a 2x2 matrix (closed form); +inf when singular or not finite.
[[nodiscard]] inline double condition_2x2(const Mat2<double>& A) noexcept {
  if (!A.allFinite()) return std::numeric_limits<double>::infinity();
  return condition_number_2x2<double>(A);
}

/// The procedure (use RecoveryProcedure). step() is noexcept, allocation-free and constant-time; it never
/// outputs a non-finite velocity (a non-finite intermediate gives a stop).
template <class Tag = void>
class BasicRecoveryProcedure {
 public:
  static constexpr int kMoves = 8;

  /// Checked construction: positive gains, speeds, durations and timeouts.
  [[nodiscard]] static Result<BasicRecoveryProcedure> create(const ProcedureConfig& c) noexcept {
    const auto pos = [](double x) { return std::isfinite(x) && x > 0.0; };
    if (!pos(c.gain) || !pos(c.depth_gain) || !pos(c.scan_speed) || !pos(c.scan_pitch) ||
        !pos(c.ident_rate) || !pos(c.ident_move_s) || !pos(c.ident_settle_s) || !pos(c.descent_speed) ||
        !pos(c.max_condition) || !pos(c.converged_px) || !pos(c.converged_d0) || !pos(c.max_d0) ||
        !pos(c.lost_spot_s) || !pos(c.lost_led_s) || !pos(c.hold_timeout_s) || !pos(c.max_cycle_s) ||
        !pos(c.withdraw_s) || !pos(c.descend_error_px) || !pos(c.max_ident_residual_px) ||
        !pos(c.path_rate) || !pos(c.depth_path_speed) || !pos(c.path_accel) || !pos(c.depth_path_accel) ||
        !std::isfinite(c.breathing_tau_s) || c.breathing_tau_s < 0.0 ||
        !std::isfinite(c.image_breathing_tau_s) || c.image_breathing_tau_s < 0.0)
      return fail(Errc::kInvalidArgument,
                  "RecoveryProcedure: gains, speeds, durations must be positive and finite");
    for (double t : c.timeout_s)
      if (!pos(t)) return fail(Errc::kInvalidArgument, "RecoveryProcedure: timeouts must be positive");
    if (c.confirm_frames < 1 || c.ident_attempts < 1 || c.max_withdrawals < 0 || c.max_rescans < 0 ||
        c.image_width < 2 || c.image_height < 2)
      return fail(Errc::kInvalidArgument, "RecoveryProcedure: confirm_frames, attempts >= 1; image >= 2 px");
    if (!c.spot_target.allFinite() || !pos(c.d0_target) || c.d0_target > c.max_d0)
      return fail(Errc::kInvalidArgument, "RecoveryProcedure: bad set-point");
    MultistageGains<double> g;
    g.K = c.gain * Mat2<double>::Identity();
    g.k = c.depth_gain;
    g.descent_speed = c.descent_speed;
    g.max_omega = c.max_omega;
    g.max_vz = c.max_vz;
    g.max_condition = c.max_condition;
    auto law = MultistageLaw<double>::create(g, Mat2<double>::Identity());
    if (!law) return law.error();
    if (!std::isfinite(c.breathing_learn_s) || c.breathing_learn_s < 0.0)
      return fail(Errc::kInvalidArgument, "RecoveryProcedure: breathing_learn_s must be >= 0");
    auto bi = ImagePredictor::create(c.breathing);
    if (!bi) return bi.error();
    auto bd = DepthPredictor::create(c.breathing);
    if (!bd) return bd.error();
    BasicRecoveryProcedure p;
    p.cfg_ = c;
    p.law_.emplace(*law);
    p.bp_img_.emplace(*bi);
    p.bp_depth_.emplace(*bd);
    return p;
  }

  /// The surgeon's set-points of step 6 (or new ones for steps 3-5). kInvalidArgument for a
  /// non-finite or out-of-image spot target or a depth outside (0, max_d0].
  Status set_target(const Vec2<double>& uv, double d0) noexcept {
    if (!uv.allFinite() || !in_image(uv, 0.0) || !(d0 > 0.0) || !(d0 <= cfg_.max_d0))
      return fail(Errc::kInvalidArgument, "RecoveryProcedure: set-point outside the image or depth range");
    cfg_.spot_target = uv;
    cfg_.d0_target = d0;
    path_started_ = false;
    d0_ref_started_ = false;
    if (stage_ == Stage::DepthServo || stage_ == Stage::Position) enter(Stage::Position, last_time_);
    return ok();
  }

  /// Use this Jacobian instead of identifying one (skips step 2). kSingular when its condition number
  /// exceeds max_condition (a singular Jhat never reaches the law), kNotFinite for NaN.
  Status set_jacobian(const Mat2<double>& J) noexcept {
    if (!J.allFinite()) return fail(Errc::kNotFinite, "RecoveryProcedure: non-finite Jacobian");
    TROCAR_TRY(law_->set_jacobian(J));
    est_.J = J;
    est_.condition = law_->condition();
    est_.residual_px = 0.0;
    est_.moves = 0;
    have_J_ = true;
    img_rebase_ = true;  // b = s - Jhat q changes with Jhat: continue it from the model
    return ok();
  }

  /// Start again from the scan (keeps an identified Jacobian unless forget_jacobian).
  void restart(bool forget_jacobian = false) noexcept {
    if (forget_jacobian) have_J_ = false;
    started_ = false;
    stage_ = Stage::Scan;
    withdrawals_ = 0;
    rescans_ = 0;
    withdraw_until_ = -std::numeric_limits<double>::infinity();
  }

  /// One control cycle: the frame's features in, the command out.
  [[nodiscard]] ProcedureOutput step(const ProcedureInput& in) noexcept {
    if (!std::isfinite(in.time_s)) return stop_now("procedure: non-finite time");
    if (!started_) {
      started_ = true;
      last_time_ = in.time_s;
      enter(Stage::Scan, in.time_s);  // the spots must be found first in any case
    }
    double dt = in.time_s - last_time_;
    last_time_ = in.time_s;
    if (!(dt >= 0.0) || dt > cfg_.max_cycle_s) return stop_now("procedure: gap between cycles too long");
    dt_ = dt;
    // The tool's own motion as commanded over the last interval (for the breathing signals).
    q_cmd_ += last_w_ * dt;
    z_cmd_ += last_vz_ * dt;
    ProcedureInput x = sanitise(in);
    if (stage_ == Stage::Failed) return stop_now(fail_reason_);
    const double t_stage = in.time_s - stage_start_;
    if (stage_ != Stage::Hold && stage_ != Stage::Failed && !learning_ &&
        t_stage > cfg_.timeout_s[static_cast<std::size_t>(stage_)]) {
      fail_reason_ = "procedure: stage timeout";
      enter(Stage::Failed, in.time_s);
      return stop_now(fail_reason_);
    }
    // The S/N check of a servoed marker: stop in this very cycle.
    const bool spots_servoed = stage_ != Stage::Scan;
    const bool leds_servoed =
        stage_ == Stage::DepthServo || stage_ == Stage::Position ||
        (stage_ == Stage::Hold && (resume_ == Stage::DepthServo || resume_ == Stage::Position));
    const bool snr_fail =
        (spots_servoed && x.spots == Seen::SnrFailed) || (leds_servoed && x.leds == Seen::SnrFailed);
    if (snr_fail) {
      if (stage_ != Stage::Hold) {
        resume_ = stage_;
        resume_start_ = stage_start_;
        enter(Stage::Hold, in.time_s);
      } else if (t_stage > cfg_.hold_timeout_s) {
        const bool leds_only = x.spots == Seen::Passed;
        if (leds_only && leds_servoed && withdrawals_ < cfg_.max_withdrawals) {
          // An LED stays unreadable where the tool stopped (behind a highlight, merged with a
          // reflection): pull the tool out, away from the organ and on the spots only, then
          // descend again. This cycle still stops.
          ++withdrawals_;
          enter(Stage::Descend, in.time_s);
          withdraw_until_ = in.time_s + cfg_.withdraw_s;
        } else if (x.spots == Seen::SnrFailed && rescans_ < cfg_.max_rescans) {
          ++rescans_;
          enter(Stage::Scan, in.time_s);
        } else {
          fail_reason_ = "procedure: S/N check failing persistently";
          enter(Stage::Failed, in.time_s);
        }
      }
      return stop_now("procedure: S/N check failed");
    }
    if (stage_ == Stage::Hold) {
      // Clean again: resume where we were, with that stage's clock.
      stage_ = resume_;
      stage_start_ = resume_start_;
      // A path still on its way is planned again from where the spot drifted while stopped. One that
      // had arrived keeps its set point, the target, which the stop did not move: planned again from
      // the measured spot or d0, which the breathing displaces, it would move the tool by that
      // displacement at the path's rate, far above the loop's bandwidth, and these kicks, repeated at
      // the breathing phase at which the holds occur, bias the mean in step 6 (0.65 mm in d0).
      if (!(s_ref_ == cfg_.spot_target && path_speed_ == 0.0)) path_started_ = false;
      if (!(d0_ref_ == cfg_.d0_target && d0_ref_dot_ == 0.0)) d0_ref_started_ = false;
      d0_hat_started_ = false;  // the gate braked the tool: the commanded insertion is not what it did
      s_hat_started_ = false;
      img_rebase_ = depth_rebase_ = true;                                // likewise for the breathing signals
      if (stage_ == Stage::Identify) enter(Stage::Identify, in.time_s);  // its moves were cut: start again
    }
    // Lost spots in a servo stage: zero rotation for a moment, then back to the scan.
    if (stage_ != Stage::Scan) {
      if (x.spots == Seen::Passed) {
        spot_seen_time_ = in.time_s;
      } else {
        if (in.time_s - spot_seen_time_ > cfg_.lost_spot_s)
          enter(Stage::Scan, in.time_s);
        else if (stage_ == Stage::Identify)
          enter(Stage::Identify, in.time_s);  // a missing sample spoils the moves: start them again
        if (stage_ != Stage::Scan) {
          s_hat_started_ = false;
          return hold_still();
        }
      }
    }
    // On the way (steps 3-4) the spot is servoed as measured: the prediction's error from Jhat
    // (several px over a long path) would bend the straight line. At the set points (steps 5-6) the
    // path is short and the breathing is what remains.
    if (stage_ == Stage::DepthServo || stage_ == Stage::Position)
      x.spot_uv = estimate_spot(x.spot_uv);
    else
      s_hat_started_ = false;
    observe_breathing(x);
    switch (stage_) {
      case Stage::Scan:
        return scan(x, dt);
      case Stage::Identify:
        return identify(x, dt);
      case Stage::Centre:
        return centre(x);
      case Stage::Descend:
        return descend(x);
      case Stage::DepthServo:
      case Stage::Position:
        return depth_servo(x);
      default:
        return stop_now("procedure: unreachable stage");
    }
  }

  [[nodiscard]] Stage stage() const noexcept { return stage_; }
  [[nodiscard]] bool has_jacobian() const noexcept { return have_J_; }
  [[nodiscard]] const IdentifiedJacobian& jacobian() const noexcept { return est_; }
  [[nodiscard]] const ProcedureConfig& config() const noexcept { return cfg_; }
  /// Time at which the current stage was entered (s, input clock).
  [[nodiscard]] double stage_start() const noexcept { return stage_start_; }
  [[nodiscard]] std::string_view failure() const noexcept { return fail_reason_; }
  /// True in DepthServo/Position with both errors within converged_px / converged_d0 this cycle.
  [[nodiscard]] bool converged() const noexcept { return converged_; }
  /// The depth the depth servo feeds back (breathing_tau_s), m; the raw d0 when the filter is off.
  /// Valid in DepthServo/Position once d0 was measured.
  [[nodiscard]] double d0_estimate() const noexcept { return d0_hat_; }
  /// The breathing predictors' state: in the image (s - Jhat q) and along the axis (d0 + insertion).
  [[nodiscard]] BreathingQuality image_breathing() const noexcept { return bp_img_->quality(); }
  [[nodiscard]] BreathingQuality depth_breathing() const noexcept { return bp_depth_->quality(); }
  /// This cycle's feed-forward rates: of the spot (px/s) and of d0 (m/s); zero when off.
  [[nodiscard]] Vec2<double> image_feedforward() const noexcept { return ff_s_; }
  [[nodiscard]] double depth_feedforward() const noexcept { return ff_d_; }

 private:
  BasicRecoveryProcedure() = default;

  [[nodiscard]] bool in_image(const Vec2<double>& uv, double margin) const noexcept {
    return uv.x() >= -margin && uv.y() >= -margin && uv.x() <= cfg_.image_width - 1 + margin &&
           uv.y() <= cfg_.image_height - 1 + margin;
  }

  // Garbage is treated as a failed check: NaN, a spot outside the image, a depth out of range.
  [[nodiscard]] ProcedureInput sanitise(const ProcedureInput& in) const noexcept {
    ProcedureInput x = in;
    if (x.spots == Seen::Passed && (!x.spot_uv.allFinite() || !in_image(x.spot_uv, 2.0)))
      x.spots = Seen::SnrFailed;
    if (x.leds == Seen::Passed && !(std::isfinite(x.d0) && x.d0 > 0.0 && x.d0 <= cfg_.max_d0))
      x.leds = Seen::SnrFailed;
    return x;
  }

  void enter(Stage s, double t) noexcept {
    if (s == Stage::Scan || s == Stage::Identify) img_rebase_ = true;
    learning_ = false;
    stage_ = s;
    stage_start_ = t;
    confirm_ = 0;
    converged_ = false;
    if (s == Stage::Scan) spiral_angle_ = 0.0;
    if (s == Stage::Identify) {
      snaps_ = 0;
      phase_ = -1;
      dq_.setZero();
    }
    if (s == Stage::Descend || s == Stage::DepthServo || s == Stage::Position) led_seen_time_ = t;
    if (s == Stage::Centre || s == Stage::Scan || s == Stage::Identify) path_started_ = false;
    if (s != Stage::DepthServo && s != Stage::Position) {
      if (s != Stage::Hold) d0_ref_started_ = false;  // the resume decides (step())
      d0_hat_started_ = false;
    }
  }

  ProcedureOutput stop_now(std::string_view why) noexcept {
    last_vz_ = 0.0;
    last_w_.setZero();
    ProcedureOutput o;
    o.stop = true;
    o.stage = stage_;
    o.reason = why;
    converged_ = false;
    return o;
  }
  [[nodiscard]] ProcedureOutput move(double wx, double wy, double vz) noexcept {
    ProcedureOutput o;
    o.stage = stage_;
    last_vz_ = std::isfinite(vz) ? vz : 0.0;
    last_w_ = Vec2<double>(wx, wy);
    if (!std::isfinite(wx) || !std::isfinite(wy) || !std::isfinite(vz)) {
      last_vz_ = 0.0;
      last_w_.setZero();
      o.stop = true;
      o.reason = "procedure: non-finite command";
      return o;
    }
    o.velocity = hw::RcmVelocity{wx, wy, vz, 0.0};
    return o;
  }
  [[nodiscard]] ProcedureOutput hold_still() noexcept { return move(0.0, 0.0, 0.0); }

  // Step 1: Archimedean spiral of the axis, r = pitch theta / (2 pi), at constant speed along it.
  // The axis offset in R_L moves as (omega_y, -omega_x) (eq. (12)).
  ProcedureOutput scan(const ProcedureInput& x, double dt) noexcept {
    // Identification needs room around the spot: keep scanning until it is well inside the view.
    const Vec2<double> half(0.5 * cfg_.scan_accept * cfg_.image_width,
                            0.5 * cfg_.scan_accept * cfg_.image_height);
    const Vec2<double> mid(0.5 * (cfg_.image_width - 1), 0.5 * (cfg_.image_height - 1));
    const bool central = (x.spot_uv - mid).cwiseAbs().cwiseQuotient(half).maxCoeff() <= 1.0;
    if (x.spots == Seen::Passed && central) {
      if (++confirm_ >= cfg_.confirm_frames) {
        enter(have_J_ ? Stage::Centre : Stage::Identify, x.time_s);
        spot_seen_time_ = x.time_s;
        return hold_still();
      }
    } else {
      confirm_ = 0;
    }
    const double b = cfg_.scan_pitch / (2.0 * std::numbers::pi);
    const double r = b * spiral_angle_;
    const double theta_dot = cfg_.scan_speed / std::sqrt(r * r + b * b);
    const double c = std::cos(spiral_angle_), s = std::sin(spiral_angle_);
    const double ox = b * theta_dot * c - r * theta_dot * s, oy = b * theta_dot * s + r * theta_dot * c;
    spiral_angle_ += theta_dot * dt;
    return move(-oy, ox, 0.0);
  }

  // Step 2: kMoves moves (+x +y -y -x -x -y +y +x), each followed by a rest; the spot is sampled at
  // the end of every rest. Fit ds_i = J dq_i + b + c t_i (breathing drift and its trend) by least
  // squares.
  ProcedureOutput identify(const ProcedureInput& x, double dt) noexcept {
    if (learning_) {
      // Rest after the moves until the breathing is predicted well (or breathing_learn_s is over).
      if (bp_img_->quality().on || x.time_s >= learn_until_) enter(Stage::Centre, x.time_s);
      return hold_still();
    }
    static constexpr std::array<std::array<int, 2>, kMoves> pattern{
        {{1, 0}, {0, 1}, {0, -1}, {-1, 0}, {-1, 0}, {0, -1}, {0, 1}, {1, 0}}};
    const double t = x.time_s - stage_start_;
    const double period = cfg_.ident_move_s + cfg_.ident_settle_s;
    // Phase -1: the initial rest; phase k: move k then its rest.
    const int phase = t < cfg_.ident_settle_s ? -1 : static_cast<int>((t - cfg_.ident_settle_s) / period);
    if (phase != phase_) {
      // A new phase starts: the spot now reflects the end of the last rest.
      if (snaps_ <= kMoves) {
        snap_[static_cast<std::size_t>(snaps_)] = x.spot_uv;
        snap_t_[static_cast<std::size_t>(snaps_)] = t;
        ++snaps_;
      }
      phase_ = phase;
    }
    if (phase_ >= kMoves) return finish_identification(x.time_s);
    if (phase_ < 0) return hold_still();
    const double in_phase = t - cfg_.ident_settle_s - phase_ * period;
    if (in_phase >= cfg_.ident_move_s) return hold_still();
    const auto& p = pattern[static_cast<std::size_t>(phase_)];
    const double wx = cfg_.ident_rate * p[0], wy = cfg_.ident_rate * p[1];
    dq_.col(phase_) += Vec2<double>(wx, wy) * dt_next(dt);
    return move(wx, wy, 0.0);
  }
  // The command sent now acts until the next cycle: count it with this cycle's period.
  [[nodiscard]] static double dt_next(double dt) noexcept { return dt > 0.0 ? dt : 0.0; }

  ProcedureOutput finish_identification(double now) noexcept {
    JacobianDriftLeastSquares<double> fit;
    const double t_mid = 0.5 * (snap_t_[0] + snap_t_[kMoves]);
    for (std::size_t i = 0; i < static_cast<std::size_t>(kMoves); ++i)
      (void)fit.add(dq_.col(static_cast<Eigen::Index>(i)), snap_[i + 1] - snap_[i],
                    0.5 * (snap_t_[i] + snap_t_[i + 1]) - t_mid);
    ++attempts_;
    const auto e = fit.solve();
    const Status s = e ? set_jacobian(e->J) : Status(e.error());
    if (s && e->residual_rms <= cfg_.max_ident_residual_px) {
      est_.residual_px = e->residual_rms;
      est_.moves = kMoves;
      attempts_ = 0;
      enter(Stage::Centre, now);
      if (cfg_.breathing_feedforward && cfg_.breathing_learn_s > 0.0 && !bp_img_->quality().on) {
        stage_ = Stage::Identify;  // the stage clock was restarted by enter(): the rest is bounded
        learning_ = true;          // by breathing_learn_s, not by the identification's timeout
        learn_until_ = now + cfg_.breathing_learn_s;
      }
      return hold_still();
    }
    if (s) have_J_ = false;
    if (attempts_ >= cfg_.ident_attempts) {
      fail_reason_ = "procedure: identification failed (singular or noisy)";
      enter(Stage::Failed, now);
      return stop_now(fail_reason_);
    }
    enter(Stage::Identify, now);
    return hold_still();
  }

  [[nodiscard]] ProcedureOutput from_law(const Result<Vec3<double>>& w) noexcept {
    if (!w) {
      last_vz_ = 0.0;
      last_w_.setZero();
      ProcedureOutput o;
      o.stop = true;
      o.stage = stage_;
      o.reason = "procedure: the servo law refused its input";
      return o;
    }
    return move(w->x(), w->y(), w->z());
  }

  // One cycle of the planned approach of a set point x (rate v) to x_target. First x moves on by
  // the rate of the last interval (dt, the time since the last cycle, unless `start`); then the rate
  // for the next interval moves towards the fastest one that can still stop at the target by braking
  // at `a` (about sqrt(2 a |e|), capped at v_max), changing by at most a dt, and never passes the
  // target within one cycle. The set point arrives at rest and does not overshoot.
  static void approach(double& x, double& v, double x_target, double v_max, double a, double dt,
                       bool start) noexcept {
    if (!start) {
      const double before = x_target - x;
      x += v * dt;
      if ((x_target - x) * before <= 0.0) {
        x = x_target;
        v = 0.0;
        return;
      }
    }
    const double e = x_target - x;
    if (std::abs(e) <= 1e-12) {
      x = x_target;
      v = 0.0;
      return;
    }
    const double dir = e > 0.0 ? 1.0 : -1.0;
    // Braking room for a sampled profile: the rate v may be held for one more interval and still
    // stop within |e| (v dt + v^2 / (2 a) <= |e|).
    const double v_stop = a * (std::sqrt(dt * dt + 2.0 * std::abs(e) / a) - dt);
    const double v_want = dir * std::min(v_max, v_stop);
    v += std::clamp(v_want - v, -a * dt, a * dt);
    if (dt > 0.0 && v * dir * dt > std::abs(e)) v = e / dt;
  }

  // The image set point of this cycle: (u*, v*), or the point of the straight path towards it
  // (plan_paths), which starts at rest, runs at path_rate sigma_min(Jhat) px/s and accelerates and
  // brakes at path_accel sigma_min(Jhat) px/s^2.
  void advance_image_path(const ProcedureInput& x) noexcept {
    if (!cfg_.plan_paths) {
      s_ref_ = cfg_.spot_target;
      s_ref_dot_.setZero();
      return;
    }
    const bool start = !path_started_;
    if (start) {
      s_ref_ = x.spot_uv;
      path_speed_ = 0.0;
      path_started_ = true;
    }
    const Mat2<double>& J = law_->jacobian();
    // sigma_min(J): the image speed the path may ask for at path_rate in every direction.
    const double f2 = J.squaredNorm(), det = std::abs(J.determinant());
    const double smax = std::sqrt(0.5 * (f2 + std::sqrt(std::max(0.0, f2 * f2 - 4.0 * det * det))));
    const double smin = smax > 0.0 ? det / smax : 0.0;
    const Vec2<double> delta = cfg_.spot_target - s_ref_;
    const double dist = delta.norm();
    if (!(dist > 0.0) || !(smin > 0.0)) {
      s_ref_ = cfg_.spot_target;
      s_ref_dot_.setZero();
      path_speed_ = 0.0;
      return;
    }
    double along = 0.0;
    approach(along, path_speed_, dist, cfg_.path_rate * smin, cfg_.path_accel * smin, dt_, start);
    const Vec2<double> dir = delta / dist;
    s_ref_ = along >= dist ? cfg_.spot_target : Vec2<double>(s_ref_ + along * dir);
    s_ref_dot_ = path_speed_ * dir;
  }

  // The depth set point of this cycle: d0*, or the point of the planned ramp from the first d0
  // towards it, which starts at the rate the descent gave d0 (-v_z), runs at depth_path_speed and
  // brakes at depth_path_accel.
  void advance_depth_path(double d0) noexcept {
    if (!cfg_.plan_paths) {
      d0_ref_ = cfg_.d0_target;
      d0_ref_dot_ = 0.0;
      return;
    }
    const bool start = !d0_ref_started_;
    if (start) {
      d0_ref_ = d0;
      d0_ref_dot_ = std::clamp(-last_vz_, -cfg_.depth_path_speed, cfg_.depth_path_speed);
      d0_ref_started_ = true;
    }
    approach(d0_ref_, d0_ref_dot_, cfg_.d0_target, cfg_.depth_path_speed, cfg_.depth_path_accel, dt_, start);
  }

  // The breathing-rejecting depth: d0 = x + b, x the tool's part (d0_dot = -v_z, eq. (10)) and b the
  // organ's. The prediction integrates the command of the last interval, so the tool's own motion
  // enters the feedback at once; the measurement corrects it as a first-order low-pass of x + b with
  // time constant tau, which passes a breathing of rate w with gain 1 / sqrt(1 + (w tau)^2) and the
  // organ's mean position, or a tool that did not move as commanded, within a few tau.
  // The same for the spot: s = Jhat q + b, predicted by Jhat times the last commanded rotation.
  [[nodiscard]] Vec2<double> estimate_spot(const Vec2<double>& s) noexcept {
    if (!(cfg_.image_breathing_tau_s > 0.0) || !s_hat_started_) {
      s_hat_ = s;
      s_hat_started_ = true;
      return s_hat_;
    }
    s_hat_ += law_->jacobian() * last_w_ * dt_;
    s_hat_ += std::min(1.0, dt_ / cfg_.image_breathing_tau_s) * (s - s_hat_);
    return s_hat_;
  }
  void predict_d0() noexcept {
    if (d0_hat_started_) d0_hat_ -= last_vz_ * dt_;
  }
  [[nodiscard]] double estimate_d0(double d0) noexcept {
    if (!(cfg_.breathing_tau_s > 0.0) || !d0_hat_started_) {
      d0_hat_ = d0;
      d0_hat_started_ = true;
      return d0_hat_;
    }
    predict_d0();
    d0_hat_ += std::min(1.0, dt_ / cfg_.breathing_tau_s) * (d0 - d0_hat_);
    return d0_hat_;
  }

  // The breathing signals and this cycle's feed-forward. The organ's motion in the image is the spot
  // minus what the commanded rotations did to it (Jhat q), fed while the image set point rests (on
  // a path Jhat's error would leak the tool's own motion into it); along the axis it is d0 plus the
  // commanded insertion (eq. (10): d0_dot = -v_z, exact). After a hold or a new Jhat the signal is
  // continued from the model (an offset), since the tool did not move as commanded.
  void observe_breathing(const ProcedureInput& x) noexcept {
    ff_s_.setZero();
    ff_d_ = 0.0;
    if (!cfg_.breathing_feedforward) return;
    const bool servo = stage_ == Stage::Centre || stage_ == Stage::Descend || stage_ == Stage::DepthServo ||
                       stage_ == Stage::Position;
    const bool img_ok = have_J_ && x.spots == Seen::Passed && (servo || learning_) && !(path_speed_ > 0.0);
    Vec2<double> b = x.spot_uv - law_->jacobian() * q_cmd_;
    // After any interruption (a path, a lost spot) the offset of b is unknown (Jhat's error times
    // the motion meanwhile): continue the signal from the model.
    if (img_ok && !img_fed_) img_rebase_ = true;
    img_fed_ = img_ok;
    if (img_ok && img_rebase_) {
      img_offset_ =
          bp_img_->quality().locked ? Vec2<double>(bp_img_->predict(x.time_s) - b) : Vec2<double>::Zero();
      img_rebase_ = false;
    }
    b += img_offset_;
    const bool b_ok = img_ok && b.allFinite();
    bp_img_->update(x.time_s, b_ok ? b : Vec2<double>::Zero(), {b_ok, b_ok});
    const bool depth_ok =
        x.leds == Seen::Passed && (stage_ == Stage::DepthServo || stage_ == Stage::Position);
    double bd = x.d0 + z_cmd_;
    if (depth_ok && depth_rebase_) {
      depth_offset_ = bp_depth_->quality().locked ? bp_depth_->predict(x.time_s)(0) - bd : 0.0;
      depth_rebase_ = false;
    }
    bd += depth_offset_;
    const bool d_ok = depth_ok && std::isfinite(bd);
    bp_depth_->update(x.time_s, Eigen::Matrix<double, 1, 1>(d_ok ? bd : 0.0), {d_ok});
    const BreathingQuality qi = bp_img_->quality();
    if (qi.locked) bp_depth_->adopt_period(qi.period_s, qi.correlation);
    if (!servo) return;
    ff_s_ = bp_img_->rate();
    ff_d_ = bp_depth_->rate()(0);
    if (!ff_s_.allFinite()) ff_s_.setZero();
    if (!std::isfinite(ff_d_)) ff_d_ = 0.0;
  }

  // Step 3: eq. (7) with d_dot ~ 0 (Krupa 2003 §IV.C), v_z = 0.
  ProcedureOutput centre(const ProcedureInput& x) noexcept {
    advance_image_path(x);
    const auto w = law_->tracking(x.spot_uv, s_ref_, s_ref_dot_ - ff_s_, 0.0);
    if (cfg_.descend_at_once || (cfg_.spot_target - x.spot_uv).norm() < cfg_.descend_error_px)
      enter(Stage::Descend, x.time_s);
    return from_law(w);
  }

  // Step 4: eq. (7) and the constant descent speed.
  ProcedureOutput descend(const ProcedureInput& x) noexcept {
    if (x.leds == Seen::Passed && x.time_s >= withdraw_until_) {
      if (++confirm_ >= cfg_.confirm_frames) {
        enter(Stage::DepthServo, x.time_s);
        return depth_servo(x);
      }
    } else {
      confirm_ = 0;
    }
    advance_image_path(x);
    const double vz = x.time_s < withdraw_until_ ? -law_->gains().descent_speed : law_->gains().descent_speed;
    return from_law(law_->tracking(x.spot_uv, s_ref_, s_ref_dot_ - ff_s_, vz));
  }

  // Step 5: eq. (7) and eq. (8) with d_dot ~ 0; M_I of eq. (10) decouples them.
  ProcedureOutput depth_servo(const ProcedureInput& x) noexcept {
    if (x.leds != Seen::Passed) {
      converged_ = false;
      if (x.time_s - led_seen_time_ > cfg_.lost_led_s) enter(Stage::Descend, x.time_s);
      advance_image_path(x);
      // d0 unmeasured this cycle: the depth set point goes on along its plan and v_z follows it
      // open loop (its feedforward only), so a short LED dropout does not stall the approach.
      double vz = 0.0;
      if (stage_ != Stage::Descend && d0_ref_started_) {
        predict_d0();
        advance_depth_path(d0_ref_);
        vz = -d0_ref_dot_ + ff_d_;
      }
      return from_law(law_->tracking(x.spot_uv, s_ref_, s_ref_dot_ - ff_s_, vz));
    }
    led_seen_time_ = x.time_s;
    advance_image_path(x);
    const double d0 = estimate_d0(x.d0);
    advance_depth_path(d0);
    const auto w =
        law_->depth_tracking(x.spot_uv, s_ref_, s_ref_dot_ - ff_s_, d0, d0_ref_, d0_ref_dot_ - ff_d_);
    const bool reached = (cfg_.spot_target - x.spot_uv).norm() < cfg_.converged_px &&
                         std::abs(cfg_.d0_target - d0) < cfg_.converged_d0;
    // Reaching the set-points ends step 5; in step 6 it restarts the stage clock (the timeout bounds
    // the time to reach a set-point, not the time spent holding it).
    if (reached && stage_ == Stage::DepthServo) {
      enter(Stage::Position, x.time_s);
      withdrawals_ = 0;
      rescans_ = 0;
    }
    if (reached) stage_start_ = x.time_s;
    converged_ = reached;
    return from_law(w);
  }

  ProcedureConfig cfg_{};
  Stage stage_{Stage::Scan};
  Stage resume_{Stage::Scan};
  bool started_{false};
  bool have_J_{false};
  bool converged_{false};
  double last_time_{0.0};
  double stage_start_{0.0};
  double resume_start_{0.0};
  double spot_seen_time_{0.0};
  double led_seen_time_{0.0};
  double spiral_angle_{0.0};
  int confirm_{0};
  int attempts_{0};
  IdentifiedJacobian est_{};
  std::optional<MultistageLaw<double>> law_{};
  double dt_{0.0};
  double withdraw_until_{-std::numeric_limits<double>::infinity()};
  int withdrawals_{0};
  int rescans_{0};
  // Planned set points (plan_paths).
  bool path_started_{false};
  bool d0_ref_started_{false};
  Vec2<double> s_ref_{Vec2<double>::Zero()};
  Vec2<double> s_ref_dot_{Vec2<double>::Zero()};
  double d0_ref_{0.0};
  double d0_ref_dot_{0.0};
  bool d0_hat_started_{false};
  double d0_hat_{0.0};  ///< the breathing-rejecting d0 of the depth feedback, m
  bool s_hat_started_{false};
  Vec2<double> s_hat_{Vec2<double>::Zero()};   ///< the breathing-rejecting spot of eq. (7), px
  Vec2<double> last_w_{Vec2<double>::Zero()};  ///< rotation of the last command, rad/s
  double path_speed_{0.0};                     ///< rate of the image set point along its line, px/s
  double last_vz_{0.0};  ///< v_z of the last law command (the depth ramp starts at its rate)
  // Breathing feed-forward.
  using ImagePredictor = BreathingPredictor<2, 3>;
  using DepthPredictor = BreathingPredictor<1, 2>;
  std::optional<ImagePredictor> bp_img_{};
  std::optional<DepthPredictor> bp_depth_{};
  Vec2<double> q_cmd_{Vec2<double>::Zero()};  ///< integral of the commanded rotation, rad
  double z_cmd_{0.0};                         ///< integral of the commanded insertion, m
  Vec2<double> img_offset_{Vec2<double>::Zero()};
  double depth_offset_{0.0};
  bool img_rebase_{true};
  bool img_fed_{false};  ///< the image predictor was fed in the last cycle
  bool depth_rebase_{true};
  Vec2<double> ff_s_{Vec2<double>::Zero()};  ///< this cycle's predicted spot rate, px/s
  double ff_d_{0.0};                         ///< this cycle's predicted d0 rate, m/s
  bool learning_{false};
  double learn_until_{0.0};
  // Identification.
  int phase_{-1};
  int snaps_{0};
  std::array<Vec2<double>, kMoves + 1> snap_{};
  std::array<double, kMoves + 1> snap_t_{};
  Eigen::Matrix<double, 2, kMoves> dq_{Eigen::Matrix<double, 2, kMoves>::Zero()};
  std::string_view fail_reason_{};
};

/// The procedure (a class template only so that its code is compiled where it is used, not in
/// every file that includes this header).
using RecoveryProcedure = BasicRecoveryProcedure<>;

}  // namespace trocar::control

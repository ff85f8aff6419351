// Gaze intention recognition: the ON / OFF / PAUSED state machine over eye-tracker samples of
// Gras 2016 §II.A (state diagram Gras 2016 Fig. 1, criteria Gras 2016 Table I), with 3 s circular
// buffers, the pause timers, the screen-margin hysteresis and the reason of every transition.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "trocar/core/result.hpp"
#include "trocar/core/ring_buffer.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/types.hpp"

namespace trocar::gaze {

/// The three states of Gras 2016 Fig. 1. The camera controller runs only in kOn.
enum class IntentionState : std::uint8_t {
  kOff,     ///< control disabled (the start state)
  kOn,      ///< the user is steering the camera
  kPaused,  ///< data unreliable: control suspended, a timer runs
};

/// Why the state changed (kNone when it did not).
enum class Transition : std::uint8_t {
  kNone,          ///< no change
  kCenterHold,    ///< OFF -> ON: the center hold criterion was met with a stable connection
  kMissing,       ///< ON or PAUSED -> OFF: the missing check failed (or the link is down)
  kNoisy,         ///< ON -> PAUSED: too many samples without a visible eye
  kOut,           ///< ON -> PAUSED: the gaze left the screen margins
  kResumed,       ///< PAUSED -> ON: missing, noisy and out all passed before the timer expired
  kPauseExpired,  ///< PAUSED -> OFF: the pause timer ran out
  kReset,         ///< reset() was called (any state -> OFF)
};

[[nodiscard]] constexpr std::string_view to_string(IntentionState s) noexcept {
  switch (s) {
    case IntentionState::kOff:
      return "OFF";
    case IntentionState::kOn:
      return "ON";
    case IntentionState::kPaused:
      return "PAUSED";
  }
  return "unknown";
}

[[nodiscard]] constexpr std::string_view to_string(Transition t) noexcept {
  switch (t) {
    case Transition::kNone:
      return "none";
    case Transition::kCenterHold:
      return "center hold";
    case Transition::kMissing:
      return "missing";
    case Transition::kNoisy:
      return "noisy";
    case Transition::kOut:
      return "out";
    case Transition::kResumed:
      return "resumed";
    case Transition::kPauseExpired:
      return "pause expired";
    case Transition::kReset:
      return "reset";
  }
  return "unknown";
}

/// One criterion of Gras 2016 Table I: it is met when the samples of the last `sequence_s` seconds
/// fail its condition in at most a fraction `tolerance` of them.
struct Criterion {
  double tolerance{0.15};  ///< allowed fraction of failing samples, [0, 1]
  double sequence_s{0.3};  ///< length of the analysed sequence, s, (0, buffer_s]
};

/// Settings of the intention state machine; defaults are the values of Gras 2016 Table I and
/// §II.A. Positions are normalised screen coordinates ((0, 0) top-left, (1, 1) bottom-right).
struct IntentionConfig {
  double rate_hz{60.0};              ///< nominal tracker rate, Hz (> 0; rate_hz * buffer_s <= kCapacity)
  double buffer_s{3.0};              ///< history kept in the circular buffers, s (>= every sequence_s)
  double center_radius{0.2};         ///< center hold: radius of the centred circle, (0, 0.71]
  Criterion center_hold{0.15, 0.7};  ///< center hold: 15 %, 700 ms
  Criterion missing{0.15, 0.3};      ///< received vs expected samples: 15 %, 300 ms
  Criterion noisy{0.22, 0.3};        ///< samples with no eye visible: 22 %, 300 ms
  Criterion out{0.90, 0.3};          ///< gaze outside the screen margins: 90 %, 300 ms
  double out_margin{0.05};           ///< screen-margin hysteresis, fraction of the screen, [0, 0.5)
  double noisy_pause_s{0.5};         ///< pause timer after a failed noisy check, s (> 0)
  double out_pause_s{0.3};           ///< pause timer after a failed out check, s (> 0)
  double gaze_window_s{0.1};         ///< the reported gaze is the mean over this window, s (> 0)
  double gaze_cluster{0.05};         ///< of the samples within this of the newest, per axis (> 0)
};

/// Which checks passed at the last evaluation (a check that could not be evaluated yet, for want
/// of history, counts as failed for center hold and as passed for the others).
struct CheckResults {
  bool center_hold{false};
  bool missing{true};
  bool noisy{true};
  bool out{true};
  /// Fractions measured in each sequence (failing samples over received ones; for missing, the
  /// shortfall of received over expected samples). NaN never: 0 when there was nothing to count.
  double center_fail_fraction{1.0};
  double missing_fraction{0.0};
  double noisy_fraction{0.0};
  double out_fraction{0.0};
};

/// The outcome of one update.
struct IntentionStep {
  double time_s{0.0};                          ///< when the state machine was evaluated
  IntentionState state{IntentionState::kOff};  ///< the state after this update
  IntentionState previous{IntentionState::kOff};
  Transition transition{Transition::kNone};  ///< why it changed (kNone when it did not)
  CheckResults checks{};
  bool has_gaze{false};           ///< a gaze point was seen in the last gaze_window_s
  Vec2<double> gaze{0.5, 0.5};    ///< mean binocular gaze over gaze_window_s near the newest (finite)
  double pause_remaining_s{0.0};  ///< time left on the pause timer (0 unless kPaused)
  bool sample_rejected{false};    ///< the sample was refused (non-finite or out-of-order timestamp)

  [[nodiscard]] bool changed() const noexcept { return transition != Transition::kNone; }
};

/// The intention state machine of Gras 2016 Fig. 1. Feed every sample the tracker delivers to
/// update(sample) and call check(now, connected) once per control cycle, so that a silent link is
/// noticed. Both are noexcept, allocation-free, and bounded by the buffer capacity.
///
/// Each sample is stored (timestamp, eye validity, mean gaze of the valid eyes) in a circular
/// buffer holding the last buffer_s seconds. At each evaluation time t the checks count samples in
/// (t - sequence_s + period / 2, t], exactly rate sequence_s slots: missing fails when fewer than (1 -
/// tolerance) rate sequence_s arrived, or the link is down; noisy fails when more than tolerance of the
/// received samples have no valid eye; out fails when more than tolerance of the samples with a gaze point
/// lie outside the screen grown by out_margin while ON (and outside the screen itself otherwise: the
/// hysteresis); center hold is met when at most tolerance of the received samples lie outside the centred
/// circle, the window is covered by history and the missing criterion holds over it. An eye whose coordinates
/// are not finite counts as not visible.
class IntentionRecognizer {
 public:
  /// Samples the buffers hold: 3 s up to 340 Hz.
  static constexpr std::size_t kCapacity = 1024;

  /// Checked construction (kInvalidArgument naming the bad field).
  [[nodiscard]] static Result<IntentionRecognizer> create(const IntentionConfig& c = {}) noexcept {
    TROCAR_TRY(validate(c));
    IntentionRecognizer r;
    r.config_ = c;
    return r;
  }

  /// Every check of a configuration, as create() runs them.
  [[nodiscard]] static Status validate(const IntentionConfig& c) noexcept {
    const auto finite_pos = [](double x) { return std::isfinite(x) && x > 0.0; };
    if (!finite_pos(c.rate_hz)) return fail(Errc::kInvalidArgument, "IntentionConfig: rate_hz must be > 0");
    if (!finite_pos(c.buffer_s)) return fail(Errc::kInvalidArgument, "IntentionConfig: buffer_s must be > 0");
    if (c.rate_hz * c.buffer_s > static_cast<double>(kCapacity))
      return fail(Errc::kInvalidArgument,
                  "IntentionConfig: rate_hz * buffer_s exceeds the buffer capacity (1024)");
    if (!finite_pos(c.center_radius) || c.center_radius > 0.71)
      return fail(Errc::kInvalidArgument, "IntentionConfig: center_radius must be in (0, 0.71]");
    for (const Criterion* k : {&c.center_hold, &c.missing, &c.noisy, &c.out}) {
      if (!(k->tolerance >= 0.0 && k->tolerance <= 1.0))
        return fail(Errc::kInvalidArgument, "IntentionConfig: a criterion tolerance is outside [0, 1]");
      if (!finite_pos(k->sequence_s) || k->sequence_s > c.buffer_s)
        return fail(Errc::kInvalidArgument, "IntentionConfig: a sequence length is outside (0, buffer_s]");
      if (k->sequence_s * c.rate_hz < 1.0)
        return fail(Errc::kInvalidArgument, "IntentionConfig: a sequence is shorter than one sample period");
    }
    if (!(c.out_margin >= 0.0 && c.out_margin < 0.5))
      return fail(Errc::kInvalidArgument, "IntentionConfig: out_margin must be in [0, 0.5)");
    if (!finite_pos(c.noisy_pause_s) || !finite_pos(c.out_pause_s))
      return fail(Errc::kInvalidArgument, "IntentionConfig: pause timers must be > 0");
    if (!finite_pos(c.gaze_window_s) || c.gaze_window_s > c.buffer_s)
      return fail(Errc::kInvalidArgument, "IntentionConfig: gaze_window_s must be in (0, buffer_s]");
    if (!finite_pos(c.gaze_cluster))
      return fail(Errc::kInvalidArgument, "IntentionConfig: gaze_cluster must be > 0");
    return ok();
  }

  /// Store one tracker sample and evaluate the state machine at its timestamp (the link is up,
  /// since a sample arrived). A sample with a non-finite timestamp, or older than the newest one
  /// stored, is refused (sample_rejected) and the state is evaluated at the last time instead.
  IntentionStep update(const hw::GazeSample& s) noexcept {
    if (!std::isfinite(s.timestamp_s) || (!buffer_.empty() && s.timestamp_s <= buffer_.back().t)) {
      IntentionStep r = evaluate(last_time_, true);
      r.sample_rejected = true;
      return r;
    }
    Entry e;
    e.t = s.timestamp_s;
    const bool l = s.left.valid && std::isfinite(s.left.x) && std::isfinite(s.left.y);
    const bool r = s.right.valid && std::isfinite(s.right.x) && std::isfinite(s.right.y);
    e.visible = l || r;
    if (l && r) {
      e.x = 0.5 * (s.left.x + s.right.x);
      e.y = 0.5 * (s.left.y + s.right.y);
    } else if (l) {
      e.x = s.left.x;
      e.y = s.left.y;
    } else if (r) {
      e.x = s.right.x;
      e.y = s.right.y;
    }
    if (!has_first_) {
      has_first_ = true;
      first_t_ = e.t;
    }
    buffer_.push(e);
    return evaluate(e.t, true);
  }

  /// Evaluate the state machine at time now_s without a new sample: call it every control cycle
  /// with the tracker's connected() status. A time before the last evaluation is taken as the
  /// last evaluation's time (the machine never goes back).
  IntentionStep check(double now_s, bool connected) noexcept {
    const double t = std::isfinite(now_s) ? std::max(now_s, last_time_) : last_time_;
    return evaluate(t, connected);
  }

  /// Back to OFF with empty buffers.
  void reset() noexcept {
    buffer_.clear();
    has_first_ = false;
    state_ = IntentionState::kOff;
    last_transition_ = Transition::kReset;
  }

  [[nodiscard]] IntentionState state() const noexcept { return state_; }
  /// The reason of the last transition (kNone before the first one).
  [[nodiscard]] Transition last_transition() const noexcept { return last_transition_; }
  [[nodiscard]] const IntentionConfig& config() const noexcept { return config_; }
  /// Samples currently buffered (at most rate_hz * buffer_s plus one).
  [[nodiscard]] std::size_t buffered() const noexcept { return buffer_.size(); }

 private:
  struct Entry {
    double t{0.0};
    bool visible{false};
    double x{0.0};
    double y{0.0};
  };

  IntentionRecognizer() noexcept = default;

  /// Counts over the samples in (t - length, t].
  struct Counts {
    int received{0};
    int invisible{0};
    int with_gaze{0};
    int outside_screen{0};
    int outside_center{0};
  };

  Counts count(double t, double length, double margin) const noexcept {
    Counts c;
    // Half a period inside the window, so that rounding of t never counts one slot too many.
    const double from = t - length + 0.5 / config_.rate_hz;
    for (std::size_t k = buffer_.size(); k-- > 0;) {
      const Entry& e = buffer_[k];
      if (e.t > t) continue;
      if (e.t <= from) break;
      ++c.received;
      if (!e.visible) {
        ++c.invisible;
        ++c.outside_center;
        continue;
      }
      ++c.with_gaze;
      if (e.x < -margin || e.x > 1.0 + margin || e.y < -margin || e.y > 1.0 + margin) ++c.outside_screen;
      const double dx = e.x - 0.5, dy = e.y - 0.5;
      if (dx * dx + dy * dy > config_.center_radius * config_.center_radius) ++c.outside_center;
    }
    return c;
  }

  /// Whether the history since the first sample covers a sequence of this length.
  bool covered(double t, double length) const noexcept {
    return has_first_ && t - first_t_ >= length - 0.5 / config_.rate_hz;
  }

  /// The missing criterion over (t - length, t]: received >= (1 - tolerance) expected.
  bool enough(const Counts& c, double length, double* shortfall) const noexcept {
    const double expected = length * config_.rate_hz;
    const double s = std::max(0.0, 1.0 - static_cast<double>(c.received) / expected);
    if (shortfall != nullptr) *shortfall = s;
    return s <= config_.missing.tolerance + 1e-12;
  }

  static double fraction(int num, int den) noexcept {
    return den > 0 ? static_cast<double>(num) / static_cast<double>(den) : 0.0;
  }

  /// Mean of the visible samples of the last gaze_window_s that lie within gaze_cluster of the
  /// newest one (so that a saccade does not blend two fixations); false when none is visible.
  bool recent_gaze(double t, Vec2<double>* gaze) const noexcept {
    const double from = t - config_.gaze_window_s + 0.5 / config_.rate_hz;
    const Entry* newest = nullptr;
    double gx = 0.0, gy = 0.0;
    int n = 0;
    for (std::size_t k = buffer_.size(); k-- > 0;) {
      const Entry& e = buffer_[k];
      if (e.t > t) continue;
      if (e.t <= from) break;
      if (!e.visible) continue;
      if (newest == nullptr) newest = &e;
      if (std::abs(e.x - newest->x) > config_.gaze_cluster ||
          std::abs(e.y - newest->y) > config_.gaze_cluster)
        continue;
      gx += e.x;
      gy += e.y;
      ++n;
    }
    if (n == 0) return false;
    const Vec2<double> g(gx / n, gy / n);
    if (!g.allFinite()) return false;  // overflow of huge coordinates: no gaze rather than NaN
    *gaze = g;
    return true;
  }

  IntentionStep evaluate(double t, bool connected) noexcept {
    last_time_ = t;
    // Keep buffer_s of history.
    while (!buffer_.empty() && buffer_.front().t <= t - config_.buffer_s) buffer_.pop_front();

    const IntentionConfig& k = config_;
    const bool on = state_ == IntentionState::kOn;
    CheckResults ch;
    // missing: a silent link fails at once; a young history cannot be judged and passes.
    const Counts cm = count(t, k.missing.sequence_s, 0.0);
    if (!connected) {
      ch.missing = false;
      ch.missing_fraction = 1.0;
    } else if (covered(t, k.missing.sequence_s)) {
      ch.missing = enough(cm, k.missing.sequence_s, &ch.missing_fraction);
    }
    // noisy
    const Counts cn = count(t, k.noisy.sequence_s, 0.0);
    ch.noisy_fraction = fraction(cn.invisible, cn.received);
    ch.noisy = ch.noisy_fraction <= k.noisy.tolerance + 1e-12;
    // out, with the margin while ON and the bare screen otherwise (hysteresis)
    const Counts co = count(t, k.out.sequence_s, on ? k.out_margin : 0.0);
    ch.out_fraction = fraction(co.outside_screen, co.with_gaze);
    ch.out = ch.out_fraction <= k.out.tolerance + 1e-12;
    // center hold
    const Counts cc = count(t, k.center_hold.sequence_s, 0.0);
    ch.center_fail_fraction = cc.received > 0 ? fraction(cc.outside_center, cc.received) : 1.0;
    ch.center_hold = connected && covered(t, k.center_hold.sequence_s) &&
                     enough(cc, k.center_hold.sequence_s, nullptr) &&
                     ch.center_fail_fraction <= k.center_hold.tolerance + 1e-12;

    const IntentionState before = state_;
    Transition why = Transition::kNone;
    switch (state_) {
      case IntentionState::kOff:
        if (ch.center_hold && ch.missing) {
          state_ = IntentionState::kOn;
          why = Transition::kCenterHold;
        }
        break;
      case IntentionState::kOn:
        if (!ch.missing) {
          state_ = IntentionState::kOff;
          why = Transition::kMissing;
        } else if (!ch.noisy) {
          state_ = IntentionState::kPaused;
          why = Transition::kNoisy;
          pause_end_ = t + k.noisy_pause_s;
        } else if (!ch.out) {
          state_ = IntentionState::kPaused;
          why = Transition::kOut;
          pause_end_ = t + k.out_pause_s;
        }
        break;
      case IntentionState::kPaused:
        if (!ch.missing) {
          state_ = IntentionState::kOff;
          why = Transition::kMissing;
        } else if (ch.noisy && ch.out) {
          state_ = IntentionState::kOn;
          why = Transition::kResumed;
        } else if (t >= pause_end_ - 1e-12) {
          state_ = IntentionState::kOff;
          why = Transition::kPauseExpired;
        }
        break;
    }
    if (why != Transition::kNone) last_transition_ = why;

    IntentionStep r;
    r.time_s = t;
    r.state = state_;
    r.previous = before;
    r.transition = why;
    r.checks = ch;
    r.pause_remaining_s = state_ == IntentionState::kPaused ? std::max(0.0, pause_end_ - t) : 0.0;
    r.has_gaze = recent_gaze(t, &r.gaze);
    return r;
  }

  IntentionConfig config_{};
  RingBuffer<Entry, kCapacity + 1> buffer_{};
  IntentionState state_{IntentionState::kOff};
  Transition last_transition_{Transition::kNone};
  double pause_end_{0.0};
  double last_time_{0.0};
  double first_t_{0.0};
  bool has_first_{false};
};

}  // namespace trocar::gaze

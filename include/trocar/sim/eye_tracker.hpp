// Simulated binocular eye tracker (the Tobii X2-60 of Gras 2016 §II.A: 60 Hz, normalised screen
// coordinates, connection status): fixations, saccades, blinks, one-eye drop-outs, looking away
// and missing samples, from a script or a seeded random process, with per-sample ground truth.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <utility>
#include <vector>

#include "trocar/core/random.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/concepts.hpp"

namespace trocar::sim {

/// What the eyes (or the tracker) are doing during a sample.
enum class GazeEvent : std::uint8_t {
  Fixation,        ///< gaze held on a point, small jitter
  Saccade,         ///< fast move between two points (minimum-jerk profile)
  Blink,           ///< both eyes lost (about 150 ms)
  LeftEyeLost,     ///< the left eye is not found, the right one still tracks
  RightEyeLost,    ///< the right eye is not found
  LookAway,        ///< gaze held off the screen (valid samples, coordinates outside [0, 1])
  ConnectionLost,  ///< the tracker delivers nothing: every sample is missing
};

[[nodiscard]] constexpr const char* to_string(GazeEvent e) noexcept {
  switch (e) {
    case GazeEvent::Fixation:
      return "fixation";
    case GazeEvent::Saccade:
      return "saccade";
    case GazeEvent::Blink:
      return "blink";
    case GazeEvent::LeftEyeLost:
      return "left eye lost";
    case GazeEvent::RightEyeLost:
      return "right eye lost";
    case GazeEvent::LookAway:
      return "look away";
    case GazeEvent::ConnectionLost:
      return "connection lost";
  }
  return "unknown";
}

/// One step of a scripted gaze: an event lasting duration_s. For Fixation the gaze jumps to
/// `target` and holds it; for Saccade it moves there from the current point; for LookAway it
/// jumps to `target` (put it off-screen) and holds it; Blink, eye losses and ConnectionLost keep
/// the current point and ignore `target`.
struct GazeSegment {
  GazeEvent event{GazeEvent::Fixation};
  double duration_s{0.5};
  Vec2<double> target{0.5, 0.5};
};

/// What happens when a script runs out.
enum class ScriptEnd : std::uint8_t {
  Hold,    ///< fixate the last point for ever (needs a non-empty script)
  Random,  ///< continue with the random process
};

/// Parameters of the simulated tracker and of its random gaze process. Durations in seconds,
/// positions in normalised screen coordinates ((0, 0) top-left, (1, 1) bottom-right).
struct EyeTrackerConfig {
  double rate_hz{60.0};
  double start_time_s{0.0};  ///< timestamp of the first sample
  /// Samples the tracker buffers (>= 1): when the clock runs further ahead of the last sample
  /// taken, poll() discards the older slots in one arithmetic jump (counted in skipped_count(),
  /// never produced, no ground truth), as a real tracker's buffer overflows. This keeps poll()
  /// bounded after a large advance().
  std::uint64_t max_backlog{120};
  Vec2<double> start{0.5, 0.5};  ///< initial gaze point

  double jitter{0.003};              ///< per-eye Gaussian noise (standard deviation)
  double vergence_offset{0.005};     ///< left eye reads x - offset, right eye x + offset
  double missing_probability{0.01};  ///< independent loss of single samples

  // Random process: durations drawn uniformly in [min, max].
  double fixation_min_s{0.2}, fixation_max_s{0.8};
  double saccade_base_s{0.02};  ///< saccade duration = base + per_unit * amplitude
  double saccade_per_unit_s{0.1};
  double blink_min_s{0.12}, blink_max_s{0.18};
  double dropout_min_s{0.1}, dropout_max_s{0.5};
  double look_away_min_s{0.5}, look_away_max_s{2.0};
  double connection_loss_min_s{0.1}, connection_loss_max_s{0.4};
  /// After each fixation, the probability of each interruption (the rest are saccades).
  double p_blink{0.2};
  double p_dropout{0.08};
  double p_look_away{0.05};
  double p_connection_loss{0.02};
  double target_margin{0.05};           ///< random fixation targets stay this far inside the screen
  double look_away_min_distance{0.15};  ///< how far outside the screen a look-away lands
  double look_away_max_distance{0.6};
};

/// Ground truth of one sample slot.
struct GazeTruth {
  std::uint64_t index{0};  ///< slot number (0, 1, 2, ...)
  double timestamp_s{0.0};
  GazeEvent event{GazeEvent::Fixation};
  Vec2<double> gaze{0.5, 0.5};  ///< true point of regard (no jitter, no vergence offset)
  bool left_valid{false};
  bool right_valid{false};
  bool on_screen{true};  ///< the true gaze lies inside [0, 1]^2
  bool missing{false};   ///< the sample is never delivered
};

/// One slot: the delivered sample (std::nullopt when missing) and its ground truth.
struct GazeSlot {
  std::optional<hw::GazeSample> sample;
  GazeTruth truth;
};

/// A simulated eye tracker producing a sample slot every 1 / rate_hz seconds. Driven by a clock:
/// advance(dt) moves simulated time forward and poll() returns, in order, the samples whose
/// timestamps have been reached, skipping missing ones (hw::EyeTracker semantics). next_slot()
/// produces the next slot with its ground truth regardless of the clock. Every random choice
/// comes from the caller's seed. poll(), next_slot() and advance() are noexcept and
/// allocation-free. An invalid eye reads (0, 0) (never NaN).
template <typename S = double>
class BasicEyeTracker {
 public:
  /// A random gaze process.
  [[nodiscard]] static Result<BasicEyeTracker> create(const EyeTrackerConfig& config, std::uint64_t seed) {
    TROCAR_TRY(check(config));
    return BasicEyeTracker(config, {}, ScriptEnd::Random, seed);
  }
  /// A scripted gaze followed by `end`; jitter and missing samples still come from the seed.
  /// kInvalidArgument for ScriptEnd::Hold with an empty script (there is no last point to hold).
  [[nodiscard]] static Result<BasicEyeTracker> create(const EyeTrackerConfig& config,
                                                      std::vector<GazeSegment> script, ScriptEnd end,
                                                      std::uint64_t seed) {
    TROCAR_TRY(check(config));
    if (script.empty() && end == ScriptEnd::Hold)
      return fail(Errc::kInvalidArgument,
                  "EyeTracker: ScriptEnd::Hold needs a non-empty script (nothing to hold)");
    for (const GazeSegment& s : script) {
      if (!std::isfinite(s.duration_s) || !(s.duration_s > 0.0))
        return fail(Errc::kInvalidArgument, "EyeTracker: script segment durations must be positive");
      if (!s.target.allFinite()) return fail(Errc::kNotFinite, "EyeTracker: non-finite script target");
    }
    return BasicEyeTracker(config, std::move(script), end, seed);
  }

  // ---- hw::EyeTracker --------------------------------------------------------------------------

  /// The next delivered sample whose timestamp is not after the clock, or std::nullopt. Slots
  /// older than the last config.max_backlog due ones are skipped in one jump first, so the work
  /// is bounded by max_backlog slots and the script's length, whatever the clock did.
  std::optional<hw::GazeSample> poll() noexcept {
    skip_overflowed_slots();
    if (!link_up_) {  // the slots pass unseen while the link is down
      while (next_timestamp() <= now_ + 1e-12) (void)next_slot();
      return std::nullopt;
    }
    while (next_timestamp() <= now_ + 1e-12) {
      GazeSlot s = next_slot();
      if (s.sample) {
        last_truth_ = s.truth;
        return s.sample;
      }
    }
    return std::nullopt;
  }
  [[nodiscard]] double rate_hz() const noexcept { return config_.rate_hz; }
  /// False while the link is down: set_connected(false), or a scripted GazeEvent::ConnectionLost
  /// segment at the last produced slot.
  [[nodiscard]] bool connected() const noexcept {
    return link_up_ && seg_.event != GazeEvent::ConnectionLost;
  }

  /// Take the link down (false) or up: while down, poll() returns nothing and the slots it
  /// passes are lost.
  void set_connected(bool up) noexcept { link_up_ = up; }

  // ---- simulation ------------------------------------------------------------------------------

  /// Move the clock forward by dt seconds (ignored unless positive and finite).
  void advance(double dt) noexcept {
    if (std::isfinite(dt) && dt > 0.0) now_ += dt;
  }
  /// Current simulated time (s).
  [[nodiscard]] double now() const noexcept { return now_; }
  /// Timestamp of the next slot to be produced.
  [[nodiscard]] double next_timestamp() const noexcept {
    return config_.start_time_s + static_cast<double>(index_) / config_.rate_hz;
  }

  /// Produce the next slot, whatever the clock says (the clock follows when it is behind).
  GazeSlot next_slot() noexcept {
    const double t = next_timestamp();
    now_ = std::max(now_, t);
    while (t >= seg_end_ - 1e-12) begin_next_segment();

    GazeSlot slot;
    GazeTruth& g = slot.truth;
    g.index = index_++;
    g.timestamp_s = t;
    g.event = seg_.event;
    g.gaze = gaze_at(t);
    g.on_screen = g.gaze.x() >= 0.0 && g.gaze.x() <= 1.0 && g.gaze.y() >= 0.0 && g.gaze.y() <= 1.0;
    g.left_valid = seg_.event != GazeEvent::Blink && seg_.event != GazeEvent::LeftEyeLost;
    g.right_valid = seg_.event != GazeEvent::Blink && seg_.event != GazeEvent::RightEyeLost;
    // Draw the noise whatever happens, so the random stream does not depend on the event.
    const double n[4] = {rng_.normal(), rng_.normal(), rng_.normal(), rng_.normal()};
    const bool dropped = rng_.bernoulli(config_.missing_probability);
    g.missing = seg_.event == GazeEvent::ConnectionLost || dropped;
    if (seg_.event == GazeEvent::ConnectionLost) g.left_valid = g.right_valid = false;
    if (g.missing) {
      ++missing_;
      return slot;
    }
    hw::GazeSample s;
    s.timestamp_s = t;
    const double j = config_.jitter, off = config_.vergence_offset;
    if (g.left_valid) s.left = hw::EyeSample{true, g.gaze.x() - off + j * n[0], g.gaze.y() + j * n[1]};
    if (g.right_valid) s.right = hw::EyeSample{true, g.gaze.x() + off + j * n[2], g.gaze.y() + j * n[3]};
    slot.sample = s;
    return slot;
  }

  /// Ground truth of the sample last returned by poll().
  [[nodiscard]] const GazeTruth& last_truth() const noexcept { return last_truth_; }
  /// Number of slots produced and of those that were missing.
  [[nodiscard]] std::uint64_t slots() const noexcept { return index_; }
  [[nodiscard]] std::uint64_t missing_count() const noexcept { return missing_; }
  /// Number of slots poll() discarded because they fell out of the max_backlog buffer (these
  /// are counted in slots() but were never produced).
  [[nodiscard]] std::uint64_t skipped_count() const noexcept { return skipped_; }
  /// The event being played now.
  [[nodiscard]] GazeEvent current_event() const noexcept { return seg_.event; }
  [[nodiscard]] const EyeTrackerConfig& config() const noexcept { return config_; }

 private:
  /// A segment being played: event, time span and gaze path.
  struct Active {
    GazeEvent event{GazeEvent::Fixation};
    double start{0.0};
    double end{0.0};
    Vec2<double> from{0.5, 0.5};
    Vec2<double> to{0.5, 0.5};
  };

  BasicEyeTracker(const EyeTrackerConfig& c, std::vector<GazeSegment> script, ScriptEnd end,
                  std::uint64_t seed)
      : config_(c), script_(std::move(script)), end_(end), rng_(seed) {
    now_ = c.start_time_s;
    point_ = c.start;
    seg_.event = GazeEvent::Fixation;
    seg_.start = seg_.end = c.start_time_s;
    seg_.from = seg_.to = c.start;
    seg_end_ = c.start_time_s;  // forces the first segment to be chosen at the first slot
    first_ = true;
  }

  /// Jump over the slots that no longer fit in the buffer: index_ moves to the oldest of the last
  /// max_backlog due slots, and the gaze process is brought to that time segment by segment for a
  /// script (bounded by its length) and by ending the current random segment there.
  void skip_overflowed_slots() noexcept {
    const double due = std::floor((now_ + 1e-12 - config_.start_time_s) * config_.rate_hz);
    if (!(due >= 0.0)) return;
    // Slot indices beyond 2^53 are not representable; the clock is then simply too far ahead.
    const double last = std::min(due, 9.0e15);
    const double first_kept = last - static_cast<double>(config_.max_backlog) + 1.0;
    if (!(first_kept > static_cast<double>(index_))) return;
    const auto target = static_cast<std::uint64_t>(first_kept);
    skipped_ += target - index_;
    index_ = target;
    const double t = next_timestamp();
    while (script_pos_ < script_.size() && t >= seg_end_ - 1e-12) begin_next_segment();
    if (t >= seg_end_ - 1e-12) {
      // Random process (or a finished script): end the current segment at t; the next slot
      // starts a new one from there, as after any other segment.
      seg_.end = seg_end_ = t;
    }
  }

  static Status check(const EyeTrackerConfig& c) {
    if (!std::isfinite(c.rate_hz) || !(c.rate_hz > 0.0))
      return fail(Errc::kInvalidArgument, "EyeTracker: the sample rate must be positive");
    if (c.max_backlog < 1) return fail(Errc::kInvalidArgument, "EyeTracker: max_backlog must be >= 1");
    if (!std::isfinite(c.start_time_s) || !c.start.allFinite())
      return fail(Errc::kNotFinite, "EyeTracker: non-finite start time or point");
    if (!(c.jitter >= 0.0) || !(c.vergence_offset >= 0.0) || !std::isfinite(c.jitter) ||
        !std::isfinite(c.vergence_offset))
      return fail(Errc::kInvalidArgument, "EyeTracker: jitter and vergence offset must be finite and >= 0");
    if (!(c.missing_probability >= 0.0) || !(c.missing_probability < 1.0))
      return fail(Errc::kInvalidArgument, "EyeTracker: missing_probability must be in [0, 1)");
    const std::pair<double, double> spans[] = {{c.fixation_min_s, c.fixation_max_s},
                                               {c.blink_min_s, c.blink_max_s},
                                               {c.dropout_min_s, c.dropout_max_s},
                                               {c.look_away_min_s, c.look_away_max_s},
                                               {c.connection_loss_min_s, c.connection_loss_max_s}};
    for (const auto& [lo, hi] : spans)
      if (!std::isfinite(lo) || !std::isfinite(hi) || !(lo > 0.0) || !(hi >= lo))
        return fail(Errc::kInvalidArgument, "EyeTracker: event durations need 0 < min <= max");
    if (!(c.saccade_base_s > 0.0) || !(c.saccade_per_unit_s >= 0.0) || !std::isfinite(c.saccade_base_s) ||
        !std::isfinite(c.saccade_per_unit_s))
      return fail(Errc::kInvalidArgument, "EyeTracker: saccade duration parameters must be positive");
    const double p[] = {c.p_blink, c.p_dropout, c.p_look_away, c.p_connection_loss};
    double sum = 0.0;
    for (double x : p) {
      if (!(x >= 0.0) || !(x <= 1.0))
        return fail(Errc::kInvalidArgument, "EyeTracker: probabilities must be in [0, 1]");
      sum += x;
    }
    if (sum > 1.0) return fail(Errc::kInvalidArgument, "EyeTracker: interruption probabilities sum above 1");
    if (!(c.target_margin >= 0.0) || !(c.target_margin < 0.5))
      return fail(Errc::kInvalidArgument, "EyeTracker: target_margin must be in [0, 0.5)");
    if (!(c.look_away_min_distance > 0.0) || !(c.look_away_max_distance >= c.look_away_min_distance) ||
        !std::isfinite(c.look_away_max_distance))
      return fail(Errc::kInvalidArgument, "EyeTracker: look-away distances need 0 < min <= max");
    return ok();
  }

  /// Minimum-jerk interpolation 10 s^3 - 15 s^4 + 6 s^5.
  static double min_jerk(double s) noexcept {
    s = std::clamp(s, 0.0, 1.0);
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s));
  }

  Vec2<double> gaze_at(double t) const noexcept {
    if (seg_.event != GazeEvent::Saccade) return seg_.to;
    const double span = seg_.end - seg_.start;
    const double s = span > 0.0 ? (t - seg_.start) / span : 1.0;
    return seg_.from + (seg_.to - seg_.from) * min_jerk(s);
  }

  void start_segment(GazeEvent e, double duration, const Vec2<double>& from,
                     const Vec2<double>& to) noexcept {
    seg_.event = e;
    seg_.start = seg_end_;
    seg_.end = seg_end_ + duration;
    seg_.from = from;
    seg_.to = to;
    seg_end_ = seg_.end;
    point_ = to;
  }

  Vec2<double> random_target() noexcept {
    const double m = config_.target_margin;
    return Vec2<double>(rng_.uniform(m, 1.0 - m), rng_.uniform(m, 1.0 - m));
  }
  Vec2<double> random_off_screen() noexcept {
    const double d = rng_.uniform(config_.look_away_min_distance, config_.look_away_max_distance);
    const double along = rng_.uniform();
    switch (rng_.below(4)) {
      case 0:
        return Vec2<double>(-d, along);
      case 1:
        return Vec2<double>(1.0 + d, along);
      case 2:
        return Vec2<double>(along, -d);
      default:
        return Vec2<double>(along, 1.0 + d);
    }
  }
  double saccade_duration(const Vec2<double>& a, const Vec2<double>& b) const noexcept {
    return config_.saccade_base_s + config_.saccade_per_unit_s * (b - a).norm();
  }

  void begin_next_segment() noexcept {
    const bool first = first_;
    first_ = false;
    if (script_pos_ < script_.size()) {
      const GazeSegment& s = script_[script_pos_++];
      switch (s.event) {
        case GazeEvent::Saccade:
          start_segment(s.event, s.duration_s, point_, s.target);
          break;
        case GazeEvent::Fixation:
        case GazeEvent::LookAway:
          start_segment(s.event, s.duration_s, s.target, s.target);
          break;
        default:
          start_segment(s.event, s.duration_s, point_, point_);
          break;
      }
      return;
    }
    if (end_ == ScriptEnd::Hold) {  // the script is non-empty (checked at construction)
      start_segment(GazeEvent::Fixation, std::numeric_limits<double>::infinity(), point_, point_);
      return;
    }
    const EyeTrackerConfig& c = config_;
    const GazeEvent prev = first ? GazeEvent::Blink : seg_.event;  // start with a fixation
    switch (prev) {
      case GazeEvent::Fixation: {
        const double r = rng_.uniform();
        double acc = c.p_blink;
        if (r < acc) {
          start_segment(GazeEvent::Blink, rng_.uniform(c.blink_min_s, c.blink_max_s), point_, point_);
          return;
        }
        acc += c.p_dropout;
        if (r < acc) {
          const GazeEvent e = rng_.bernoulli(0.5) ? GazeEvent::LeftEyeLost : GazeEvent::RightEyeLost;
          start_segment(e, rng_.uniform(c.dropout_min_s, c.dropout_max_s), point_, point_);
          return;
        }
        acc += c.p_look_away;
        if (r < acc) {
          const Vec2<double> away = random_off_screen();
          heading_away_ = true;
          start_segment(GazeEvent::Saccade, saccade_duration(point_, away), point_, away);
          return;
        }
        acc += c.p_connection_loss;
        if (r < acc) {
          start_segment(GazeEvent::ConnectionLost,
                        rng_.uniform(c.connection_loss_min_s, c.connection_loss_max_s), point_, point_);
          return;
        }
        const Vec2<double> next = random_target();
        start_segment(GazeEvent::Saccade, saccade_duration(point_, next), point_, next);
        return;
      }
      case GazeEvent::Saccade:
        if (heading_away_) {
          heading_away_ = false;
          start_segment(GazeEvent::LookAway, rng_.uniform(c.look_away_min_s, c.look_away_max_s), point_,
                        point_);
          return;
        }
        break;
      case GazeEvent::LookAway: {
        const Vec2<double> back = random_target();
        start_segment(GazeEvent::Saccade, saccade_duration(point_, back), point_, back);
        return;
      }
      default:
        break;
    }
    start_segment(GazeEvent::Fixation, rng_.uniform(c.fixation_min_s, c.fixation_max_s), point_, point_);
  }

  EyeTrackerConfig config_;
  std::vector<GazeSegment> script_;
  std::size_t script_pos_{0};
  ScriptEnd end_{ScriptEnd::Random};
  Rng rng_;
  Active seg_{};
  double seg_end_{0.0};
  Vec2<double> point_{0.5, 0.5};
  bool heading_away_{false};
  bool first_{true};
  double now_{0.0};
  std::uint64_t index_{0};
  std::uint64_t missing_{0};
  std::uint64_t skipped_{0};
  GazeTruth last_truth_{};
  bool link_up_{true};
};

/// S is unused: a class template only so that its member functions are compiled where they are
/// called, not in every includer (docs/index.md, "Compile time").
using EyeTracker = BasicEyeTracker<double>;

static_assert(hw::EyeTracker<EyeTracker>);

}  // namespace trocar::sim

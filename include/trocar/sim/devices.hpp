// Simulated small devices: a laser with interlock, power and pulses (hw::Laser) and the marker
// strobe lighting the laser spots and LEDs in alternate fields, synchronised to the vertical
// blank (hw::MarkerStrobe; Krupa 2003 §III). Both are safe to switch from another thread.
#pragma once

#include <atomic>
#include <cmath>
#include <cstdint>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/concepts.hpp"

namespace trocar::sim {

namespace detail {

/// A std::atomic that can be copied (the copy reads the value): lets simulated devices with
/// thread-safe switches live in Result<T> and be returned by value. Copying is not itself atomic
/// with respect to concurrent writers; copy devices only while no other thread touches them.
template <class T>
class CopyableAtomic {
 public:
  constexpr CopyableAtomic() noexcept = default;
  constexpr explicit CopyableAtomic(T v) noexcept : v_(v) {}
  CopyableAtomic(const CopyableAtomic& o) noexcept : v_(o.load()) {}
  CopyableAtomic& operator=(const CopyableAtomic& o) noexcept {
    store(o.load());
    return *this;
  }
  [[nodiscard]] T load() const noexcept { return v_.load(std::memory_order_acquire); }
  void store(T v) noexcept { v_.store(v, std::memory_order_release); }
  T exchange(T v) noexcept { return v_.exchange(v, std::memory_order_acq_rel); }
  T fetch_add(T d) noexcept { return v_.fetch_add(d, std::memory_order_acq_rel); }
  /// Compare-and-swap: if the value is `expected`, replace it by `desired` and return true;
  /// otherwise load the current value into `expected` and return false.
  bool compare_exchange(T& expected, T desired) noexcept {
    return v_.compare_exchange_weak(expected, desired, std::memory_order_acq_rel, std::memory_order_acquire);
  }

 private:
  std::atomic<T> v_{};
};

}  // namespace detail

/// One consistent snapshot of a Laser's state (read in one atomic load).
struct LaserState {
  bool firing{false};
  bool interlock_closed{true};
  bool fault{false};
};

/// A simulated laser (pointing or ablation). fire() refuses with Errc::kSafetyStop while the
/// interlock is open and with Errc::kDeviceError while a fault is injected; opening the interlock
/// switches the beam off at once. off(), set_interlock() and is_firing() may be called from any
/// thread. Firing, interlock and fault live in one atomic state word changed only by
/// compare-and-swap, so no interleaving of fire() with set_interlock(false) or set_fault(true) can
/// leave the beam on with the interlock open or a fault set: firing implies interlock closed and
/// no fault in every state the word ever holds. Satisfies hw::Laser.
class Laser {
 public:
  /// A laser that is off, with its interlock closed (ready to fire).
  Laser() noexcept = default;
  explicit Laser(bool interlock_closed, double max_power_w = 2.0) noexcept
      : state_(interlock_closed ? kClosed : std::uint8_t(0)),
        max_power_(std::isfinite(max_power_w) && max_power_w > 0.0 ? max_power_w : 2.0) {}

  /// Switch the beam on; refused while the interlock is open or a fault is injected. The check
  /// and the switch are one compare-and-swap on the state word.
  Status fire() noexcept {
    std::uint8_t s = state_.load();
    for (;;) {
      if (!(s & kClosed)) return fail(Errc::kSafetyStop, "Laser: interlock open, refusing to fire");
      if (s & kFault) return fail(Errc::kDeviceError, "Laser: device fault");
      if (s & kFiring) return ok();  // already on: not a new transition
      if (state_.compare_exchange(s, static_cast<std::uint8_t>(s | kFiring))) break;
    }
    fire_count_.fetch_add(1);
    return ok();
  }
  /// Fire for `duration_s` seconds (positive, finite) of simulated time: advance() switches the
  /// beam off when the pulse is over. Refused like fire().
  Status pulse(double duration_s) noexcept {
    if (!std::isfinite(duration_s) || !(duration_s > 0.0))
      return fail(Errc::kInvalidArgument, "Laser: the pulse duration must be positive and finite");
    TROCAR_TRY(fire());
    pulse_left_.store(duration_s);
    return ok();
  }
  /// Output power for the next shots, in [0, max_power_w()] watts.
  Status set_power(double watts) noexcept {
    if (!std::isfinite(watts) || watts < 0.0 || watts > max_power_)
      return fail(Errc::kOutOfRange, "Laser: power outside [0, max_power_w]");
    power_.store(watts);
    return ok();
  }
  [[nodiscard]] double power_w() const noexcept { return power_.load(); }
  [[nodiscard]] double max_power_w() const noexcept { return max_power_; }
  /// Simulated time passes (dt > 0): a running pulse ends when its duration is used up.
  void advance(double dt) noexcept {
    if (!std::isfinite(dt) || !(dt > 0.0)) return;
    const double left = pulse_left_.load();
    if (!(left > 0.0)) return;
    if (left <= dt) {
      pulse_left_.store(0.0);
      off();
    } else {
      pulse_left_.store(left - dt);
    }
  }
  /// Time left of the running pulse (0 for a continuous beam or when off), s.
  [[nodiscard]] double pulse_remaining_s() const noexcept { return is_firing() ? pulse_left_.load() : 0.0; }

  /// Switch the beam off (always succeeds).
  void off() noexcept {
    update([](std::uint8_t s) { return static_cast<std::uint8_t>(s & ~kFiring); });
  }
  [[nodiscard]] bool is_firing() const noexcept { return (state_.load() & kFiring) != 0; }

  /// Close (true) or open (false) the interlock; opening it switches the beam off in the same
  /// atomic update.
  void set_interlock(bool closed) noexcept {
    update([closed](std::uint8_t s) {
      return static_cast<std::uint8_t>(closed ? (s | kClosed) : (s & ~(kClosed | kFiring)));
    });
  }
  [[nodiscard]] bool interlock_closed() const noexcept { return (state_.load() & kClosed) != 0; }

  /// Inject (true) or clear a device fault: while set, fire() fails with kDeviceError and the
  /// beam is off (set in the same atomic update).
  void set_fault(bool fault) noexcept {
    update([fault](std::uint8_t s) {
      return static_cast<std::uint8_t>(fault ? ((s | kFault) & ~kFiring) : (s & ~kFault));
    });
  }
  /// Firing, interlock and fault read together (a consistent snapshot).
  [[nodiscard]] LaserState state() const noexcept {
    const std::uint8_t s = state_.load();
    return LaserState{(s & kFiring) != 0, (s & kClosed) != 0, (s & kFault) != 0};
  }
  /// Number of off-to-on transitions so far.
  [[nodiscard]] std::uint64_t fire_count() const noexcept { return fire_count_.load(); }

 private:
  static constexpr std::uint8_t kFiring = 1, kClosed = 2, kFault = 4;

  template <class F>
  void update(F next) noexcept {
    std::uint8_t s = state_.load();
    while (!state_.compare_exchange(s, next(s))) {
    }
  }

  detail::CopyableAtomic<std::uint8_t> state_{kClosed};
  detail::CopyableAtomic<std::uint64_t> fire_count_{0};
  double max_power_{2.0};
  detail::CopyableAtomic<double> power_{0.5};
  detail::CopyableAtomic<double> pulse_left_{0.0};
};

/// The marker strobe of Krupa et al.: each group (laser spots, LEDs) is lit in one video field
/// and dark in the other. By default the lasers are lit in the even field and the LEDs in the odd
/// one; each group's field can be set independently (both in one field is allowed, to simulate a
/// mis-wired strobe). set_enabled() and set_lit_field() may be called from any thread and both
/// fail with kDeviceError while a fault is injected. Satisfies hw::MarkerStrobe.
class MarkerStrobe {
 public:
  /// Lasers lit in `laser_field`, LEDs in the other field, both groups enabled.
  explicit MarkerStrobe(Field laser_field = Field::Even) noexcept
      : fields_{detail::CopyableAtomic<std::uint8_t>(static_cast<std::uint8_t>(laser_field)),
                detail::CopyableAtomic<std::uint8_t>(static_cast<std::uint8_t>(other(laser_field)))} {}

  /// The field in which group g is lit.
  [[nodiscard]] Field lit_field(hw::MarkerGroup g) const noexcept {
    return static_cast<Field>(fields_[index(g)].load());
  }
  [[nodiscard]] bool enabled(hw::MarkerGroup g) const noexcept { return enabled_[index(g)].load(); }

  /// Switch group g on or off; fails with kDeviceError (and changes nothing) while a fault is
  /// injected.
  Status set_enabled(hw::MarkerGroup g, bool on) noexcept {
    if (fault_.load()) return fail(Errc::kDeviceError, "MarkerStrobe: device fault");
    enabled_[index(g)].store(on);
    return ok();
  }

  /// Move group g to field f; fails with kDeviceError (and changes nothing) while a fault is
  /// injected, like set_enabled().
  Status set_lit_field(hw::MarkerGroup g, Field f) noexcept {
    if (fault_.load()) return fail(Errc::kDeviceError, "MarkerStrobe: device fault");
    fields_[index(g)].store(static_cast<std::uint8_t>(f));
    return ok();
  }

  /// True when group g shines during field f: enabled and f is its lit field. This is what a
  /// renderer asks for each field it draws.
  [[nodiscard]] bool lit(hw::MarkerGroup g, Field f) const noexcept {
    return enabled(g) && lit_field(g) == f;
  }

  /// Inject (true) or clear a device fault.
  void set_fault(bool fault) noexcept { fault_.store(fault); }

 private:
  static constexpr int index(hw::MarkerGroup g) noexcept { return g == hw::MarkerGroup::Lasers ? 0 : 1; }

  detail::CopyableAtomic<std::uint8_t> fields_[2];
  detail::CopyableAtomic<bool> enabled_[2]{detail::CopyableAtomic<bool>(true),
                                           detail::CopyableAtomic<bool>(true)};
  detail::CopyableAtomic<bool> fault_{false};
};

static_assert(hw::Laser<Laser>);
static_assert(hw::MarkerStrobe<MarkerStrobe>);

}  // namespace trocar::sim

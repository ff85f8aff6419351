// A simulated monotonic clock (hw::Clock): the time base that simulated devices stamp their
// readings with, advanced by the test or example that drives the loop (no paper equation).
#pragma once

#include <cmath>

#include "trocar/core/result.hpp"
#include "trocar/hw/clock.hpp"
#include "trocar/sim/devices.hpp"

namespace trocar::sim {

/// A clock that moves only when told: advance(dt) or set(t), never backwards. now() may be read
/// from any thread (an atomic load); advance() and set() from the thread that drives the loop.
class SimClock {
 public:
  explicit SimClock(double t0 = 0.0) noexcept : t_(std::isfinite(t0) ? t0 : 0.0) {}

  [[nodiscard]] double now() const noexcept { return t_.load(); }
  /// Move forward by dt >= 0 seconds (finite).
  Status advance(double dt) noexcept {
    if (!std::isfinite(dt) || dt < 0.0)
      return fail(Errc::kInvalidArgument, "SimClock: dt must be finite and >= 0");
    t_.store(t_.load() + dt);
    return ok();
  }
  /// Jump to time t, not earlier than now() (a monotonic clock never goes back).
  Status set(double t) noexcept {
    if (!std::isfinite(t) || t < t_.load())
      return fail(Errc::kInvalidArgument, "SimClock: time must be finite and not earlier than now()");
    t_.store(t);
    return ok();
  }

 private:
  detail::CopyableAtomic<double> t_{0.0};
};

static_assert(hw::Clock<SimClock>);

}  // namespace trocar::sim

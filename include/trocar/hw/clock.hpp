// The Clock concept: the monotonic time base that every device timestamp refers to (no paper
// equation). A loop reads one clock and compares device timestamps against it.
#pragma once

#include <concepts>

namespace trocar::hw {

/// A monotonic clock: now() in seconds since an arbitrary origin, never decreasing, never
/// blocking, callable from any thread. Every timestamp_s a device reports (frames, robot states,
/// pose and gaze samples) is on the clock that device was given.
template <class C>
concept Clock = requires(const C& c) {
  { c.now() }
  noexcept->std::same_as<double>;
};

}  // namespace trocar::hw

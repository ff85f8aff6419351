// Tracker concepts: the eye tracker of Gras 2016 §II.A (binocular gaze samples) and a 6-DoF pose
// tracker (optical or electromagnetic; none of the four papers has one, calibration code may take
// its poses). Both are polled: poll() never blocks.
#pragma once

#include <concepts>
#include <optional>

#include "trocar/hw/types.hpp"

namespace trocar::hw {

/// An eye tracker. poll() returns the next GazeSample when one is ready and std::nullopt
/// otherwise; it never blocks. Samples come in timestamp order; a dropped sample is simply never
/// returned. rate_hz() is the nominal sample rate; connected() is false while the link is down
/// (poll() then returns nothing). Called from one thread.
template <class E>
concept EyeTracker = requires(E& e, const E& ce) {
  { e.poll() } -> std::same_as<std::optional<GazeSample>>;
  { ce.rate_hz() } -> std::convertible_to<double>;
  { ce.connected() } -> std::same_as<bool>;
};

/// A 6-DoF pose tracker. poll() returns the next PoseSample (valid or not: a sample with
/// valid == false says the marker was not seen at that time) and std::nullopt when none is new;
/// it never blocks. Samples come in timestamp order. rate_hz() is the nominal rate. Called from
/// one thread.
template <class T>
concept PoseTracker = requires(T& t, const T& ct) {
  { t.poll() } -> std::same_as<std::optional<PoseSample>>;
  { ct.rate_hz() } -> std::convertible_to<double>;
};

}  // namespace trocar::hw

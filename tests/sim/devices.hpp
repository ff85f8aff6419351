// Test helpers for the simulated devices: random commands and joint positions drawn from the
// simulator's seeded Rng, a rig option set with seeded pixel noise, and an eye-tracker configuration
// that plays a script exactly. Not part of the library.
#pragma once

#include <cstdint>
#include <trocar/core/command.hpp>
#include <trocar/core/types.hpp>
#include <trocar/hw/types.hpp>
#include <trocar/sim/eye_tracker.hpp>
#include <trocar/sim/mirror.hpp>
#include <trocar/sim/random.hpp>

namespace trocar::test {

/// A random RCM command up to `over` times the limits: wx, wy, vz and the roll rate, drawn in that
/// order, each uniform in [-over, over] times its own limit.
inline hw::RcmVelocity random_rcm_command(sim::Rng& rng, const hw::RcmLimits& l, double over) {
  return hw::RcmVelocity{
      rng.uniform(-over, over) * l.max_angular_rate, rng.uniform(-over, over) * l.max_angular_rate,
      rng.uniform(-over, over) * l.max_insertion_speed, rng.uniform(-over, over) * l.max_roll_rate};
}

/// `v` through a gate so wide (1e12 per axis, per second) that any finite test command passes
/// unchanged: the robot's own saturation is what these tests look at. A non-finite command comes
/// out as a stop (kNotFinite), as from any gate.
inline hw::RcmCommand pass(const hw::RcmVelocity& v) noexcept {
  CommandLimits<4> wide;
  wide.max_velocity = Vec4<double>::Constant(1e12);
  wide.max_acceleration = Vec4<double>::Constant(1e12);
  auto gate = CommandGate<4>::create(wide, 1.0);
  return (*gate).check(hw::to_vector(v));
}

/// Mirror joint rates through a gate as wide as pass()'s.
inline CheckedCommand<2> pass(const Vec2<double>& qdot) noexcept {
  CommandLimits<2> wide;
  wide.max_velocity = Vec2<double>::Constant(1e12);
  wide.max_acceleration = Vec2<double>::Constant(1e12);
  auto gate = CommandGate<2>::create(wide, 1.0);
  return (*gate).check(qdot);
}

/// A random point of the square [-r, r]^2 (mirror joint positions or rates).
inline Vec2<double> random_in_square(sim::Rng& rng, double r) {
  const Vec2<double> q(rng.uniform(-r, r), rng.uniform(-r, r));
  return q;
}

/// Mirror-rig options with measured spot positions perturbed by Gaussian pixel noise `sigma`
/// (pixels) from the stream `seed`; everything else at its default.
inline sim::MirrorRigOptions noisy_rig_options(double sigma, std::uint64_t seed) {
  sim::MirrorRigOptions opt;
  opt.pixel_noise = sigma;
  opt.seed = seed;
  return opt;
}

/// An eye-tracker configuration whose samples are the script's points exactly: no missing samples,
/// no fixation jitter, no vergence offset.
inline sim::EyeTrackerConfig exact_tracker_config() {
  sim::EyeTrackerConfig cfg;
  cfg.missing_probability = 0.0;
  cfg.jitter = 0.0;
  cfg.vergence_offset = 0.0;
  return cfg;
}

}  // namespace trocar::test

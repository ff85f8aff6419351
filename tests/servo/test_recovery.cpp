#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <trocar/control/recovery.hpp>
#include <vector>

#include "alloc_counter.hpp"

namespace {

using trocar::Errc;
using trocar::Mat2;
using trocar::Vec2;
namespace c = trocar::control;
using c::Seen;
using c::Stage;

// A synthetic plant for the procedure alone: the spot moves as uv = uv0 + J q + breathing(t), q
// the integral of (omega_x, omega_y); d0 = D - d2; the spots are seen inside the 384 x 288 image,
// the LEDs once the insertion d2 exceeds led_depth. Exact, noise-free unless noise_px > 0. The organ
// breathes with breathing_period: in the image along (0.6, 0.8), and along the tool axis (d0) by
// breathing_d0 (m), both with the phase breathing_phase.
struct Plant {
  Mat2<double> J{(Mat2<double>() << 300.0, 40.0, -30.0, 280.0).finished()};
  Vec2<double> uv0{-60.0, 150.0};
  Vec2<double> q{0.0, 0.0};
  double d2{0.03}, D{0.11}, led_depth{0.05};
  double breathing_px{4.0}, breathing_period{4.0}, breathing_d0{0.0}, breathing_phase{0.0};
  double t{0.0};
  bool spots_snr_fail{false}, leds_snr_fail{false}, spots_gone{false}, leds_gone{false};

  [[nodiscard]] Vec2<double> uv() const {
    return uv0 + J * q + Vec2<double>(0.6, 0.8) * breathing_px * breathing();
  }
  [[nodiscard]] double breathing() const {
    return std::sin(2.0 * std::numbers::pi * t / breathing_period + breathing_phase);
  }
  [[nodiscard]] c::ProcedureInput observe() const {
    c::ProcedureInput in;
    in.time_s = t;
    const Vec2<double> p = uv();
    const bool inside = p.x() >= 0 && p.x() <= 383 && p.y() >= 0 && p.y() <= 287;
    if (spots_gone || !inside) {
      in.spots = Seen::Absent;
    } else {
      in.spots = spots_snr_fail ? Seen::SnrFailed : Seen::Passed;
      in.spot_uv = p;
    }
    if (in.spots == Seen::Passed && d2 > led_depth && !leds_gone) {
      in.leds = leds_snr_fail ? Seen::SnrFailed : Seen::Passed;
      in.d0 = D - d2 + breathing_d0 * breathing();
    }
    return in;
  }
  void apply(const c::ProcedureOutput& o, double dt) {
    if (!o.stop) {
      q += Vec2<double>(o.velocity.wx, o.velocity.wy) * dt;
      d2 += o.velocity.vz * dt;
    }
    t += dt;
  }
};

c::ProcedureConfig config() {
  c::ProcedureConfig cfg;
  cfg.image_width = 384;
  cfg.image_height = 288;
  cfg.spot_target = Vec2<double>(191.5, 143.5);
  cfg.d0_target = 0.02;
  return cfg;
}

TEST(Recovery, RunsTheWholeProcedureAndIdentifiesTheJacobianDespiteBreathing) {
  auto p = c::RecoveryProcedure::create(config());
  ASSERT_TRUE(p);
  Plant plant;
  std::array<double, 6> entered{};
  entered.fill(-1.0);
  Stage last = Stage::Failed;
  for (int i = 0; i < 2000 && p->stage() != Stage::Position; ++i) {
    const auto o = p->step(plant.observe());
    ASSERT_FALSE(o.stop) << o.reason << " at t = " << plant.t;
    ASSERT_TRUE(std::isfinite(o.velocity.wx) && std::isfinite(o.velocity.wy) && std::isfinite(o.velocity.vz));
    if (o.stage != last && static_cast<int>(o.stage) < 6)
      entered[static_cast<std::size_t>(o.stage)] = plant.t;
    last = p->stage();
    plant.apply(o, 0.02);
  }
  ASSERT_EQ(p->stage(), Stage::Position) << "stuck in " << c::to_string(p->stage());
  // Stages in the order of §V.B.
  for (int k = 1; k < 6; ++k)
    EXPECT_GT(entered[static_cast<std::size_t>(k)], entered[static_cast<std::size_t>(k - 1)]) << k;
  // The drift-and-trend fit removes most of the breathing: a 4 px breathing would bias a
  // plain (9) by ~20 % on 9 px moves.
  EXPECT_LT((p->jacobian().J - plant.J).norm(), 0.05 * plant.J.norm());
  EXPECT_GT(p->jacobian().condition, 1.0);
  EXPECT_LT(p->jacobian().residual_px, 0.5);
  // Hold the set-point for a while: mean errors over a breathing period vanish.
  Vec2<double> mean_e = Vec2<double>::Zero();
  double mean_d = 0.0;
  const int n = 200;
  for (int i = 0; i < 400; ++i) {
    const auto o = p->step(plant.observe());
    plant.apply(o, 0.02);
    if (i >= 400 - n) {
      mean_e += (plant.uv() - config().spot_target) / n;
      mean_d += (plant.D - plant.d2 - 0.02) / n;
    }
  }
  EXPECT_LT(mean_e.norm(), 0.5);
  EXPECT_LT(std::abs(mean_d), 1e-4);
  // Step 6: a new set-point is reached.
  ASSERT_TRUE(p->set_target(Vec2<double>(250.0, 100.0), 0.03));
  EXPECT_EQ(p->set_target(Vec2<double>(-5.0, 100.0), 0.03).error().code, Errc::kInvalidArgument);
  plant.breathing_px = 0.0;
  for (int i = 0; i < 500; ++i) plant.apply(p->step(plant.observe()), 0.02);
  EXPECT_LT((plant.uv() - Vec2<double>(250.0, 100.0)).norm(), 0.1);
  EXPECT_NEAR(plant.D - plant.d2, 0.03, 1e-4);
  EXPECT_TRUE(p->converged());
}

// Brings a fresh procedure to `target` on the plant (or fails the test).
void run_to(c::RecoveryProcedure& p, Plant& plant, Stage target) {
  for (int i = 0; i < 3000 && p.stage() != target; ++i) plant.apply(p.step(plant.observe()), 0.02);
  ASSERT_EQ(p.stage(), target);
}

// Holds in step 6 that recur at one breathing phase (a spot meeting a highlight at each trough): on
// resuming, the set points that had arrived stay at the targets, so the measured spot and d0 average
// to them over the breathing periods. Planned again from the displaced spot and d0, every resume
// would move the tool by the displacement (4 px, 2.5 mm here) within a fraction of a second, an
// error the 1 rad/s loops then take about 1/k to remove: a mean bias of about amplitude / (k T),
// 1 px and 0.6 mm. Stopping itself for two cycles biases by about amplitude x 0.04 s / T (0.03 mm).
TEST(Recovery, HoldsRecurringAtOneBreathingPhaseLeaveTheMeanAtTheSetPoints) {
  const auto cfg = config();
  auto p = c::RecoveryProcedure::create(cfg);
  ASSERT_TRUE(p);
  Plant plant;
  plant.breathing_d0 = 0.0025;
  run_to(*p, plant, Stage::Position);
  for (int i = 0; i < 150; ++i) plant.apply(p->step(plant.observe()), 0.02);  // 3 / k: transient gone
  const int per_period = static_cast<int>(std::lround(plant.breathing_period / 0.02));
  Vec2<double> mean_e = Vec2<double>::Zero();
  double mean_d = 0.0;
  int n = 0, holds = 0;
  for (int i = 0; i < 5 * per_period; ++i) {
    const double phase = std::fmod(plant.t / plant.breathing_period, 1.0);
    plant.spots_snr_fail = phase >= 0.75 && phase < 0.75 + 0.04 / plant.breathing_period;  // the trough
    const auto in = plant.observe();
    const auto o = p->step(in);
    if (o.stop) ++holds;
    plant.apply(o, 0.02);
    if (in.leds == Seen::Passed) {
      mean_e += in.spot_uv - cfg.spot_target;
      mean_d += in.d0 - cfg.d0_target;
      ++n;
    }
  }
  ASSERT_GT(n, 0);
  EXPECT_GE(holds, 5);  // one hold per period at least
  EXPECT_EQ(p->stage(), Stage::Position);
  EXPECT_LT((mean_e / n).norm(), 0.3);
  EXPECT_LT(std::abs(mean_d / n), 1.5e-4);
}

// The planned set points (plan_paths): without breathing, on the exact plant, the depth ramp starts
// at the rate the descent gave d0 and brakes at depth_path_accel, so v_z never jumps by more than
// depth_path_accel dt nor exceeds depth_path_speed, and d0 arrives at d0* without passing it; the
// image set point moves on the straight line and the spot does not pass (u*, v*).
TEST(Recovery, PlannedRampsArriveWithoutOvershootWithinTheirRateAndAccelerationBounds) {
  const auto cfg = config();
  auto p = c::RecoveryProcedure::create(cfg);
  ASSERT_TRUE(p);
  Plant plant;
  plant.breathing_px = 0.0;
  run_to(*p, plant, Stage::Centre);
  const Vec2<double> s0 = plant.uv(), line = cfg.spot_target - s0;
  const Vec2<double> dir = line.normalized();
  double max_across = 0.0, max_along = 0.0, min_d0 = 1.0, last_vz = cfg.descent_speed, max_dvz = 0.0;
  double max_vz = 0.0, t_depth = -1.0, t_reached = -1.0, d0_first = 0.0;
  for (int i = 0; i < 1000; ++i) {
    const auto in = plant.observe();
    const auto o = p->step(in);
    ASSERT_FALSE(o.stop) << o.reason;
    const Vec2<double> rel = plant.uv() - s0;
    max_across = std::max(max_across, std::abs(rel.x() * dir.y() - rel.y() * dir.x()));
    max_along = std::max(max_along, rel.dot(dir));
    if (o.stage == Stage::DepthServo || o.stage == Stage::Position) {
      if (t_depth < 0.0) {
        t_depth = plant.t;
        d0_first = in.d0;
      }
      min_d0 = std::min(min_d0, plant.D - plant.d2);
      max_dvz = std::max(max_dvz, std::abs(o.velocity.vz - last_vz));
      max_vz = std::max(max_vz, std::abs(o.velocity.vz));
    }
    if (t_reached < 0.0 && p->stage() == Stage::Position) t_reached = plant.t;
    last_vz = o.velocity.vz;
    plant.apply(o, 0.02);
  }
  ASSERT_GT(t_depth, 0.0);
  ASSERT_GT(t_reached, 0.0);
  EXPECT_LT(max_across, 0.5);                              // px, the straight line
  EXPECT_LT(max_along, line.norm() + 0.01 * line.norm());  // no image overshoot (< 1 %)
  EXPECT_GT(min_d0, cfg.d0_target - 1e-6);                 // no depth overshoot
  EXPECT_LE(max_vz, cfg.depth_path_speed + 1e-9);
  // The descent ran at descent_speed; the ramp starts at depth_path_speed: one step of a dt.
  EXPECT_LE(max_dvz, std::max(cfg.depth_path_accel * 0.02, cfg.descent_speed - cfg.depth_path_speed) + 1e-9);
  // Time: the ramp at its speed plus braking, with no exponential tail (1 mm is reached as the ramp
  // arrives, within 0.1 s).
  const double approach = d0_first - cfg.d0_target;
  const double planned =
      approach / cfg.depth_path_speed + cfg.depth_path_speed / (2.0 * cfg.depth_path_accel);
  EXPECT_LT(t_reached - t_depth, planned + 0.1);
}

// Breathing along the tool axis, which eq. (8) with d_dot ~ 0 leaves in the error (Krupa 2003 §IV.C):
// the servo feeds back d0_hat (the commanded insertion, plus the measured d0 low-passed with
// breathing_tau_s), so at the set point the tool's own depth (D - d2: the organ at rest) follows a
// breathing of rate w with the gain k / sqrt(k^2 + w^2) / sqrt(1 + (w tau)^2) instead of
// k / sqrt(k^2 + w^2) (the loop alone); the spot likewise with K and image_breathing_tau_s. 2.5 mm
// of breathing on a 10 mm approach, 4 px in the image, 8 phases.
struct BreathingRun {
  double ripple{0.0};        // half the peak-to-peak of D - d2 over the last breathing period, m
  double mean_error{0.0};    // its mean over that period minus d0*, m
  double past{0.0};          // largest excursion of D - d2 past that mean, towards the organ, m
  double image_ripple{0.0};  // the same half peak-to-peak for the spot's own motion J q, px
};
void run_breathing(double tau, double image_tau, double phase, BreathingRun& out) {
  auto cfg = config();
  cfg.breathing_tau_s = tau;
  cfg.image_breathing_tau_s = image_tau;
  auto p = c::RecoveryProcedure::create(cfg);
  ASSERT_TRUE(p);
  Plant plant;
  plant.D = 0.08;  // the LEDs appear at d0 = 30 mm: a 10 mm approach
  plant.breathing_d0 = 0.0025;
  plant.breathing_phase = phase;
  run_to(*p, plant, Stage::DepthServo);
  std::vector<double> own;
  std::vector<Vec2<double>> spot;
  for (int i = 0; i < 600; ++i) {  // 12 s
    plant.apply(p->step(plant.observe()), 0.02);
    own.push_back(plant.D - plant.d2);
    spot.push_back(plant.J * plant.q);
  }
  const std::size_t n = static_cast<std::size_t>(plant.breathing_period / 0.02);
  const auto last = own.end() - static_cast<std::ptrdiff_t>(n);
  double mean = 0.0;
  for (auto it = last; it != own.end(); ++it) mean += *it / static_cast<double>(n);
  const auto [lo, hi] = std::minmax_element(last, own.end());
  out.ripple = 0.5 * (*hi - *lo);
  out.mean_error = mean - cfg.d0_target;
  out.past = mean - *std::min_element(own.begin(), own.end());
  // The spot's own motion along the breathing direction (0.6, 0.8).
  double s_lo = 1e9, s_hi = -1e9;
  for (std::size_t i = spot.size() - n; i < spot.size(); ++i) {
    const double a = spot[i].dot(Vec2<double>(0.6, 0.8));
    s_lo = std::min(s_lo, a);
    s_hi = std::max(s_hi, a);
  }
  out.image_ripple = 0.5 * (s_hi - s_lo);
}

TEST(Recovery, BreathingRejectingDepthKeepsTheToolStillAtTheSetPoint) {
  const auto cfg = config();
  // Both filters are options (off by default, docs/servo.md): 2 s for the depth, 1 s for the spot (J is
  // constant on this plant).
  const double A = 0.0025, w = 2.0 * std::numbers::pi / 4.0, k = cfg.depth_gain, tau = 2.0;
  const double B = Plant{}.breathing_px, K = cfg.gain, tau_i = 1.0;
  const double loop_gain = k / std::hypot(k, w), filter_gain = 1.0 / std::hypot(1.0, w * tau);
  const double image_loop_gain = K / std::hypot(K, w), image_filter_gain = 1.0 / std::hypot(1.0, w * tau_i);
  double past_filtered = 0.0, past_raw = 0.0;
  for (int i = 0; i < 8; ++i) {
    const double phase = 2.0 * std::numbers::pi * i / 8.0;
    BreathingRun f, r;
    run_breathing(tau, tau_i, phase, f);
    run_breathing(0.0, 0.0, phase, r);
    // Steady state: the gains above (25 % for what the sampled loop adds); the raw servo moves the
    // tool by the loop's gain, more than three times as much.
    EXPECT_LT(f.ripple, 1.25 * A * loop_gain * filter_gain) << i;
    EXPECT_GT(r.ripple, 0.9 * A * loop_gain) << i;
    // The same for the spot (4 px of breathing in the image, Jhat within 5 % of J).
    EXPECT_LT(f.image_ripple, 1.25 * B * image_loop_gain * image_filter_gain) << i;
    EXPECT_GT(r.image_ripple, 0.9 * B * image_loop_gain) << i;
    // The organ's mean is reached: the first sample's breathing error decays with tau (8 s before the
    // last period).
    EXPECT_LT(std::abs(f.mean_error), A * std::exp(-8.0 / tau) + 1e-5) << i;
    EXPECT_LT(std::abs(r.mean_error), 1e-4) << i;
    // The excursion past the settled depth: never beyond the breathing (the low-pass stays within its
    // range), and smaller on average than the raw servo's.
    EXPECT_LT(f.past, A + 1e-4) << i;
    past_filtered += f.past / 8.0;
    past_raw += r.past / 8.0;
  }
  EXPECT_LT(past_filtered, 0.8 * past_raw);
}

// LEDs missing for a moment in the depth servo: the depth set point goes on along its plan and
// the tool follows it open loop instead of stalling; measured again, the servo closes the loop.
TEST(Recovery, ShortLedDropoutInTheDepthServoDoesNotStallTheApproach) {
  auto p = c::RecoveryProcedure::create(config());
  Plant plant;
  plant.breathing_px = 0.0;
  run_to(*p, plant, Stage::DepthServo);
  for (int i = 0; i < 10; ++i) plant.apply(p->step(plant.observe()), 0.02);
  const double d2_before = plant.d2;
  plant.leds_gone = true;
  for (int i = 0; i < 25; ++i) {  // 0.5 s < lost_led_s
    const auto o = p->step(plant.observe());
    EXPECT_FALSE(o.stop);
    EXPECT_GT(o.velocity.vz, 0.0);
    plant.apply(o, 0.02);
  }
  EXPECT_EQ(p->stage(), Stage::DepthServo);
  EXPECT_GT(plant.d2 - d2_before, 0.5 * 0.5 * config().depth_path_speed);
  plant.leds_gone = false;
  for (int i = 0; i < 300 && p->stage() != Stage::Position; ++i) plant.apply(p->step(plant.observe()), 0.02);
  EXPECT_EQ(p->stage(), Stage::Position);
  EXPECT_NEAR(plant.D - plant.d2, config().d0_target, 1e-3);
}

TEST(Recovery, FailedSnrCheckStopsInTheSameCycleInEveryServoStage) {
  for (const Stage s : {Stage::Identify, Stage::Centre, Stage::Descend, Stage::DepthServo, Stage::Position}) {
    for (const bool leds : {false, true}) {
      if (leds && (s != Stage::DepthServo && s != Stage::Position)) continue;
      auto cfg = config();
      cfg.max_rescans = 0;  // the rescan is checked below
      auto p = c::RecoveryProcedure::create(cfg);
      Plant plant;
      run_to(*p, plant, s);
      (leds ? plant.leds_snr_fail : plant.spots_snr_fail) = true;
      const auto o = p->step(plant.observe());
      EXPECT_TRUE(o.stop) << c::to_string(s);
      EXPECT_EQ(o.velocity.wx, 0.0);
      EXPECT_EQ(o.velocity.vz, 0.0);
      EXPECT_EQ(p->stage(), Stage::Hold);
      plant.apply(o, 0.02);
      // Cleared: resume the interrupted stage with a command again.
      (leds ? plant.leds_snr_fail : plant.spots_snr_fail) = false;
      const auto r = p->step(plant.observe());
      EXPECT_FALSE(r.stop);
      EXPECT_NE(p->stage(), Stage::Hold);
      // Persistent: stopped all along for hold_timeout_s (1 s), then Failed (latched) for the spots;
      // for the LEDs alone the tool is pulled out on the spots (v_z < 0, away from the organ) and
      // the descent starts again, which times out while the LEDs keep failing.
      (leds ? plant.leds_snr_fail : plant.spots_snr_fail) = true;
      for (int i = 0; i < 50; ++i) {
        const auto h = p->step(plant.observe());
        EXPECT_TRUE(h.stop) << i;
        plant.apply(h, 0.02);
      }
      if (leds) {
        auto h = p->step(plant.observe());
        for (int i = 0; i < 3 && h.stop; ++i) {
          plant.apply(h, 0.02);
          h = p->step(plant.observe());
        }
        EXPECT_FALSE(h.stop);
        EXPECT_EQ(p->stage(), Stage::Descend);
        EXPECT_LT(h.velocity.vz, 0.0);
        for (int i = 0; i < 1000 && p->stage() != Stage::Failed; ++i)
          plant.apply(p->step(plant.observe()), 0.02);
      } else {
        for (int i = 0; i < 10; ++i) plant.apply(p->step(plant.observe()), 0.02);
      }
      EXPECT_EQ(p->stage(), Stage::Failed);
      (leds ? plant.leds_snr_fail : plant.spots_snr_fail) = false;
      EXPECT_TRUE(p->step(plant.observe()).stop);
    }
  }
}

// Spots failing their check for longer than the hold (partly out of view, a surplus blob): the
// tool stays stopped for hold_timeout_s, then scans again (open loop, no feature used).
TEST(Recovery, PersistentSpotFailureScansAgainAfterTheHold) {
  auto p = c::RecoveryProcedure::create(config());
  Plant plant;
  run_to(*p, plant, Stage::DepthServo);
  plant.spots_snr_fail = true;
  int stops = 0;
  for (int i = 0; i < 60 && p->stage() != Stage::Scan; ++i) {
    const auto o = p->step(plant.observe());
    stops += o.stop ? 1 : 0;
    plant.apply(o, 0.02);
  }
  EXPECT_EQ(p->stage(), Stage::Scan);
  EXPECT_GE(stops, 50);  // stopped all along the 1 s hold
  const auto o = p->step(plant.observe());
  EXPECT_FALSE(o.stop);
  EXPECT_GT(std::hypot(o.velocity.wx, o.velocity.wy), 0.0);
  EXPECT_EQ(o.velocity.vz, 0.0);
}

TEST(Recovery, LostSpotsGoBackToTheScanAndEveryStageTimesOut) {
  auto p = c::RecoveryProcedure::create(config());
  Plant plant;
  run_to(*p, plant, Stage::Centre);
  plant.spots_gone = true;
  for (int i = 0; i < 10; ++i) {
    const auto o = p->step(plant.observe());
    EXPECT_FALSE(o.stop);
    EXPECT_EQ(o.velocity.wx, 0.0);  // waits, still
    plant.apply(o, 0.02);
  }
  for (int i = 0; i < 10; ++i) plant.apply(p->step(plant.observe()), 0.02);
  EXPECT_EQ(p->stage(), Stage::Scan);
  // Never found: the scan times out into a latched stop.
  auto cfg = config();
  cfg.timeout_s[0] = 2.0;
  auto q = c::RecoveryProcedure::create(cfg);
  Plant never;
  never.spots_gone = true;
  int cycles = 0;
  while (q->stage() != Stage::Failed && cycles < 1000) {
    never.apply(q->step(never.observe()), 0.02);
    ++cycles;
  }
  EXPECT_EQ(q->stage(), Stage::Failed);
  EXPECT_NEAR(cycles * 0.02, 2.0, 0.05);
  // The descent times out when the LEDs never appear.
  cfg = config();
  cfg.timeout_s[3] = 1.5;
  auto r = c::RecoveryProcedure::create(cfg);
  Plant no_leds;
  no_leds.led_depth = 1.0;
  run_to(*r, no_leds, Stage::Descend);
  for (int i = 0; i < 100; ++i) no_leds.apply(r->step(no_leds.observe()), 0.02);
  EXPECT_EQ(r->stage(), Stage::Failed);
}

TEST(Recovery, GarbageAndSingularInputsNeverGiveANonFiniteCommand) {
  auto p = c::RecoveryProcedure::create(config());
  EXPECT_EQ(p->set_jacobian((Mat2<double>() << 1.0, 2.0, 2.0, 4.0).finished()).error().code, Errc::kSingular);
  EXPECT_EQ(p->set_jacobian((Mat2<double>() << std::nan(""), 0.0, 0.0, 1.0).finished()).error().code,
            Errc::kNotFinite);
  EXPECT_FALSE(p->has_jacobian());
  Plant plant;
  run_to(*p, plant, Stage::Centre);
  // NaN features, a spot far outside the image, a negative or huge depth.
  for (const Vec2<double>& bad : {Vec2<double>(std::nan(""), 1.0), Vec2<double>(1e9, 5.0)}) {
    auto in = plant.observe();
    in.spot_uv = bad;
    const auto o = p->step(in);
    EXPECT_TRUE(o.stop);
    plant.apply(o, 0.02);
    plant.apply(p->step(plant.observe()), 0.02);
  }
  run_to(*p, plant, Stage::DepthServo);
  for (double d : {std::nan(""), -0.01, 5.0}) {
    auto in = plant.observe();
    in.d0 = d;
    EXPECT_TRUE(p->step(in).stop) << d;
    plant.apply(p->step(plant.observe()), 0.02);
  }
  // A time that jumps or is NaN stops that cycle.
  auto in = plant.observe();
  in.time_s = std::nan("");
  EXPECT_TRUE(p->step(in).stop);
  in = plant.observe();
  in.time_s += 5.0;
  EXPECT_TRUE(p->step(in).stop);
  EXPECT_EQ(c::RecoveryProcedure::create([] {
              auto k = config();
              k.gain = -1.0;
              return k;
            }())
                .error()
                .code,
            Errc::kInvalidArgument);
}

TEST(Recovery, StepAllocatesNothing) {
  auto p = c::RecoveryProcedure::create(config());
  Plant plant;
  trocar::test::AllocationCounter counter;
  for (int i = 0; i < 1500; ++i) plant.apply(p->step(plant.observe()), 0.02);
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_EQ(p->stage(), Stage::Position);
}

}  // namespace

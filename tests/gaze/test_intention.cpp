// The intention state machine of Gras 2016 §II.A on the simulated 60 Hz eye tracker (jitter,
// vergence offset, 1 % dropped samples): the states of Fig. 2 reached within the timings of
// Table I on scripted sequences over many seeds, the transitions of a random gaze process each
// explained by its ground truth, the hysteresis, bad input, validation and no allocation.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <trocar/core/random.hpp>
#include <trocar/gaze/intention.hpp>
#include <trocar/sim/eye_tracker.hpp>
#include <vector>

#include "alloc_counter.hpp"
#include "session.hpp"

namespace {

using namespace trocar;
using gaze::IntentionState;
using gaze::Transition;
using sim::GazeEvent;
using sim::GazeSegment;

#if defined(TROCAR_SANITIZE) || defined(__SANITIZE_ADDRESS__)
constexpr int kSeeds = 8;
#else
constexpr int kSeeds = 60;
#endif

constexpr double kSlot = 1.0 / 60.0;

gaze::IntentionRecognizer make_fsm() {
  return *gaze::IntentionRecognizer::create();
}

/// A fixation inside the centre circle (a random point within 0.1 of the centre).
Vec2<double> near_centre(Rng& rng) {
  const double a = rng.uniform(0.0, 6.283185307179586), r = 0.1 * std::sqrt(rng.uniform());
  return Vec2<double>(0.5 + r * std::cos(a), 0.5 + r * std::sin(a));
}

/// A fixation on screen outside the centre circle, away from the edges.
Vec2<double> off_centre(Rng& rng) {
  for (;;) {
    const Vec2<double> p(rng.uniform(0.1, 0.9), rng.uniform(0.1, 0.9));
    if ((p - Vec2<double>(0.5, 0.5)).norm() > 0.3) return p;
  }
}

/// Start a session already ON: 1.5 s of fixation near the centre.
std::vector<GazeSegment> activated(Rng& rng) {
  return {{GazeEvent::Fixation, 1.5, near_centre(rng)}};
}

TEST(Intention, ActivatesAfterSevenHundredMillisecondsOfCenterHold) {
  // Looking at the centre from the first sample: the 700 ms window must be covered first.
  for (int seed = 0; seed < kSeeds; ++seed) {
    Rng rng(static_cast<std::uint64_t>(seed));
    auto tracker = test::scripted({{GazeEvent::Fixation, 2.0, near_centre(rng)}}, 100 + seed);
    auto fsm = make_fsm();
    const auto rec = test::run_session(tracker, fsm, 120);
    const double t_on = test::first_time_in(rec, IntentionState::kOn);
    ASSERT_GE(t_on, 0.7 - kSlot) << "seed " << seed;
    EXPECT_LE(t_on, 0.7 + 2 * kSlot) << "seed " << seed;  // two dropped samples at most delay it
    const auto tr = test::transitions(rec);
    ASSERT_EQ(tr.size(), 1u);
    EXPECT_EQ(tr[0].step.transition, Transition::kCenterHold);
  }
}

TEST(Intention, ActivatesJustOverHalfASecondAfterTheGazeReachesTheCentre) {
  // With a history already covering the window, 15 % of 42 samples may still be outside: the
  // switch comes 36 samples (0.583 s) after the gaze enters the circle, at most 0.7 s.
  for (int seed = 0; seed < kSeeds; ++seed) {
    Rng rng(static_cast<std::uint64_t>(seed));
    auto tracker = test::scripted({{GazeEvent::Fixation, 1.5, off_centre(rng)},
                                   {GazeEvent::Saccade, 0.08, near_centre(rng)},
                                   {GazeEvent::Fixation, 2.0, Vec2<double>(0.5, 0.5)}},
                                  200 + seed);
    auto fsm = make_fsm();
    const auto rec = test::run_session(tracker, fsm, 240);
    double t_in = -1.0;
    for (const auto& r : rec)
      if ((r.truth.gaze - Vec2<double>(0.5, 0.5)).norm() < 0.2) {
        t_in = r.truth.timestamp_s;
        break;
      }
    ASSERT_GT(t_in, 1.4);
    const double t_on = test::first_time_in(rec, IntentionState::kOn);
    ASSERT_GT(t_on, 0.0) << "seed " << seed;
    EXPECT_GE(t_on - t_in, 0.55) << "seed " << seed;
    EXPECT_LE(t_on - t_in, 0.7 + kSlot) << "seed " << seed;
  }
}

TEST(Intention, BlinksShorterThanTheNoiseToleranceDoNotPause) {
  // 22 % of 18 samples: a blink of three samples (45 ms) stays under the noisy tolerance.
  for (int seed = 0; seed < kSeeds; ++seed) {
    Rng rng(static_cast<std::uint64_t>(seed));
    std::vector<GazeSegment> s = activated(rng);
    const Vec2<double> p = near_centre(rng);
    for (int k = 0; k < 4; ++k) {
      s.push_back({GazeEvent::Blink, rng.uniform(0.01, 0.045), p});
      s.push_back({GazeEvent::Fixation, rng.uniform(0.4, 0.8), p});
    }
    sim::EyeTrackerConfig cfg;
    cfg.missing_probability = 0.0;  // a dropped sample would raise the fraction of the rest
    auto tracker = test::scripted(s, 300 + seed, cfg);
    auto fsm = make_fsm();
    const auto rec = test::run_session(tracker, fsm, 60 * 6);
    const double t_on = test::first_time_in(rec, IntentionState::kOn);
    ASSERT_GT(t_on, 0.0);
    EXPECT_LT(test::first_time_in(rec, IntentionState::kPaused), 0.0) << "seed " << seed;
    EXPECT_LT(test::first_time_in(rec, IntentionState::kOff, t_on), 0.0) << "seed " << seed;
  }
}

TEST(Intention, ANormalBlinkPausesAndResumesWithinTheNoisyTimer) {
  for (int seed = 0; seed < kSeeds; ++seed) {
    Rng rng(static_cast<std::uint64_t>(seed));
    std::vector<GazeSegment> s = activated(rng);
    const Vec2<double> p = near_centre(rng);
    const double blink = rng.uniform(0.12, 0.18);
    s.push_back({GazeEvent::Blink, blink, p});
    s.push_back({GazeEvent::Fixation, 1.0, p});
    // Without dropped samples: three drops within 300 ms (about once a minute at 1 %) fail the
    // missing check and would add an OFF and a re-activation to the sequence under test.
    sim::EyeTrackerConfig cfg;
    cfg.missing_probability = 0.0;
    auto tracker = test::scripted(s, 400 + seed, cfg);
    auto fsm = make_fsm();
    const auto rec = test::run_session(tracker, fsm, 60 * 3);
    const auto tr = test::transitions(rec);
    ASSERT_EQ(tr.size(), 3u) << "seed " << seed;  // ON, PAUSED, ON
    EXPECT_EQ(tr[1].step.transition, Transition::kNoisy);
    EXPECT_EQ(tr[2].step.transition, Transition::kResumed);
    // It pauses once more than 22 % of 300 ms (4 samples) are blind, within the blink.
    EXPECT_GE(tr[1].truth.timestamp_s, 1.5 + 3 * kSlot);
    EXPECT_LE(tr[1].truth.timestamp_s, 1.5 + 5 * kSlot);
    // And resumes before the 500 ms timer: the blind samples drop under 22 % of the window.
    const double paused = tr[2].truth.timestamp_s - tr[1].truth.timestamp_s;
    EXPECT_LT(paused, 0.5);
    EXPECT_LE(tr[2].truth.timestamp_s, 1.5 + blink + 0.3 - 3 * kSlot + kSlot);
  }
}

TEST(Intention, LostEyesPauseThenTurnOffWhenTheNoisyTimerExpires) {
  for (int seed = 0; seed < kSeeds; ++seed) {
    Rng rng(static_cast<std::uint64_t>(seed));
    std::vector<GazeSegment> s = activated(rng);
    s.push_back({GazeEvent::Blink, rng.uniform(0.9, 1.5), near_centre(rng)});
    auto tracker = test::scripted(s, 500 + seed);
    auto fsm = make_fsm();
    const auto rec = test::run_session(tracker, fsm, 60 * 3);
    const auto tr = test::transitions(rec);
    ASSERT_GE(tr.size(), 3u) << "seed " << seed;
    EXPECT_EQ(tr[1].step.transition, Transition::kNoisy);
    EXPECT_EQ(tr[2].step.transition, Transition::kPauseExpired);
    EXPECT_EQ(tr[2].step.state, IntentionState::kOff);
    EXPECT_NEAR(tr[2].truth.timestamp_s - tr[1].truth.timestamp_s, 0.5, kSlot + 1e-9);
  }
}

TEST(Intention, ALookAwayPausesThenTurnsOffAfterThreeHundredMilliseconds) {
  for (int seed = 0; seed < kSeeds; ++seed) {
    Rng rng(static_cast<std::uint64_t>(seed));
    std::vector<GazeSegment> s = activated(rng);
    // Off any edge, 0.15-0.6 of the screen beyond it.
    const double d = rng.uniform(0.15, 0.6), along = rng.uniform(0.0, 1.0);
    const Vec2<double> away[4] = {{-d, along}, {1 + d, along}, {along, -d}, {along, 1 + d}};
    s.push_back({GazeEvent::LookAway, 2.0, away[rng.below(4)]});
    auto tracker = test::scripted(s, 600 + seed);
    auto fsm = make_fsm();
    const auto rec = test::run_session(tracker, fsm, 60 * 4);
    const auto tr = test::transitions(rec);
    ASSERT_EQ(tr.size(), 3u) << "seed " << seed;
    EXPECT_EQ(tr[1].step.transition, Transition::kOut);
    EXPECT_EQ(tr[2].step.transition, Transition::kPauseExpired);
    // The out check fails once more than 90 % of 300 ms (17 of 18 samples) are outside.
    EXPECT_GE(tr[1].truth.timestamp_s - 1.5, 15 * kSlot - 1e-9);
    EXPECT_LE(tr[1].truth.timestamp_s - 1.5, 0.3 + kSlot);
    EXPECT_NEAR(tr[2].truth.timestamp_s - tr[1].truth.timestamp_s, 0.3, kSlot + 1e-9);
  }
}

TEST(Intention, ALostConnectionTurnsOffWithoutPausing) {
  for (int seed = 0; seed < kSeeds; ++seed) {
    Rng rng(static_cast<std::uint64_t>(seed));
    std::vector<GazeSegment> s = activated(rng);
    s.push_back({GazeEvent::ConnectionLost, rng.uniform(0.1, 0.5), near_centre(rng)});
    auto tracker = test::scripted(s, 700 + seed);
    auto fsm = make_fsm();
    const auto rec = test::run_session(tracker, fsm, 60 * 3);
    const auto tr = test::transitions(rec);
    ASSERT_GE(tr.size(), 2u);
    EXPECT_EQ(tr[1].step.previous, IntentionState::kOn);
    EXPECT_EQ(tr[1].step.state, IntentionState::kOff);
    EXPECT_EQ(tr[1].step.transition, Transition::kMissing);
    EXPECT_NEAR(tr[1].truth.timestamp_s, 1.5, 1e-9);  // the first silent cycle
    EXPECT_LT(test::first_time_in(rec, IntentionState::kPaused), 0.0);
  }
}

TEST(Intention, ManyDroppedSamplesTurnOffWithoutPausing) {
  // The link stays up but a third of the samples never arrive: fewer than 85 % of the expected.
  sim::EyeTrackerConfig cfg;
  int off = 0;
  for (int seed = 0; seed < kSeeds; ++seed) {
    auto fsm = make_fsm();
    cfg.missing_probability = 0.0;
    auto tracker = test::scripted({{GazeEvent::Fixation, 1.5, Vec2<double>(0.5, 0.5)}}, 800 + seed, cfg);
    auto rec = test::run_session(tracker, fsm, 90);
    ASSERT_EQ(fsm.state(), IntentionState::kOn);
    cfg.missing_probability = 0.33;
    auto lossy = test::scripted({{GazeEvent::Fixation, 2.0, Vec2<double>(0.5, 0.5)}}, 900 + seed, cfg);
    (void)lossy.next_slot();
    for (int i = 0; i < 90; ++i) (void)lossy.next_slot();  // its timeline after the first 1.5 s
    rec = test::run_session(lossy, fsm, 120);
    const auto tr = test::transitions(rec);
    ASSERT_FALSE(tr.empty()) << "seed " << seed;
    EXPECT_EQ(tr[0].step.transition, Transition::kMissing);
    EXPECT_EQ(tr[0].step.state, IntentionState::kOff);
    off += tr[0].step.state == IntentionState::kOff;
  }
  EXPECT_EQ(off, kSeeds);
}

TEST(Intention, TheScreenMarginIsAHysteresis) {
  sim::EyeTrackerConfig cfg;
  cfg.jitter = 0.002;
  cfg.missing_probability = 0.0;  // as above: no missing-check OFF in the sequence under test
  for (int seed = 0; seed < kSeeds; ++seed) {
    Rng rng(static_cast<std::uint64_t>(seed));
    // ON, then a gaze inside the 5 % margin beyond the right edge: still ON.
    {
      std::vector<GazeSegment> s = activated(rng);
      s.push_back({GazeEvent::Fixation, 1.0, Vec2<double>(1.03, rng.uniform(0.2, 0.8))});
      auto tracker = test::scripted(s, 1000 + seed, cfg);
      auto fsm = make_fsm();
      const auto rec = test::run_session(tracker, fsm, 150);
      EXPECT_EQ(test::transitions(rec).size(), 1u) << "seed " << seed;
      EXPECT_EQ(fsm.state(), IntentionState::kOn);
    }
    // Paused by a look-away, a return into the margin does not resume (the bare screen counts),
    // a return onto the screen does.
    for (const double x : {1.03, 0.9}) {
      std::vector<GazeSegment> s = activated(rng);
      s.push_back({GazeEvent::LookAway, 0.32, Vec2<double>(1.4, 0.5)});
      s.push_back({GazeEvent::Fixation, 1.0, Vec2<double>(x, 0.5)});
      auto tracker = test::scripted(s, 1100 + seed, cfg);
      auto fsm = make_fsm();
      const auto rec = test::run_session(tracker, fsm, 180);
      const auto tr = test::transitions(rec);
      ASSERT_GE(tr.size(), 3u) << "seed " << seed << " x " << x;
      EXPECT_EQ(tr[1].step.transition, Transition::kOut);
      EXPECT_EQ(tr[2].step.transition, x > 1.0 ? Transition::kPauseExpired : Transition::kResumed) << x;
    }
  }
}

TEST(Intention, EveryTransitionOfARandomGazeIsExplainedByTheTruth) {
  // Ten-minute sessions of the tracker's random process (fixations, saccades, blinks, one-eye
  // drop-outs, look-aways, connection losses) against its ground truth.
  // Full length under the sanitizers too: shorter sessions may see no missing-data transition at all
  // (about one a minute with the simulator's 1 % drops), and the whole run costs a few seconds.
  const int sessions = 10, slots = 60 * 600;
  int counts[8] = {};
  for (int seed = 0; seed < sessions; ++seed) {
    sim::EyeTrackerConfig cfg;
    cfg.p_look_away = 0.1;
    auto tracker = *sim::EyeTracker::create(cfg, 2000 + seed);
    auto fsm = make_fsm();
    const auto rec = test::run_session(tracker, fsm, slots);
    double on_since = -1.0, paused_at = -1.0;
    for (std::size_t i = 0; i < rec.size(); ++i) {
      const auto& r = rec[i];
      const double t = r.truth.timestamp_s;
      // Over the last 300 ms of truth:
      int blind = 0, off_screen = 0, far_off = 0, missing = 0, n = 0;
      bool link_down = false;
      for (std::size_t j = i + 1; j-- > 0 && rec[j].truth.timestamp_s > t - 0.3;) {
        const auto& q = rec[j].truth;
        ++n;
        missing += q.missing;
        blind += !q.missing && !q.left_valid && !q.right_valid;
        const bool seen = !q.missing && (q.left_valid || q.right_valid);
        off_screen += seen && !q.on_screen;
        far_off += seen && ((q.gaze.array() < -0.07).any() || (q.gaze.array() > 1.07).any());
        link_down = link_down || !rec[j].connected;
      }
      if (r.step.changed()) ++counts[static_cast<int>(r.step.transition)];
      switch (r.step.transition) {
        case Transition::kCenterHold: {
          // At least 85 % of the samples of the last 700 ms were near the centre.
          int in = 0, seen = 0;
          for (std::size_t j = i + 1; j-- > 0 && rec[j].truth.timestamp_s > t - 0.7 + 1e-9;) {
            const auto& q = rec[j].truth;
            if (q.missing) continue;
            ++seen;
            in += (q.left_valid || q.right_valid) && (q.gaze - Vec2<double>(0.5, 0.5)).norm() < 0.2 + 0.02;
          }
          EXPECT_GE(in, 0.85 * seen - 1.0) << "t " << t;
          on_since = t;
          break;
        }
        case Transition::kNoisy:
          EXPECT_GE(blind, 4) << "t " << t;  // more than 22 % of about 18
          paused_at = t;
          break;
        case Transition::kOut:
          // more than 90 % of the samples with a gaze (one sample of slack for the margin)
          EXPECT_GT(off_screen, 0.9 * (n - missing - blind) - 1.5) << "t " << t;
          paused_at = t;
          break;
        case Transition::kMissing:
          EXPECT_TRUE(link_down || missing >= 3) << "t " << t;
          break;
        case Transition::kPauseExpired: {
          EXPECT_GT(paused_at, 0.0);
          EXPECT_LE(t - paused_at, 0.5 + kSlot);
          break;
        }
        case Transition::kResumed:
          on_since = t;
          break;
        default:
          break;
      }
      // Safety: never ON while the link is down, nor after 0.3 s of gaze off the screen.
      if (!r.connected) {
        EXPECT_NE(r.step.state, IntentionState::kOn) << "t " << t;
      }
      if (r.step.state == IntentionState::kOn && far_off >= 18)
        ADD_FAILURE() << "ON after 300 ms off the screen at t " << t;
    }
    (void)on_since;
  }
  // The sessions went through every transition of Fig. 1.
  for (Transition t : {Transition::kCenterHold, Transition::kMissing, Transition::kNoisy, Transition::kOut,
                       Transition::kResumed, Transition::kPauseExpired})
    EXPECT_GT(counts[static_cast<int>(t)], 0) << gaze::to_string(t);
}

TEST(Intention, BadSamplesAreRefusedOrCountedAsBlind) {
  auto fsm = make_fsm();
  hw::GazeSample s;
  s.left = {true, 0.5, 0.5};
  s.right = {true, 0.5, 0.5};
  for (int i = 0; i < 60; ++i) {
    s.timestamp_s = i * kSlot;
    ASSERT_FALSE(fsm.update(s).sample_rejected);
  }
  ASSERT_EQ(fsm.state(), IntentionState::kOn);
  // Out of order, repeated and non-finite timestamps are refused.
  s.timestamp_s = 0.5;
  EXPECT_TRUE(fsm.update(s).sample_rejected);
  s.timestamp_s = 59 * kSlot;
  EXPECT_TRUE(fsm.update(s).sample_rejected);
  s.timestamp_s = std::numeric_limits<double>::quiet_NaN();
  EXPECT_TRUE(fsm.update(s).sample_rejected);
  // NaN and infinite coordinates make an eye invisible: the noisy check pauses, no NaN gaze.
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  gaze::IntentionStep last;
  for (int i = 60; i < 80; ++i) {
    s.timestamp_s = i * kSlot;
    s.left = {true, nan, 0.5};
    s.right = {true, 0.5, inf};
    last = fsm.update(s);
    EXPECT_TRUE(last.gaze.allFinite());
    EXPECT_TRUE(std::isfinite(last.checks.noisy_fraction));
  }
  EXPECT_EQ(last.state, IntentionState::kPaused);
  EXPECT_EQ(fsm.last_transition(), Transition::kNoisy);
  // A clock that goes back is taken as the last time.
  const auto back = fsm.check(0.0, true);
  EXPECT_NEAR(back.time_s, 79 * kSlot, 1e-12);
  EXPECT_FALSE(fsm.check(nan, true).time_s != back.time_s);
}

TEST(Intention, TheReportedGazeFollowsTheNewestFixationAcrossASaccade) {
  auto fsm = make_fsm();
  Rng rng(8);
  hw::GazeSample s;
  gaze::IntentionStep st;
  for (int i = 0; i < 120; ++i) {
    const double x = i < 60 ? 0.2 : 0.8;  // a jump of 0.6 at sample 60
    s.timestamp_s = i * kSlot;
    s.left = {true, x + 0.003 * rng.normal(), 0.5 + 0.003 * rng.normal()};
    s.right = {true, x + 0.003 * rng.normal(), 0.5 + 0.003 * rng.normal()};
    st = fsm.update(s);
    ASSERT_TRUE(st.has_gaze);
    // Never a blend of the two fixations; the mean of up to 6 samples of jitter 0.003 / sqrt(2).
    ASSERT_NEAR(st.gaze.x(), x, 0.01) << "sample " << i;
  }
  // Blind samples leave the last visible gaze, until the window holds none.
  s.left.valid = s.right.valid = false;
  s.timestamp_s = 120 * kSlot;
  EXPECT_TRUE(fsm.update(s).has_gaze);
  for (int i = 121; i < 130; ++i) {
    s.timestamp_s = i * kSlot;
    st = fsm.update(s);
  }
  EXPECT_FALSE(st.has_gaze);
}

TEST(Intention, ConfigIsValidated) {
  EXPECT_TRUE(gaze::IntentionRecognizer::create());
  const auto bad = [](auto mutate) {
    gaze::IntentionConfig c;
    mutate(c);
    const auto r = gaze::IntentionRecognizer::create(c);
    return !r && r.code() == Errc::kInvalidArgument;
  };
  EXPECT_TRUE(bad([](auto& c) { c.rate_hz = 0; }));
  EXPECT_TRUE(bad([](auto& c) { c.rate_hz = std::numeric_limits<double>::quiet_NaN(); }));
  EXPECT_TRUE(bad([](auto& c) { c.rate_hz = 500; }));  // 1500 samples in 3 s: over the capacity
  EXPECT_TRUE(bad([](auto& c) { c.buffer_s = -1; }));
  EXPECT_TRUE(bad([](auto& c) { c.center_radius = 0; }));
  EXPECT_TRUE(bad([](auto& c) { c.center_radius = 0.9; }));
  EXPECT_TRUE(bad([](auto& c) { c.center_hold.tolerance = 1.5; }));
  EXPECT_TRUE(bad([](auto& c) { c.noisy.tolerance = -0.1; }));
  EXPECT_TRUE(bad([](auto& c) { c.out.sequence_s = 4.0; }));        // longer than the buffer
  EXPECT_TRUE(bad([](auto& c) { c.missing.sequence_s = 0.001; }));  // under one sample
  EXPECT_TRUE(bad([](auto& c) { c.out_margin = 0.5; }));
  EXPECT_TRUE(bad([](auto& c) { c.noisy_pause_s = 0; }));
  EXPECT_TRUE(bad([](auto& c) { c.out_pause_s = std::numeric_limits<double>::infinity(); }));
  EXPECT_TRUE(bad([](auto& c) { c.gaze_window_s = 0; }));
  EXPECT_TRUE(bad([](auto& c) { c.gaze_cluster = 0; }));
  // Table I's values are the defaults.
  const gaze::IntentionConfig d;
  EXPECT_EQ(d.center_hold.tolerance, 0.15);
  EXPECT_EQ(d.center_hold.sequence_s, 0.7);
  EXPECT_EQ(d.missing.tolerance, 0.15);
  EXPECT_EQ(d.noisy.tolerance, 0.22);
  EXPECT_EQ(d.out.tolerance, 0.90);
  EXPECT_EQ(d.out_margin, 0.05);
  EXPECT_EQ(d.noisy_pause_s, 0.5);
  EXPECT_EQ(d.out_pause_s, 0.3);
}

TEST(Intention, UpdateAndCheckAllocateNothingAndTheBufferKeepsThreeSeconds) {
  sim::EyeTrackerConfig cfg;
  auto tracker = *sim::EyeTracker::create(cfg, 77);
  auto fsm = make_fsm();
  for (int i = 0; i < 600; ++i) {  // warm-up
    const auto slot = tracker.next_slot();
    if (slot.sample) (void)fsm.update(*slot.sample);
    (void)fsm.check(slot.truth.timestamp_s, true);
  }
  std::size_t max_buffered = 0;
  test::AllocationCounter counter;
  for (int i = 0; i < 20000; ++i) {
    const auto slot = tracker.next_slot();
    if (slot.sample) (void)fsm.update(*slot.sample);
    (void)fsm.check(slot.truth.timestamp_s, tracker.connected());
    max_buffered = std::max(max_buffered, fsm.buffered());
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_LE(max_buffered, 181u);  // 3 s at 60 Hz
  EXPECT_GE(max_buffered, 170u);
}

}  // namespace

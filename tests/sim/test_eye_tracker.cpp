// The simulated eye tracker: 60 Hz slots, blinks of about 150 ms with both eyes lost, one-eye
// drop-outs, look-aways off the screen, missing samples never delivered, fixation jitter with the
// configured spread, clock-driven poll(), scripts, determinism by seed, and no allocation in poll().
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <trocar/sim/eye_tracker.hpp>
#include <vector>

#include "alloc_counter.hpp"
#include "devices.hpp"

namespace {

using namespace trocar;
using sim::GazeEvent;

std::vector<sim::GazeSlot> run(sim::EyeTracker& t, int n) {
  std::vector<sim::GazeSlot> out;
  out.reserve(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) out.push_back(t.next_slot());
  return out;
}

/// Lengths (in slots) of the maximal runs of consecutive slots whose truth has event e.
std::vector<int> runs_of(const std::vector<sim::GazeSlot>& slots, GazeEvent e) {
  std::vector<int> runs;
  int len = 0;
  for (const sim::GazeSlot& s : slots) {
    if (s.truth.event == e) {
      ++len;
    } else if (len > 0) {
      runs.push_back(len);
      len = 0;
    }
  }
  return runs;  // a run still open at the end is left out
}

TEST(SimEyeTracker, RandomProcessHasTheDocumentedStatistics) {
  const sim::EyeTrackerConfig cfg;
  auto tracker = sim::EyeTracker::create(cfg, 2024);
  ASSERT_TRUE(tracker);
  EXPECT_EQ(tracker->rate_hz(), 60.0);
  const int n = 60 * 60 * 10;  // ten minutes
  const std::vector<sim::GazeSlot> slots = run(*tracker, n);

  std::map<GazeEvent, int> count;
  int delivered = 0, one_eye = 0, off_screen_valid = 0, missing = 0;
  for (int i = 0; i < n; ++i) {
    const sim::GazeSlot& s = slots[static_cast<std::size_t>(i)];
    // 60 Hz: slot i is at i / 60 s.
    ASSERT_NEAR(s.truth.timestamp_s, i / 60.0, 1e-9);
    ASSERT_EQ(s.truth.index, static_cast<std::uint64_t>(i));
    ++count[s.truth.event];
    ASSERT_EQ(s.sample.has_value(), !s.truth.missing);
    if (!s.sample) {
      ++missing;
      continue;
    }
    ++delivered;
    const hw::GazeSample& g = *s.sample;
    ASSERT_EQ(g.timestamp_s, s.truth.timestamp_s);
    ASSERT_EQ(g.left.valid, s.truth.left_valid);
    ASSERT_EQ(g.right.valid, s.truth.right_valid);
    ASSERT_TRUE(std::isfinite(g.left.x) && std::isfinite(g.left.y) && std::isfinite(g.right.x) &&
                std::isfinite(g.right.y));
    if (s.truth.event == GazeEvent::Blink) {
      ASSERT_FALSE(g.left.valid || g.right.valid);
    }
    if (s.truth.event == GazeEvent::LeftEyeLost) {
      ASSERT_TRUE(!g.left.valid && g.right.valid);
    }
    if (s.truth.event == GazeEvent::RightEyeLost) {
      ASSERT_TRUE(g.left.valid && !g.right.valid);
    }
    if (g.left.valid != g.right.valid) ++one_eye;
    if (s.truth.event == GazeEvent::LookAway) {
      ASSERT_FALSE(s.truth.on_screen);
      ASSERT_TRUE(g.left.valid && g.right.valid);
      const double x = 0.5 * (g.left.x + g.right.x), y = 0.5 * (g.left.y + g.right.y);
      ASSERT_TRUE(x < 0.0 || x > 1.0 || y < 0.0 || y > 1.0);
      ++off_screen_valid;
    }
    if (s.truth.event == GazeEvent::Fixation) {
      ASSERT_TRUE(s.truth.on_screen);
    }
  }
  EXPECT_EQ(static_cast<std::uint64_t>(missing), tracker->missing_count());
  EXPECT_EQ(delivered + missing, n);
  // Every kind of event happens.
  for (GazeEvent e : {GazeEvent::Fixation, GazeEvent::Saccade, GazeEvent::Blink, GazeEvent::LeftEyeLost,
                      GazeEvent::RightEyeLost, GazeEvent::LookAway, GazeEvent::ConnectionLost})
    EXPECT_GT(count[e], 20) << sim::to_string(e);
  EXPECT_GT(one_eye, 500);
  EXPECT_GT(off_screen_valid, 500);
  // Missing samples: the independent 1 % plus every connection-loss slot.
  const double expected_missing =
      cfg.missing_probability * (n - count[GazeEvent::ConnectionLost]) + count[GazeEvent::ConnectionLost];
  EXPECT_NEAR(missing, expected_missing, 4.0 * std::sqrt(cfg.missing_probability * n) + 1.0);

  // Blinks: both eyes lost for 120-180 ms (mean 150 ms), resolved to one 60 Hz slot.
  const std::vector<int> blinks = runs_of(slots, GazeEvent::Blink);
  ASSERT_GT(blinks.size(), 100u);
  double mean = 0.0;
  for (int len : blinks) {
    const double d = len / 60.0;
    EXPECT_GE(d, cfg.blink_min_s - 1.0 / 60.0 - 1e-9);
    EXPECT_LE(d, cfg.blink_max_s + 1.0 / 60.0 + 1e-9);
    mean += d;
  }
  mean /= static_cast<double>(blinks.size());
  EXPECT_NEAR(mean, 0.15, 0.01);
  std::printf("10 min at 60 Hz: %zu blinks, mean %.1f ms; %d one-eye samples; %d missing (%.2f %%)\n",
              blinks.size(), 1e3 * mean, one_eye, missing, 100.0 * missing / n);

  // Saccades are short (base 20 ms + 100 ms per screen width).
  for (int len : runs_of(slots, GazeEvent::Saccade)) EXPECT_LE(len / 60.0, 0.02 + 0.1 * 2.5 + 1.0 / 60.0);
}

TEST(SimEyeTracker, FixationJitterHasTheConfiguredSpread) {
  sim::EyeTrackerConfig cfg;
  cfg.jitter = 0.004;
  cfg.vergence_offset = 0.01;
  auto tracker = sim::EyeTracker::create(cfg, 3);
  ASSERT_TRUE(tracker);
  const std::vector<sim::GazeSlot> slots = run(*tracker, 36000);
  double sum = 0.0, sum2 = 0.0;
  int n = 0;
  for (const sim::GazeSlot& s : slots) {
    if (!s.sample || s.truth.event != GazeEvent::Fixation) continue;
    const double e = s.sample->left.x - (s.truth.gaze.x() - cfg.vergence_offset);
    const double f = s.sample->right.y - s.truth.gaze.y();
    sum += e + f;
    sum2 += e * e + f * f;
    n += 2;
  }
  ASSERT_GT(n, 20000);
  EXPECT_NEAR(sum / n, 0.0, 1e-4);
  EXPECT_NEAR(std::sqrt(sum2 / n), cfg.jitter, 0.05 * cfg.jitter);
}

TEST(SimEyeTracker, DeterministicBySeed) {
  const sim::EyeTrackerConfig cfg;
  auto a = sim::EyeTracker::create(cfg, 99);
  auto b = sim::EyeTracker::create(cfg, 99);
  auto c = sim::EyeTracker::create(cfg, 100);
  ASSERT_TRUE(a && b && c);
  bool differs = false;
  for (int i = 0; i < 20000; ++i) {
    const sim::GazeSlot sa = a->next_slot(), sb = b->next_slot(), sc = c->next_slot();
    ASSERT_EQ(sa.truth.event, sb.truth.event);
    ASSERT_EQ(sa.sample.has_value(), sb.sample.has_value());
    if (sa.sample) {
      ASSERT_EQ(sa.sample->left.x, sb.sample->left.x);
      ASSERT_EQ(sa.sample->right.y, sb.sample->right.y);
      ASSERT_EQ(sa.sample->left.valid, sb.sample->left.valid);
    }
    differs |= sa.truth.event != sc.truth.event;
  }
  EXPECT_TRUE(differs);
}

TEST(SimEyeTracker, PollFollowsTheClockAndSkipsMissingSamples) {
  sim::EyeTrackerConfig cfg;
  cfg.missing_probability = 0.05;
  auto tracker = sim::EyeTracker::create(cfg, 8);
  ASSERT_TRUE(tracker);
  sim::EyeTracker& t = *tracker;
  // Slot 0 is due at t = 0.
  int got = t.poll() ? 1 : 0;
  ASSERT_EQ(t.slots(), 1u);
  double last = -1.0;
  for (int frame = 0; frame < 3000; ++frame) {  // a 50 Hz consumer for 60 s
    t.advance(0.02);
    while (auto s = t.poll()) {
      ASSERT_GT(s->timestamp_s, last);
      ASSERT_LE(s->timestamp_s, t.now() + 1e-9);
      EXPECT_EQ(t.last_truth().timestamp_s, s->timestamp_s);
      last = s->timestamp_s;
      ++got;
    }
    // Every slot up to now has been produced, none beyond.
    ASSERT_GT(t.next_timestamp(), t.now() - 1e-9);
  }
  EXPECT_EQ(static_cast<std::uint64_t>(got) + t.missing_count(), t.slots());
  EXPECT_NEAR(static_cast<double>(t.slots()), 60.0 * 60.0 + 1.0, 1.0);
  EXPECT_GT(t.missing_count(), 100u);
  EXPECT_FALSE(t.poll());  // nothing more until the clock moves
}

TEST(SimEyeTracker, ScriptIsPlayedThenHeld) {
  const sim::EyeTrackerConfig cfg = test::exact_tracker_config();
  const std::vector<sim::GazeSegment> script = {
      {GazeEvent::Fixation, 1.0, {0.5, 0.5}},  // centre hold
      {GazeEvent::Blink, 0.15, {0.0, 0.0}},    // target ignored
      {GazeEvent::Saccade, 0.05, {0.8, 0.3}},       {GazeEvent::Fixation, 0.5, {0.8, 0.3}},
      {GazeEvent::RightEyeLost, 0.2, {0.0, 0.0}},   {GazeEvent::LookAway, 1.0, {1.4, 0.5}},
      {GazeEvent::ConnectionLost, 0.3, {0.0, 0.0}}, {GazeEvent::Fixation, 0.5, {0.2, 0.7}},
  };
  auto tracker = sim::EyeTracker::create(cfg, script, sim::ScriptEnd::Hold, 1);
  ASSERT_TRUE(tracker);
  const std::vector<sim::GazeSlot> slots = run(*tracker, 60 * 10);
  auto at = [&](double t) -> const sim::GazeSlot& {
    return slots[static_cast<std::size_t>(std::lround(t * 60.0))];
  };
  EXPECT_EQ(at(0.5).truth.event, GazeEvent::Fixation);
  EXPECT_EQ(at(0.5).sample->left.x, 0.5);
  EXPECT_EQ(at(1.1).truth.event, GazeEvent::Blink);
  EXPECT_FALSE(at(1.1).sample->left.valid || at(1.1).sample->right.valid);
  EXPECT_EQ(at(1.18).truth.event, GazeEvent::Saccade);
  EXPECT_EQ(at(1.5).truth.event, GazeEvent::Fixation);
  EXPECT_NEAR(at(1.5).sample->right.x, 0.8, 1e-12);
  EXPECT_EQ(at(1.8).truth.event, GazeEvent::RightEyeLost);
  EXPECT_TRUE(at(1.8).sample->left.valid && !at(1.8).sample->right.valid);
  EXPECT_EQ(at(2.5).truth.event, GazeEvent::LookAway);
  EXPECT_NEAR(at(2.5).sample->left.x, 1.4, 1e-12);
  EXPECT_EQ(at(3.1).truth.event, GazeEvent::ConnectionLost);
  EXPECT_FALSE(at(3.1).sample.has_value());
  EXPECT_EQ(at(3.4).truth.event, GazeEvent::Fixation);
  EXPECT_NEAR(at(3.4).sample->left.y, 0.7, 1e-12);
  // Held after the script.
  for (double t : {4.0, 6.0, 9.9}) {
    EXPECT_EQ(at(t).truth.event, GazeEvent::Fixation);
    EXPECT_NEAR(at(t).truth.gaze.x(), 0.2, 1e-12);
  }
  // The blink lasts 0.15 s: 9 slots at 60 Hz.
  const std::vector<int> blinks = runs_of(slots, GazeEvent::Blink);
  ASSERT_EQ(blinks.size(), 1u);
  EXPECT_NEAR(blinks[0], 9, 1);
}

TEST(SimEyeTracker, ScriptThenRandomContinues) {
  auto tracker = sim::EyeTracker::create(sim::EyeTrackerConfig{}, {{GazeEvent::Fixation, 0.5, {0.5, 0.5}}},
                                         sim::ScriptEnd::Random, 4);
  ASSERT_TRUE(tracker);
  const std::vector<sim::GazeSlot> slots = run(*tracker, 60 * 60);
  EXPECT_EQ(slots[10].truth.event, GazeEvent::Fixation);
  EXPECT_FALSE(runs_of(slots, GazeEvent::Saccade).empty());
  EXPECT_FALSE(runs_of(slots, GazeEvent::Blink).empty());
}

// After a large advance() poll() must not walk every slot skipped: the slots older than the
// buffer (max_backlog) are dropped in one jump, so poll() produces at most max_backlog slots and
// the first sample it returns is recent. (It used to return the sample at t = 0 first and then
// work through an hour of slots one by one.)
TEST(SimEyeTracker, PollAfterALargeAdvanceIsBoundedByTheBacklog) {
  sim::EyeTrackerConfig cfg;
  cfg.max_backlog = 30;
  auto tracker = sim::EyeTracker::create(cfg, 21);
  ASSERT_TRUE(tracker);
  sim::EyeTracker& t = *tracker;
  for (int i = 0; i < 60; ++i) {  // one second of normal use
    t.advance(1.0 / 60.0);
    while (t.poll()) {
    }
  }
  const std::uint64_t before = t.slots();
  t.advance(3600.0);  // an hour without polling
  const auto first = t.poll();
  // Slots due: all up to floor(now * 60); the last 30 are kept.
  const std::uint64_t due = static_cast<std::uint64_t>(std::floor(t.now() * 60.0 + 1e-6)) + 1;
  EXPECT_EQ(t.skipped_count(), due - 30 - before);
  int delivered = first ? 1 : 0;
  double last = first ? first->timestamp_s : 0.0;
  if (first) {
    EXPECT_GE(first->timestamp_s, t.now() - 30.0 / 60.0 - 1e-9);
    EXPECT_LE(first->timestamp_s, t.now() + 1e-9);
  }
  while (auto s = t.poll()) {
    ASSERT_GT(s->timestamp_s, last);
    last = s->timestamp_s;
    ++delivered;
  }
  EXPECT_LE(delivered, 30);
  EXPECT_GE(delivered, 20);  // a few may be missing or in a blink / connection loss
  EXPECT_EQ(t.slots(), due);
  EXPECT_EQ(t.slots() - t.skipped_count() - before, 30u);  // only the buffered slots were produced
  // Afterwards the random process carries on normally, one slot per period.
  int more = 0;
  for (int i = 0; i < 600; ++i) {
    t.advance(1.0 / 60.0);
    while (auto s = t.poll()) {
      ASSERT_GT(s->timestamp_s, last);
      ASSERT_TRUE(std::isfinite(s->left.x) && std::isfinite(s->right.y));
      last = s->timestamp_s;
      ++more;
    }
  }
  EXPECT_GT(more, 500);
  EXPECT_EQ(t.skipped_count(), due - 30 - before);  // no more skipping while polled in time
  // An absurd advance does not overflow the slot index or loop for ever.
  t.advance(1e300);
  (void)t.poll();
  EXPECT_GT(t.skipped_count(), 0u);
}

// A script is followed through a skip: the segments passed over are consumed, the held point is
// the script's last one.
TEST(SimEyeTracker, SkippingThroughAScriptKeepsItsTimeline) {
  sim::EyeTrackerConfig cfg = test::exact_tracker_config();
  cfg.max_backlog = 6;
  const std::vector<sim::GazeSegment> script = {{GazeEvent::Fixation, 1.0, {0.2, 0.2}},
                                                {GazeEvent::Saccade, 0.1, {0.8, 0.6}},
                                                {GazeEvent::Fixation, 1.0, {0.8, 0.6}},
                                                {GazeEvent::Fixation, 1.0, {0.3, 0.9}}};
  auto tracker = sim::EyeTracker::create(cfg, script, sim::ScriptEnd::Hold, 3);
  ASSERT_TRUE(tracker);
  sim::EyeTracker& t = *tracker;
  t.advance(1.6);  // inside the second fixation
  const auto s = t.poll();
  ASSERT_TRUE(s);
  EXPECT_GE(s->timestamp_s, 1.6 - 6.0 / 60.0 - 1e-9);
  EXPECT_EQ(t.last_truth().event, GazeEvent::Fixation);
  EXPECT_NEAR(s->left.x, 0.8, 1e-12);
  EXPECT_NEAR(s->left.y, 0.6, 1e-12);
  t.advance(1000.0);  // far past the end of the script: held
  const auto h = t.poll();
  ASSERT_TRUE(h);
  EXPECT_NEAR(h->left.x, 0.3, 1e-12);
  EXPECT_NEAR(h->left.y, 0.9, 1e-12);
  EXPECT_EQ(t.current_event(), GazeEvent::Fixation);
}

// Hold with an empty script has no point to hold: refused at construction (it used to fall back
// silently to the random process).
TEST(SimEyeTracker, HoldWithAnEmptyScriptIsAnError) {
  const auto r = sim::EyeTracker::create(sim::EyeTrackerConfig{}, {}, sim::ScriptEnd::Hold, 1);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.code(), Errc::kInvalidArgument);
  EXPECT_TRUE(sim::EyeTracker::create(sim::EyeTrackerConfig{}, {}, sim::ScriptEnd::Random, 1));
  sim::EyeTrackerConfig bad;
  bad.max_backlog = 0;
  EXPECT_EQ(sim::EyeTracker::create(bad, 1).code(), Errc::kInvalidArgument);
}

TEST(SimEyeTracker, PollAllocatesNothing) {
  auto tracker = sim::EyeTracker::create(sim::EyeTrackerConfig{}, 12);
  ASSERT_TRUE(tracker);
  double sink = 0.0;
  test::AllocationCounter counter;
  for (int i = 0; i < 20000; ++i) {
    tracker->advance(1.0 / 60.0);
    while (auto s = tracker->poll()) sink += s->left.x + s->right.y;
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_TRUE(std::isfinite(sink));
}

}  // namespace

// Test helpers for the gaze module: run a simulated eye tracker through the intention state
// machine slot by slot (60 Hz), recording the state, the transition and the ground truth.
#pragma once

#include <cstdint>
#include <trocar/gaze/intention.hpp>
#include <trocar/sim/eye_tracker.hpp>
#include <vector>

namespace trocar::test {

/// One slot of a session: ground truth, whether a sample arrived, and the state machine after it (the
/// transition of the slot, whether the sample or the per-cycle check made it).
struct SlotRecord {
  sim::GazeTruth truth;
  bool delivered{false};
  bool connected{true};
  gaze::IntentionStep step;
};

/// Feed `n` slots of `tracker` to `fsm`: each delivered sample through update(), then check() at
/// the slot time with the link status (the control cycle), which is the recorded step.
inline std::vector<SlotRecord> run_session(sim::EyeTracker& tracker, gaze::IntentionRecognizer& fsm, int n) {
  std::vector<SlotRecord> out;
  out.reserve(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    const sim::GazeSlot slot = tracker.next_slot();
    SlotRecord r;
    r.truth = slot.truth;
    r.delivered = slot.sample.has_value();
    r.connected = slot.truth.event != sim::GazeEvent::ConnectionLost;
    gaze::IntentionStep u;
    if (slot.sample) u = fsm.update(*slot.sample);
    r.step = fsm.check(slot.truth.timestamp_s, r.connected);
    if (!r.step.changed() && u.changed()) {  // the sample itself made the transition
      r.step.transition = u.transition;
      r.step.previous = u.previous;
    }
    out.push_back(r);
  }
  return out;
}

/// The scripted tracker: jitter and drops of the default configuration, the script then a hold.
inline sim::EyeTracker scripted(std::vector<sim::GazeSegment> script, std::uint64_t seed,
                                sim::EyeTrackerConfig cfg = {}) {
  return *sim::EyeTracker::create(cfg, std::move(script), sim::ScriptEnd::Hold, seed);
}

/// Time of the first record at or after t0 whose step reached `state`; -1 when none.
inline double first_time_in(const std::vector<SlotRecord>& rec, gaze::IntentionState state,
                            double t0 = -1.0) {
  for (const SlotRecord& r : rec)
    if (r.truth.timestamp_s >= t0 && r.step.state == state) return r.truth.timestamp_s;
  return -1.0;
}

/// The records whose step changed state.
inline std::vector<SlotRecord> transitions(const std::vector<SlotRecord>& rec) {
  std::vector<SlotRecord> t;
  for (const SlotRecord& r : rec)
    if (r.step.changed()) t.push_back(r);
  return t;
}

}  // namespace trocar::test

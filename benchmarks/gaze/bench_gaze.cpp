// Per-sample and per-cycle cost of the gaze module: one intention update (Gras 2016 Table I's four
// checks over the 3 s buffer) with the per-cycle check, eq. (1) with one planner step, and the
// whole loop cycle over the simulated tracker and arm. There is no plain OpenCV way of this job.
#include <benchmark/benchmark.h>

#include <trocar/control/gaze_panning.hpp>
#include <trocar/control/velocity_planner.hpp>
#include <trocar/gaze/gaze_loop.hpp>
#include <trocar/gaze/intention.hpp>
#include <trocar/sim/cartesian_arm.hpp>
#include <trocar/sim/clock.hpp>
#include <trocar/sim/eye_tracker.hpp>
#include <vector>

namespace {

using namespace trocar;

/// Samples of a random gaze process, replayed with increasing timestamps.
std::vector<hw::GazeSample> samples(int n) {
  auto tracker = *sim::EyeTracker::create(sim::EyeTrackerConfig{}, 5);
  std::vector<hw::GazeSample> out;
  while (static_cast<int>(out.size()) < n) {
    const auto slot = tracker.next_slot();
    if (slot.sample) out.push_back(*slot.sample);
  }
  return out;
}

void BM_IntentionUpdateAndCheck(benchmark::State& state) {
  const std::vector<hw::GazeSample> s = samples(6000);
  auto fsm = *gaze::IntentionRecognizer::create();
  std::size_t i = 0;
  double offset = 0.0;
  for (auto _ : state) {
    hw::GazeSample g = s[i];
    g.timestamp_s += offset;
    auto a = fsm.update(g);
    auto b = fsm.check(g.timestamp_s, true);
    benchmark::DoNotOptimize(a);
    benchmark::DoNotOptimize(b);
    if (++i == s.size()) {
      i = 0;
      offset += s.back().timestamp_s + 1.0;
    }
  }
}
BENCHMARK(BM_IntentionUpdateAndCheck);

void BM_PanningAndPlannerStep(benchmark::State& state) {
  const auto pan = *control::GazePanning<double>::create();
  auto planner = *control::VelocityPlanner<double>::create();
  Vec2<double> g(0.8, 0.3);
  for (auto _ : state) {
    benchmark::DoNotOptimize(g);
    const Vec3<double> w = *pan.camera_rate(g);
    auto v = planner.step(w, control::PlannerMode::kTrack, 0.01);
    benchmark::DoNotOptimize(v);
  }
}
BENCHMARK(BM_PanningAndPlannerStep);

void BM_IntentionUpdatePlusPlannerStep(benchmark::State& state) {
  const std::vector<hw::GazeSample> s = samples(6000);
  auto fsm = *gaze::IntentionRecognizer::create();
  const auto pan = *control::GazePanning<double>::create();
  auto planner = *control::VelocityPlanner<double>::create();
  std::size_t i = 0;
  double offset = 0.0;
  for (auto _ : state) {
    hw::GazeSample g = s[i];
    g.timestamp_s += offset;
    (void)fsm.update(g);
    const gaze::IntentionStep st = fsm.check(g.timestamp_s, true);
    Vec3<double> w = Vec3<double>::Zero();
    if (st.state == gaze::IntentionState::kOn && st.has_gaze) w = pan.camera_rate(st.gaze).value_or(w);
    const auto mode = st.state == gaze::IntentionState::kOn       ? control::PlannerMode::kTrack
                      : st.state == gaze::IntentionState::kPaused ? control::PlannerMode::kHold
                                                                  : control::PlannerMode::kBrake;
    auto v = planner.step(w, mode, 1.0 / 60.0);
    benchmark::DoNotOptimize(v);
    if (++i == s.size()) {
      i = 0;
      offset += s.back().timestamp_s + 1.0;
    }
  }
}
BENCHMARK(BM_IntentionUpdatePlusPlannerStep);

void BM_LoopCycle(benchmark::State& state) {
  sim::SimClock clock;
  auto tracker = *sim::EyeTracker::create(sim::EyeTrackerConfig{}, 9);
  sim::CartesianArmConfig ac;
  ac.clock = &clock;
  auto arm = *sim::CartesianArm::create(ac);
  gaze::GazeLoopConfig cfg;
  cfg.p_base_pivot = Vec3<double>(0, 0, -0.15);
  auto loop =
      *gaze::GazeLoop<sim::EyeTracker, sim::CartesianArm, sim::SimClock>::create(tracker, arm, clock, cfg);
  for (auto _ : state) {
    (void)clock.advance(0.01);
    tracker.advance(0.01);
    auto c = loop.step();
    benchmark::DoNotOptimize(c);
  }
}
BENCHMARK(BM_LoopCycle);

}  // namespace

BENCHMARK_MAIN();

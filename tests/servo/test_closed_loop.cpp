#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "../../examples/instrument_recovery/recovery_scene.hpp"
#include "alloc_counter.hpp"

namespace {

using trocar::Vec2;
namespace c = trocar::control;
namespace demo = trocar::demo;
namespace sim = trocar::sim;
using c::Stage;
using trocar::Field;

// A robot that checks every command it receives: finite, within the velocity limits, and within
// the acceleration limits of the previous one (a stop may drop to zero at once).
class SpyRobot {
 public:
  explicit SpyRobot(sim::RcmRobot& r) : r_(&r) {}
  trocar::Status send(const trocar::hw::RcmCommand& c) {
    const trocar::hw::RcmVelocity v = trocar::hw::rcm_velocity(c);
    const auto& L = r_->limits();
    const double p = r_->period_s(), eps = 1e-9;
    const bool finite =
        std::isfinite(v.wx) && std::isfinite(v.wy) && std::isfinite(v.vz) && std::isfinite(v.roll_rate);
    if (!finite) ++bad_;
    if (std::abs(v.wx) > L.max_angular_rate + eps || std::abs(v.wy) > L.max_angular_rate + eps ||
        std::abs(v.vz) > L.max_insertion_speed + eps)
      ++bad_;
    if (c.is_stop()) {
      if (v.wx != 0.0 || v.wy != 0.0 || v.vz != 0.0) ++bad_;
      stopped_ = true;
    }
    if (!stopped_ && (std::abs(v.wx - last_.wx) > L.max_angular_accel * p + eps ||
                      std::abs(v.wy - last_.wy) > L.max_angular_accel * p + eps ||
                      std::abs(v.vz - last_.vz) > L.max_insertion_accel * p + eps))
      ++bad_;
    last_ = v;
    stopped_ = c.is_stop();
    ++sent_;
    return r_->send(c);
  }
  void stop() noexcept {
    stopped_ = true;
    ++stops_;
    r_->stop();
  }
  [[nodiscard]] const trocar::hw::RcmLimits& limits() const noexcept { return r_->limits(); }
  [[nodiscard]] double period_s() const noexcept { return r_->period_s(); }
  [[nodiscard]] trocar::hw::RcmState state() const noexcept { return r_->state(); }
  int bad_{0}, sent_{0}, stops_{0};

 private:
  sim::RcmRobot* r_;
  trocar::hw::RcmVelocity last_{};
  bool stopped_{true};
};
static_assert(trocar::hw::RcmVelocityRobot<SpyRobot>);

// A camera that can swap the fields (parity flip) or replace the frame by garbage.
class FaultyCamera {
 public:
  using pixel_type = std::uint8_t;
  explicit FaultyCamera(sim::SimInterlacedCamera& c) : c_(&c), img_(c.width(), c.height()) {}
  trocar::Result<trocar::hw::InterlacedFrame<std::uint8_t>> grab() {
    auto f = c_->grab();
    if (!f || mode_ == 0) return f;
    const auto src = f->image;
    auto dst = img_.view();
    ++n_;
    if (mode_ == 3) {
      shrink_spots(src, dst);
      f->image = img_.cview();
      return f;
    }
    for (int y = 0; y < src.height(); ++y) {
      const std::uint8_t* s = src.row(mode_ == 1 ? std::min(y + 1, src.height() - 1) : y);
      std::uint8_t* d = dst.row(y);
      for (int x = 0; x < src.width(); ++x) {
        if (mode_ == 1) {
          d[x] = s[x];
        } else {  // garbage: bright blinking stripes and blocks all over
          const std::uint32_t h = static_cast<std::uint32_t>(x * 73856093u ^ y * 19349663u ^ n_ * 83492791u);
          d[x] = ((y & 1) != 0 && (h % 7u) < 3u) ? 250 : static_cast<std::uint8_t>(h % 90u);
        }
      }
    }
    f->image = img_.cview();
    return f;
  }
  [[nodiscard]] int width() const { return c_->width(); }
  [[nodiscard]] int height() const { return c_->height(); }
  int mode_{0};  // 0 pass, 1 parity flip, 2 garbage, 3 spots shrunk below the S/N check
  Field laser_field_{Field::Even};

 private:
  // Each laser spot loses its blink except a 3 x 2 core (3 columns on the two lit rows nearest its
  // centre): 6 detected pixels, above the detector's blob minimum (4) and below its S/N check (8).
  void shrink_spots(trocar::ImageView<const std::uint8_t> src, trocar::ImageView<std::uint8_t> dst) {
    for (int y = 0; y < src.height(); ++y) std::copy(src.row(y), src.row(y) + src.width(), dst.row(y));
    const int lit = laser_field_ == Field::Even ? 0 : 1;
    for (const auto& m : c_->truth().lasers) {
      if (!m.drawn) continue;
      const int r = static_cast<int>(std::ceil(4.0 * m.radius_px)) + 3;
      const int u = static_cast<int>(std::lround(m.uv.x()));
      int y0 = static_cast<int>(std::floor(m.uv.y()));
      if (((y0 - lit) & 1) != 0) --y0;  // the lit row at or above the centre, then the next one
      for (int y = static_cast<int>(m.uv.y()) - r; y <= static_cast<int>(m.uv.y()) + r; ++y) {
        if (y < 0 || y >= src.height() || ((y - lit) & 1) != 0) continue;
        const int yo = y + 1 < src.height() ? y + 1 : y - 1;  // the dark field's neighbouring row
        for (int x = std::max(0, u - r); x <= std::min(src.width() - 1, u + r); ++x) {
          const bool core = (y == y0 || y == y0 + 2) && std::abs(x - u) <= 1;
          if (!core) dst.row(y)[x] = src.row(yo)[x];
        }
      }
    }
  }

  sim::SimInterlacedCamera* c_;
  trocar::Image<std::uint8_t> img_;
  std::uint32_t n_{0};
};
static_assert(trocar::hw::InterlacedCamera<FaultyCamera>);

// Mean of x.
double mean(const std::vector<double>& x) {
  double s = 0.0;
  for (double v : x) s += v;
  return x.empty() ? 1e9 : s / static_cast<double>(x.size());
}

// Why a servoed marker group failed its S/N check in one cycle, from the detection and the
// simulator's truth (for the study's report only; nothing in the loop reads the truth).
enum class Cause : int {
  TipOcclusion,
  SurplusSpot,
  Highlight,
  SpotMiss,
  SpotOther,
  LedHighlight,
  LedMiss,
  LedDepth,
  kCount
};
constexpr std::array<const char*, static_cast<int>(Cause::kCount)> kCauseName{"spot at the tip",
                                                                              "surplus spot",
                                                                              "spot near the highlight",
                                                                              "spot missed by the detector",
                                                                              "spot pattern",
                                                                              "LED near the highlight",
                                                                              "LED missed",
                                                                              "LED depth check"};

// Distance (px) from q to the image of the tool's shaft (tip to 40 mm up the shaft), less the
// shaft's image radius: <= 0 inside it.
double shaft_distance(const demo::World& w, const Vec2<double>& q) {
  const auto& tr = w.camera->truth();
  const auto& cam = w.scene.camera();
  const trocar::Vec3<double> tip = tr.T_world_tool.translation(), z = tr.T_world_tool.linear().col(2);
  const auto a = cam.project(tip), b = cam.project(tip - 0.04 * z);
  if (!a || !b) return 1e9;
  const double depth = (cam.T_cam_world() * tip).z();
  const double r = w.scene.config().tool_radius * cam.intrinsics().fx / depth;
  const Vec2<double> ab = *b - *a;
  const double s = std::clamp((q - *a).dot(ab) / std::max(1e-9, ab.squaredNorm()), 0.0, 1.0);
  return (q - (*a + s * ab)).norm() - r;
}

// Grey levels the simulated highlight adds at q (400 exp(-r^2 / 2 sigma^2) at the image centre).
double highlight_at(const demo::World& w, const Vec2<double>& q) {
  const auto& k = w.scene.config();
  const double s = k.specular_radius_px;
  return k.specular
             ? 400.0 * std::exp(-0.5 * (q - Vec2<double>(k.intrinsics.cx, k.intrinsics.cy)).squaredNorm() /
                                (s * s))
             : 0.0;
}

// The failing group's markers that no passing blob explains (within 3 px), by their situation in
// the simulator: cut by the tool (centre within 2 sigma of its edge), on the highlight (which adds
// more than 30 grey levels there), else missed by the detector.
Cause classify(const demo::World& w, const trocar::vision::MarkerDetection* d, const c::ProcedureInput& in) {
  const auto& tr = w.camera->truth();
  const auto explained = [](const auto& set, const Vec2<double>& uv) {
    if (!set) return false;
    for (const auto& b : *set)
      if ((b.centre - uv).norm() < 3.0) return true;
    return false;
  };
  if (in.spots == c::Seen::SnrFailed) {
    if (d == nullptr) return Cause::SpotMiss;
    const auto pass = d->passing_lasers();
    if (pass && pass->size() > 4) return Cause::SurplusSpot;
    // A spot whose centre the tool covers is expected to be missing; the cause is a visible one.
    bool hl = false, cut = false, miss = false, hidden = false;
    for (const auto& m : tr.lasers) {
      if (!m.drawn || explained(pass, m.uv)) continue;
      if (!m.visible) {
        hidden = true;
      } else if (highlight_at(w, m.uv) > 30.0) {
        hl = true;
      } else if (shaft_distance(w, m.uv) < 2.0 * m.radius_px) {
        cut = true;
      } else {
        miss = true;
      }
    }
    if (hl) return Cause::Highlight;
    if (cut || hidden) return Cause::TipOcclusion;
    return miss ? Cause::SpotMiss : Cause::SpotOther;
  }
  if (d != nullptr && d->leds_for_servo()) return Cause::LedDepth;
  const auto pass = d != nullptr ? d->passing_leds()
                                 : trocar::Result<std::span<const trocar::vision::Blob>>(
                                       trocar::fail(trocar::Errc::kSafetyStop, "no detection"));
  for (const auto& m : tr.leds)
    if (m.drawn && !explained(pass, m.uv) && highlight_at(w, m.uv) > 30.0) return Cause::LedHighlight;
  return Cause::LedMiss;
}

struct Convergence {
  bool reached{false};
  double t_reach{-1.0};       ///< time step 6 was first reached, s
  double hold_s{0.0};         ///< time in S/N holds, s
  double window_hold_s{0.0};  ///< of which in the averaging window
  double t_window{-1.0};      ///< start of the averaging window, s (-1: no complete window)
  int rescans{0};             ///< returns to the scan after step 2 was entered
  int absent{0};              ///< servo-stage cycles with too few spots (none failing)
  std::array<int, static_cast<int>(Cause::kCount)> causes{};  ///< S/N-failing cycles by cause
  Stage last{Stage::Scan};
  double px{1e9};           ///< |true axis point - (u*, v*)|, breathing-period mean
  double mm{1e9};           ///< |true d0 - d0*|, breathing-period mean
  double mm_measured{1e9};  ///< |measured d0 - d0*|, breathing-period mean
  int bad{0};               ///< commands the spy robot found non-finite or unsaturated
};

// Krupa 2003 §V.B steps 2-5 from a random scene and start (spot in view, instrument hidden),
// scored on the TRUE image of the axis point on the organ and the TRUE depth d0 from the
// simulator, averaged over one breathing period (a 1 rad/s proportional loop cannot cancel a 4 s
// breathing at each instant). The period starts three time constants of the slower loop (3 / K or
// 3 / k: 95 % of the arrival transient gone) after the procedure entered step 6, and must pass
// with the procedure in step 6 (holds included); when it leaves step 6 for another stage (a new
// scan, the descent again), the window waits for the next entry. Budget: 25 s per run.
Convergence converge(std::uint64_t seed, bool surface_leds) {
  Convergence out;
  demo::WorldOptions opt;
  opt.hidden = false;
  auto w = demo::make_world(seed, opt);
  EXPECT_TRUE(w) << w.error().message;
  if (!w) return out;
  auto& world = **w;
  SpyRobot robot(world.robot);
  const auto cfg = demo::loop_config(world, surface_leds);
  auto loop = c::LaparoscopeLoop<sim::SimInterlacedCamera, SpyRobot>::create(cfg, *world.camera, robot);
  EXPECT_TRUE(loop);
  if (!loop) return out;
  const double settle_s = 3.0 / std::min(cfg.procedure.gain, cfg.procedure.depth_gain);
  std::vector<double> eu, ev, ed, em;
  double t_reach = -1.0, t_entered = -1.0;
  bool identified = false, complete = false;
  Stage prev = Stage::Scan;
  for (int i = 0; i < 25 * 50 && !complete; ++i) {
    const auto r = loop->cycle();
    if (r.stage == Stage::Position && t_entered < 0.0) t_entered = r.time_s;
    if (r.stage != Stage::Position && r.stage != Stage::Hold && t_entered >= 0.0) {
      t_entered = -1.0;  // left step 6: wait for the next entry
      out.window_hold_s = 0.0;
      eu.clear();
      ev.clear();
      ed.clear();
      em.clear();
    }
    if (t_reach < 0.0 && r.stage == Stage::Position) t_reach = r.time_s;
    if (r.stage == Stage::Identify) identified = true;
    if (identified && r.stage == Stage::Scan && prev != Stage::Scan) ++out.rescans;
    if (identified && r.stage != Stage::Scan && r.features.spots == c::Seen::Absent) ++out.absent;
    prev = r.stage;
    out.last = r.stage;
    const bool in_window = t_entered >= 0.0 && r.time_s > t_entered + settle_s;
    if (in_window && eu.empty()) out.t_window = r.time_s;
    if (r.stop && r.stop_cause == c::LoopStop::Procedure && r.stage == Stage::Hold) {
      out.hold_s += 0.02;
      if (in_window) out.window_hold_s += 0.02;
      ++out.causes[static_cast<std::size_t>(classify(world, loop->last_detection(), r.features))];
    }
    if (in_window) {
      const auto& tr = world.camera->truth();
      eu.push_back(tr.axis_point_uv.x() - world.centre_uv.x());
      ev.push_back(tr.axis_point_uv.y() - world.centre_uv.y());
      ed.push_back(tr.d0 - world.d0_target);
      if (r.features.leds == c::Seen::Passed) em.push_back(r.features.d0 - world.d0_target);
      complete = static_cast<double>(eu.size()) * 0.02 >= world.breathing_period;
    }
  }
  out.bad = robot.bad_;
  out.reached = t_reach >= 0.0;
  out.t_reach = t_reach;
  if (!complete) out.t_window = -1.0;
  if (out.reached && complete) {
    out.px = std::hypot(mean(eu), mean(ev));
    out.mm = 1e3 * std::abs(mean(ed));
    out.mm_measured = 1e3 * std::abs(mean(em));
  }
  return out;
}

struct Counts {
  int reached{0};
  int goal{0};       ///< < 1 px and < 0.5 mm against the true axis point and d0 (the issue's goal)
  int procedure{0};  ///< < 3 px (true axis point) and < 1 mm (measured d0): the procedure's own bounds
};

Counts count_converged(int runs, std::uint64_t first_seed, bool surface_leds) {
  Counts n;
  std::array<int, static_cast<int>(Cause::kCount)> causes{}, causes_missed{};
  for (int run = 0; run < runs; ++run) {
    const std::uint64_t seed = first_seed + static_cast<std::uint64_t>(run);
    const Convergence c = converge(seed, surface_leds);
    EXPECT_EQ(c.bad, 0) << "seed " << seed;
    const bool goal = c.reached && c.px < 1.0 && c.mm < 0.5;
    std::string why;
    for (std::size_t k = 0; k < causes.size(); ++k) {
      causes[k] += c.causes[k];
      if (!goal) causes_missed[k] += c.causes[k];
      if (c.causes[k] > 0) why += std::string(", ") + kCauseName[k] + " " + std::to_string(c.causes[k]);
    }
    std::printf(
        "seed %llu: %s (%.2f s, window from %.2f s), %.2f px, true d0 %.2f mm, measured d0 %.2f mm off; "
        "holds "
        "%.2f s (%.2f s in the window), %d rescans, %d cycles without enough spots, ends in %s%s\n",
        static_cast<unsigned long long>(seed), c.reached ? "step 6" : "not at step 6", c.t_reach, c.t_window,
        c.px, c.mm, c.mm_measured, c.hold_s, c.window_hold_s, c.rescans, c.absent,
        std::string(c::to_string(c.last)).c_str(), why.c_str());
    if (!c.reached) continue;
    ++n.reached;
    if (goal) ++n.goal;
    if (c.px < 3.0 && c.mm_measured < 1.0) ++n.procedure;
  }
  for (std::size_t k = 0; k < causes.size(); ++k)
    std::printf("S/N-failing cycles, %s: %d (%d in runs that missed the goal)\n", kCauseName[k], causes[k],
                causes_missed[k]);
  std::printf(
      "closed loop: %d of %d runs reached step 6, %d within 1 px and 0.5 mm of the true axis point and d0, "
      "%d within 3 px and 1 mm (measured d0)\n",
      n.reached, runs, n.goal, n.procedure);
  return n;
}

// CI, 8 seeded worlds (2 under the sanitizers, which make each run slow), d0 from the metric
// surface-LED model, the tool's image predicted and split spots merged (demo::loop_config(world,
// true)), scored as converge() says (a breathing period in step 6, 3 s after entering it): at
// least 7 reach step 6 and 6 hold the TRUE axis point within 1 px of (u*, v*) and the TRUE d0
// within 0.5 mm of d0* (the goal). The last run gave 8 and 7, the 100 worlds below 100 %
// and 96 % (docs/servo.md), so the floors are the expected counts less about one standard
// deviation; a loop that stalls, fails or servoes a biased point or depth falls below them. The run
// that misses (seed 1000) holds on spots at the highlight's flank, which the study prints by cause.
TEST(ClosedLoop, ConvergesFromRandomStarts) {
#if defined(TROCAR_SANITIZE) || defined(__SANITIZE_ADDRESS__)
  constexpr int kRuns = 2;
#else
  constexpr int kRuns = 8;
#endif
  const Counts n = count_converged(kRuns, 1000, true);
  EXPECT_GE(n.reached, kRuns - 1);
  EXPECT_GE(n.goal, kRuns == 8 ? 6 : 1);
}

// The goal on 100 worlds (docs/servo.md gives the last result). Run with
// --gtest_also_run_disabled_tests.
TEST(ClosedLoop, DISABLED_ConvergesFromRandomStartsInAtLeast95Of100Runs) {
  EXPECT_GE(count_converged(100, 1000, true).goal, 95);
}

// In step 6 the beams are switched off but two seen spots (adjacent or opposite; the tool may hide
// one already), as a spot behind the tool and one lost on a highlight would leave them: with the
// remembered pattern the loop keeps its spots, stays in step 6 and its P stays on the true axis
// point; with two_spot_pattern = false it loses the spots and leaves step 6 for the scan.
TEST(ClosedLoop, KeepsServoingOnTwoSpotsWithTheRememberedPattern) {
  demo::WorldOptions opt;
  opt.hidden = false;
  int variants = 0;
  for (const bool two : {true, false})
    for (const bool opposite : {false, true}) {
      auto w = demo::make_world(1001, opt);
      ASSERT_TRUE(w);
      auto& world = **w;
      auto cfg = demo::loop_config(world, true);
      cfg.two_spot_pattern = two;
      auto loop = c::LaparoscopeLoop<sim::SimInterlacedCamera, sim::RcmRobot>::create(cfg, *world.camera,
                                                                                      world.robot);
      ASSERT_TRUE(loop);
      double t_entered = -1.0;
      for (int i = 0; i < 20 * 50; ++i) {
        const auto r = loop->cycle();
        if (r.stage == Stage::Position && t_entered < 0.0) t_entered = r.time_s;
        if (t_entered >= 0.0 && r.time_s > t_entered + 3.0) break;
      }
      ASSERT_GE(t_entered, 0.0);
      // A pair of seen spots of the wanted kind; every other beam off.
      const auto& tr = world.camera->truth();
      int keep_i = -1, keep_j = -1;
      for (int i = 0; i < 4 && keep_i < 0; ++i)
        for (int j = i + 1; j < 4 && keep_i < 0; ++j)
          if (tr.lasers[static_cast<std::size_t>(i)].visible &&
              tr.lasers[static_cast<std::size_t>(j)].visible && ((j - i) == 2) == opposite) {
            keep_i = i;
            keep_j = j;
          }
      if (keep_i < 0) continue;
      ++variants;
      auto& lasers = world.scene.mutable_config().lasers;
      for (int k = 0; k < 4; ++k) lasers.enabled[static_cast<std::size_t>(k)] = k == keep_i || k == keep_j;
      int passed = 0, cycles = 0, scans = 0;
      double err = 0.0;
      for (; cycles < 3 * 50; ++cycles) {
        const auto r = loop->cycle();
        if (r.stage == Stage::Scan) ++scans;
        if (r.features.spots != c::Seen::Passed) continue;
        ++passed;
        err += (r.features.spot_uv - world.camera->truth().axis_point_uv).norm();
      }
      if (two) {
        EXPECT_EQ(scans, 0) << "spots " << keep_i << " " << keep_j;
        EXPECT_GT(passed, cycles * 3 / 4);  // the spots switched off fail their check for a few frames
        EXPECT_LT(err / std::max(1, passed), 1.0);
        EXPECT_EQ(loop->procedure().stage(), Stage::Position);
      } else {
        EXPECT_GT(scans, 0);
        EXPECT_LT(passed, cycles / 10);
      }
      std::printf(
          "two-spot pattern %s, spots %d and %d kept: %d of %d cycles with spots, P %.2f px from the truth, "
          "%d in the scan\n",
          two ? "on" : "off", keep_i, keep_j, passed, cycles, err / std::max(1, passed), scans);
    }
  EXPECT_GE(variants, 2);
}

// The tool's image the loop predicts from its LEDs (metric model) is where the simulator draws the
// tool: in every cycle with fresh LEDs the predicted tip lies within half the shaft's image radius
// of the true tip's image, and every spot the shaft hides lies inside the predicted capsule.
TEST(ClosedLoop, PredictsItsToolImageFromTheLeds) {
  demo::WorldOptions opt;
  opt.hidden = false;
  int checked = 0, hidden_checked = 0;
  double tip_sum = 0.0, tip_max = 0.0;
  for (std::uint64_t seed : {1007u, 1020u}) {
    auto w = demo::make_world(seed, opt);
    ASSERT_TRUE(w);
    auto& world = **w;
    const auto cfg = demo::loop_config(world, true);
    auto loop =
        c::LaparoscopeLoop<sim::SimInterlacedCamera, sim::RcmRobot>::create(cfg, *world.camera, world.robot);
    ASSERT_TRUE(loop);
    for (int i = 0; i < 8 * 50; ++i) {
      const auto r = loop->cycle();
      const auto tool = loop->tool_image();
      if (!tool || r.features.leds != c::Seen::Passed) continue;
      const auto& tr = world.camera->truth();
      const auto tip = world.scene.camera().project(tr.T_world_tool.translation());
      ASSERT_TRUE(tip);
      const double e = (tool->tip_uv - *tip).norm();
      EXPECT_LT(e, 0.5 * tool->tip_radius_px) << "seed " << seed << " t " << r.time_s;
      tip_sum += e;
      tip_max = std::max(tip_max, e);
      ++checked;
      const Vec2<double> ab = tool->shaft_uv - tool->tip_uv;
      for (const auto& m : tr.lasers) {
        if (!m.drawn || m.visible) continue;
        const double s = std::clamp((m.uv - tool->tip_uv).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
        const double r_px = tool->tip_radius_px + s * (tool->shaft_radius_px - tool->tip_radius_px);
        EXPECT_LT((m.uv - (tool->tip_uv + s * ab)).norm(), r_px + cfg.tool_image_margin_px)
            << "seed " << seed;
        ++hidden_checked;
      }
    }
  }
  EXPECT_GT(checked, 100);
  EXPECT_GT(hidden_checked, 0);
  std::printf(
      "tool image: %d cycles checked, tip error mean %.2f px, max %.2f px; %d hidden spots inside it\n",
      checked, tip_sum / std::max(1, checked), tip_max, hidden_checked);
}

struct Rig {
  std::unique_ptr<demo::World> world;
  std::unique_ptr<SpyRobot> robot;
  std::unique_ptr<FaultyCamera> camera;
  std::optional<c::LaparoscopeLoop<FaultyCamera, SpyRobot>> loop;
};

Rig make_rig(std::uint64_t seed, bool hidden) {
  Rig r;
  demo::WorldOptions opt;
  opt.hidden = hidden;
  auto w = demo::make_world(seed, opt);
  EXPECT_TRUE(w);
  r.world = std::move(*w);
  r.robot = std::make_unique<SpyRobot>(r.world->robot);
  r.camera = std::make_unique<FaultyCamera>(*r.world->camera);
  auto l =
      c::LaparoscopeLoop<FaultyCamera, SpyRobot>::create(demo::loop_config(*r.world), *r.camera, *r.robot);
  EXPECT_TRUE(l);
  r.loop.emplace(std::move(*l));
  return r;
}

bool run_until(Rig& r, Stage s, int max_cycles) {
  for (int i = 0; i < max_cycles; ++i)
    if (r.loop->cycle().stage == s) return true;
  return false;
}

// The tool-image prediction needs the calibrated camera and the shaft radius of the metric model.
TEST(ClosedLoop, ToolOcclusionNeedsTheSurfaceLedModel) {
  auto w = demo::make_world(5);
  ASSERT_TRUE(w);
  auto cfg = demo::loop_config(**w, true);
  EXPECT_TRUE(
      (c::LaparoscopeLoop<sim::SimInterlacedCamera, sim::RcmRobot>::create(cfg, *(*w)->camera, (*w)->robot)));
  cfg.depth.surface_leds.reset();
  const auto bad =
      c::LaparoscopeLoop<sim::SimInterlacedCamera, sim::RcmRobot>::create(cfg, *(*w)->camera, (*w)->robot);
  ASSERT_FALSE(bad);
  EXPECT_EQ(bad.error().code, trocar::Errc::kInvalidArgument);
}

// A depth set-point that would bring the tool's tip (led_tip_offset beyond P1) within
// min_tip_clearance of the organ is refused with a clear error, at creation and in step 6.
TEST(ClosedLoop, RefusesADepthSetPointThatPutsTheTipOnTheOrgan) {
  auto w = demo::make_world(5);
  ASSERT_TRUE(w);
  using Loop = c::LaparoscopeLoop<sim::SimInterlacedCamera, sim::RcmRobot>;
  auto cfg = demo::loop_config(**w, true);
  const double floor_d0 = cfg.led_tip_offset + cfg.min_tip_clearance;
  cfg.procedure.d0_target = 0.9 * floor_d0;
  const auto bad = Loop::create(cfg, *(*w)->camera, (*w)->robot);
  ASSERT_FALSE(bad);
  EXPECT_EQ(bad.error().code, trocar::Errc::kInvalidArgument);
  cfg.procedure.d0_target = 0.02;
  auto loop = Loop::create(cfg, *(*w)->camera, (*w)->robot);
  ASSERT_TRUE(loop);
  const auto refused = loop->set_target((*w)->centre_uv, 0.99 * floor_d0);
  ASSERT_FALSE(refused);
  EXPECT_EQ(refused.error().code, trocar::Errc::kInvalidArgument);
  EXPECT_DOUBLE_EQ(loop->procedure().config().d0_target, 0.02);  // unchanged
  EXPECT_TRUE(loop->set_target((*w)->centre_uv, 1.5 * floor_d0));
  EXPECT_DOUBLE_EQ(loop->procedure().config().d0_target, 1.5 * floor_d0);
}

TEST(ClosedLoop, AllocatesNothingPerCycleAtSteadyState) {
  Rig r = make_rig(7, false);
  ASSERT_TRUE(run_until(r, Stage::DepthServo, 1500));
  trocar::test::AllocationCounter counter;
  for (int i = 0; i < 20; ++i) (void)r.loop->cycle();
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_EQ(r.robot->bad_, 0);
}

// A frame where every expected spot really fails the detector's S/N check (6 pixels each, below
// its 8): the loop sends a stop in that very cycle and the procedure holds.
TEST(ClosedLoop, StopsInTheCycleTheSnrCheckFails) {
  Rig r = make_rig(7, false);
  ASSERT_TRUE(run_until(r, Stage::DepthServo, 1500));
  r.camera->laser_field_ = r.world->scene.config().laser_field;
  r.camera->mode_ = 3;
  const int stops = r.robot->stops_;
  const auto rep = r.loop->cycle();
  const auto* d = r.loop->last_detection();
  ASSERT_NE(d, nullptr);
  ASSERT_FALSE(d->laser_centre());  // the frame is what the test claims: the spots fail the check
  ASSERT_TRUE(d->rejected_lasers());
  EXPECT_GT(d->rejected_lasers()->size(), 0u);
  EXPECT_FALSE(d->servo_status());
  EXPECT_EQ(rep.features.spots, c::Seen::SnrFailed);
  EXPECT_TRUE(rep.stop);
  EXPECT_EQ(rep.stop_cause, c::LoopStop::Procedure);
  EXPECT_EQ(r.robot->stops_, stops + 1);
  EXPECT_EQ(rep.sent.wx, 0.0);
  EXPECT_EQ(rep.sent.wy, 0.0);
  EXPECT_EQ(rep.sent.vz, 0.0);
  EXPECT_EQ(r.loop->procedure().stage(), Stage::Hold);
  // Spots whole again: the servo resumes within the hold timeout.
  r.camera->mode_ = 0;
  bool resumed = false;
  for (int i = 0; i < 25 && !resumed; ++i) resumed = !r.loop->cycle().stop;
  EXPECT_TRUE(resumed);
  EXPECT_EQ(r.robot->bad_, 0);
}

TEST(ClosedLoop, InjectedFaultsNeverSendANonFiniteOrUnsaturatedCommand) {
  Rig r = make_rig(11, true);
  auto& cfg = r.world->scene.mutable_config();
  int reached_position = 0;
  for (int i = 0; i < 40 * 50; ++i) {
    const double t = i * 0.02;
    // Faults in turn, each for a while: markers vanish, garbage frames, field parity flip, the
    // robot stops answering, a singular Jacobian offered.
    cfg.lasers_on = !(t > 12.0 && t < 12.6);
    cfg.leds_on = !(t > 12.0 && t < 13.0);
    r.camera->mode_ = (t > 15.0 && t < 15.5) ? 2 : (t > 18.0 && t < 18.5) ? 1 : 0;
    r.world->robot.set_fault(t > 21.0 && t < 21.5);
    if (i == 1200) {
      EXPECT_FALSE(r.loop->procedure().set_jacobian(trocar::Mat2<double>::Zero()));
    }
    const auto rep = r.loop->cycle();
    ASSERT_TRUE(std::isfinite(rep.sent.wx) && std::isfinite(rep.sent.wy) && std::isfinite(rep.sent.vz));
    if (rep.stage == Stage::Position) ++reached_position;
  }
  EXPECT_EQ(r.robot->bad_, 0);
  EXPECT_GT(r.robot->stops_, 0);
  EXPECT_GT(reached_position, 0);
  std::printf("faults: %d commands, %d stops, final stage %s\n", r.robot->sent_, r.robot->stops_,
              std::string(c::to_string(r.loop->procedure().stage())).c_str());
}

}  // namespace

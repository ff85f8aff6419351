// Krupa 2003 §V in simulation: autonomous recovery of a hidden instrument and its 3-D positioning
// with the real detector output in the loop (rendered interlaced frames at 50 Hz, breathing).
// Writes image_trajectory.png, image_centring.png, depth_d0.png (as Fig. 15), setpoints.png (as
// Fig. 16) and table_I.txt (as Table I: time per step over 10 randomised runs), and prints them.
// TROCAR_SURFACE_LEDS=1 measures d0 with the metric surface-LED model instead of eq. (2).
#include <algorithm>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <string>
#include <trocar/opencv/plot.hpp>
#include <vector>

#include "recovery_scene.hpp"

namespace {

using trocar::Vec2;
using trocar::Vec3;
using trocar::control::Stage;
namespace demo = trocar::demo;
namespace plot = trocar::plot;

struct Trace {
  std::vector<double> t, u, v, d0, d0_t, d0_true;
};

struct RunTimes {
  std::array<double, 6> step{};  // time spent in Scan..Position (first entry to next stage)
  bool reached{false};
  double total{0.0};
  // Scored on the simulator's truth (never seen by the loop), from the first centring cycle to one
  // breathing period (at least 2 s) after step 6 is reached. "true": the axis point and d0 on the
  // breathing organ; "servo": the same for the organ held at rest (the tool's own motion, what the
  // servo commands); "organ": the difference, the breathing seen along the axis.
  double line_dev_px{0.0};        // true: largest distance from the straight line start -> (u*, v*)
  double line_dev_servo_px{0.0};  // servo: the same
  double overshoot_img{0.0};      // true: largest excursion past (u*, v*) along that line / its length
  double overshoot_img_servo{0.0};
  double overshoot_depth{0.0};  // true: largest excursion of d0 past its settled value / approach
  double overshoot_depth_servo{0.0};
  double organ_px{0.0};       // organ: largest image displacement of the axis point by breathing, px
  double organ_mm{0.0};       // organ: largest change of d0 by breathing about its mean, mm
  double approach_mm{0.0};    // |d0 - settled d0| when step 5 began (servo), mm
  bool left_position{false};  // left step 6 (hold, scan) within the scoring window
  bool depth_scored{false};   // enough samples after step 6 to know where d0 settles
  double final_px{0.0};       // |axis image - (u*, v*)| and |d0 - d0*| (mm) at the end
  double final_mm{0.0};
  double max_w{0.0};   // largest |wx|, |wy| sent to the robot, rad/s
  double max_vz{0.0};  // largest |vz| sent, m/s
  double max_dw{0.0};  // largest change of wx, wy between two cycles / period (stops left out), rad/s^2
  double max_dvz{0.0};
  bool ff_image_on{false}, ff_depth_on{false};  // the breathing feed-forward on when scoring ended
};

// One scored sample: true and rest-organ axis point and d0.
struct Sample {
  double t{0.0};
  bool depth{false};  // in step 5 or later
  bool after{false};  // after step 6 was reached
  Vec2<double> uv{0.0, 0.0}, uv_rest{0.0, 0.0};
  double d0{0.0}, d0_rest{0.0};
};

// Largest overshoot of x(t) past its settled value (the mean over the last `tail` samples), as a
// fraction of the approach x(0) - settled; 0 when the approach is under `min_step`.
template <class F>
double overshoot(const std::vector<Sample>& v, std::size_t first, std::size_t tail, F x, double min_step,
                 double* approach = nullptr) {
  if (v.size() < first + tail + 2) return 0.0;
  double fin = 0.0;
  for (std::size_t i = v.size() - tail; i < v.size(); ++i) fin += x(v[i]) / static_cast<double>(tail);
  const double e0 = x(v[first]) - fin;
  if (approach) *approach = std::abs(e0);
  if (std::abs(e0) < min_step) return 0.0;
  double os = 0.0;
  for (std::size_t i = first; i < v.size(); ++i) os = std::max(os, -(x(v[i]) - fin) / e0);
  return os;
}

// Trajectory quality from the samples (see RunTimes).
void score(const std::vector<Sample>& v, const demo::World& world, RunTimes& rt) {
  if (v.size() < 10) return;
  // The settled value: the mean over the samples after step 6 was reached (one breathing period,
  // or fewer when the procedure left step 6); under 0.5 s of them, the depth is not scored.
  std::size_t tail = 0;
  for (const Sample& p : v) tail += p.after ? 1 : 0;
  rt.depth_scored = tail >= 25;
  const Vec2<double> target = world.centre_uv;
  const auto line = [&](auto uv_of, double& dev, double& os) {
    const Vec2<double> s0 = uv_of(v.front()), l = target - s0;
    const double L = l.norm();
    if (!(L > 1.0)) return;
    const Vec2<double> dir = l / L;
    for (const Sample& p : v) {
      const Vec2<double> rel = uv_of(p) - s0;
      dev = std::max(dev, std::abs(rel.x() * dir.y() - rel.y() * dir.x()));
      os = std::max(os, (rel.dot(dir) - L) / L);
    }
  };
  line([](const Sample& p) { return p.uv; }, rt.line_dev_px, rt.overshoot_img);
  line([](const Sample& p) { return p.uv_rest; }, rt.line_dev_servo_px, rt.overshoot_img_servo);
  std::size_t first = 0;
  while (first < v.size() && !v[first].depth) ++first;
  if (first < v.size() && rt.depth_scored) {
    rt.overshoot_depth = overshoot(
        v, first, tail, [](const Sample& p) { return p.d0; }, 1e-3);
    rt.overshoot_depth_servo = overshoot(
        v, first, tail, [](const Sample& p) { return p.d0_rest; }, 1e-3, &rt.approach_mm);
    rt.approach_mm *= 1e3;
    double mean = 0.0;
    for (std::size_t i = first; i < v.size(); ++i)
      mean += (v[i].d0 - v[i].d0_rest) / double(v.size() - first);
    for (std::size_t i = first; i < v.size(); ++i)
      rt.organ_mm = std::max(rt.organ_mm, 1e3 * std::abs(v[i].d0 - v[i].d0_rest - mean));
  }
  for (const Sample& p : v) rt.organ_px = std::max(rt.organ_px, (p.uv - p.uv_rest).norm());
  rt.final_px = (v.back().uv - target).norm();
  rt.final_mm = 1e3 * std::abs(v.back().d0 - world.d0_target);
}

// Runs one world until the procedure reaches step 6 (or max_s). With `trace`, records the features
// and, after reaching, gives two surgeon set-points (Fig. 16).
RunTimes run(std::uint64_t seed, bool hidden, double max_s, Trace* trace, double breathing = 1.0,
             bool debug = false) {
  RunTimes rt;
  demo::WorldOptions opt;
  opt.hidden = hidden;
  opt.breathing_scale = breathing;
  auto w = demo::make_world(seed, opt);
  if (!w) {
    std::printf("seed %llu: %s\n", static_cast<unsigned long long>(seed), w.error().message);
    return rt;
  }
  auto& world = **w;
  auto cfg = demo::loop_config(world, std::getenv("TROCAR_SURFACE_LEDS") != nullptr);
  // Studies: the time constants of the breathing-rejecting depth and spot (docs/servo.md).
  if (const char* e = std::getenv("TROCAR_BREATHING_TAU")) cfg.procedure.breathing_tau_s = std::atof(e);
  if (const char* e = std::getenv("TROCAR_IMAGE_TAU")) cfg.procedure.image_breathing_tau_s = std::atof(e);
  // The breathing feed-forward (breathing_predictor.hpp), on unless TROCAR_FF=0, and its learning
  // rest after the identification: none in a recovery, whose every second counts in Table I; up to
  // 10 s in a 3-D positioning, whose Table I time starts at the centring (step 3), so the breathing
  // is known before the approach (TROCAR_LEARN_S sets it for both).
  cfg.procedure.breathing_feedforward = true;
  cfg.procedure.breathing_learn_s = hidden ? 0.0 : 10.0;
  if (const char* e = std::getenv("TROCAR_FF")) cfg.procedure.breathing_feedforward = std::atoi(e) != 0;
  if (const char* e = std::getenv("TROCAR_LEARN_S")) cfg.procedure.breathing_learn_s = std::atof(e);
  auto loop =
      trocar::control::LaparoscopeLoop<trocar::sim::SimInterlacedCamera, trocar::sim::RcmRobot>::create(
          cfg, *world.camera, world.robot);
  if (!loop) return rt;
  Stage prev = Stage::Scan;
  Stage last_logged = Stage::Failed;
  debug = debug || (std::getenv("TROCAR_DEBUG") != nullptr && trace);
  bool scoring = false;
  bool depth_started = false;
  // The organ at rest: the same surface without breathing (scoring only).
  auto rest = world.organ;
  {
    auto b = rest.breathing();
    b.amplitude = 0.0;
    (void)rest.set_breathing(b);
  }
  const double hold_s = std::max(2.0, world.breathing_period);
  std::vector<Sample> samples;
  double t_prev = 0.0;
  double reached_at = -1.0;
  int setpoints = 0;
  const int n = static_cast<int>(max_s / 0.02);
  trocar::hw::RcmVelocity last_sent{};
  for (int i = 0; i < n; ++i) {
    const auto r = loop->cycle();
    rt.max_w = std::max({rt.max_w, std::abs(r.sent.wx), std::abs(r.sent.wy)});
    rt.max_vz = std::max(rt.max_vz, std::abs(r.sent.vz));
    // Accelerations between commands that move (a stop is sent at once: the robot brakes by its own
    // means, core/command.hpp).
    if (!r.stop) {
      rt.max_dw = std::max(
          {rt.max_dw, std::abs(r.sent.wx - last_sent.wx) / 0.02, std::abs(r.sent.wy - last_sent.wy) / 0.02});
      rt.max_dvz = std::max(rt.max_dvz, std::abs(r.sent.vz - last_sent.vz) / 0.02);
    }
    last_sent = r.sent;
    if (debug && (r.stage != last_logged || r.stop))
      std::printf("  t %6.2f  %-11s spots %d (%6.1f %6.1f) leds %d d0 %6.1f mm%s%s\n", r.time_s,
                  std::string(trocar::control::to_string(r.stage)).c_str(),
                  static_cast<int>(r.features.spots), r.features.spot_uv.x(), r.features.spot_uv.y(),
                  static_cast<int>(r.features.leds), 1e3 * r.features.d0, r.stop ? "  stop: " : "",
                  r.stop ? std::string(r.reason).c_str() : "");
    if (debug && r.stop && loop->last_detection()) {
      const auto* d = loop->last_detection();
      const auto pl = d->passing_lasers(), rl = d->rejected_lasers(), pe = d->passing_leds(),
                 re = d->rejected_leds();
      std::printf("    detector: lasers %d passing %d rejected, leds %d passing %d rejected\n",
                  pl ? static_cast<int>(pl->size()) : -1, rl ? static_cast<int>(rl->size()) : -1,
                  pe ? static_cast<int>(pe->size()) : -1, re ? static_cast<int>(re->size()) : -1);
    }
    if (debug && r.stage == Stage::Centre && last_logged != Stage::Centre) {
      const auto& e = loop->procedure().jacobian();
      std::printf("  Jhat [%.0f %.0f; %.0f %.0f] px/rad, condition %.2f, residual %.2f px\n", e.J(0, 0),
                  e.J(0, 1), e.J(1, 0), e.J(1, 1), e.condition, e.residual_px);
    }
    last_logged = r.stage;
    if (debug && std::getenv("TROCAR_FF_TRACE") && i % 25 == 0) {
      const auto qi = loop->procedure().image_breathing(), qd = loop->procedure().depth_breathing();
      std::printf(
          "    ff t %6.2f %-11s spot (%6.1f %6.1f) image T %.2f corr %.2f err %.2f on %d; depth T %.2f err "
          "%.2f on %d\n",
          r.time_s, std::string(trocar::control::to_string(r.stage)).c_str(), r.features.spot_uv.x(),
          r.features.spot_uv.y(), qi.period_s, qi.correlation, qi.error_ratio, qi.on ? 1 : 0, qd.period_s,
          qd.error_ratio, qd.on ? 1 : 0);
    }
    if (debug && std::getenv("TROCAR_TRACE") && i % 10 == 0) {
      const auto& tr = world.camera->truth();
      int drawn = 0;
      for (const auto& m : tr.lasers) drawn += m.drawn ? 1 : 0;
      const auto& m0 = tr.lasers[0];
      const trocar::Vec3<double> cc = tr.T_world_cam.translation();
      const auto occ = world.organ.intersect(cc, (m0.p_world - cc).normalized(), r.time_s);
      for (const auto& m : tr.lasers)
        std::printf("    ; laser %d uv (%.1f %.1f) r %.1f drawn %d visible %d saturated %d\n", m.index,
                    m.uv.x(), m.uv.y(), m.radius_px, m.drawn ? 1 : 0, m.visible ? 1 : 0,
                    m.saturated_centre ? 1 : 0);
      for (const auto& m : tr.leds)
        std::printf("    ; led %d uv (%.1f %.1f) r %.1f drawn %d visible %d saturated %d\n", m.index,
                    m.uv.x(), m.uv.y(), m.radius_px, m.drawn ? 1 : 0, m.visible ? 1 : 0,
                    m.saturated_centre ? 1 : 0);
      std::printf("    , drawn %d spot0 uv (%.0f %.0f) cam-dist %.3f first-hit %.3f\n", drawn, m0.uv.x(),
                  m0.uv.y(), (m0.p_world - cc).norm(), occ ? occ->t : -1.0);
      std::printf(
          "    . t %6.2f %-11s true P (%7.1f %7.1f) hits %d visible spots %d, d0 %5.1f mm, sent (%.3f %.3f "
          "%.4f)\n",
          r.time_s, std::string(trocar::control::to_string(r.stage)).c_str(), tr.axis_point_uv.x(),
          tr.axis_point_uv.y(), tr.axis_hits_organ ? 1 : 0, tr.visible_lasers, 1e3 * tr.d0, r.sent.wx,
          r.sent.wy, r.sent.vz);
    }
    {
      const auto& tr = world.camera->truth();
      if (!scoring && (r.stage == Stage::Centre || r.stage == Stage::Descend) && tr.axis_hits_organ)
        scoring = true;
      if (scoring && r.stage == Stage::DepthServo) depth_started = true;
      // Scoring ends one breathing period after step 6, or when the procedure leaves it (a hold, a
      // new scan: what follows is a new approach, not the trajectory of this one).
      if (reached_at >= 0.0 && r.stage != Stage::Position) rt.left_position = true;
      if (scoring && !rt.left_position && tr.axis_hits_organ &&
          (reached_at < 0.0 || r.time_s < reached_at + hold_s)) {
        const Vec3<double> tip = tr.T_world_tool.translation(), z = tr.T_world_tool.linear().col(2);
        auto hit = rest.intersect(tip - 0.001 * z, z, r.time_s);
        if (!hit) hit = rest.intersect(tip - 0.5 * z, z, r.time_s);
        const auto uv = world.scene.camera().project(hit ? hit->point : tip);
        if (hit && uv) {
          Sample smp;
          smp.t = r.time_s;
          smp.depth = depth_started;
          smp.after = reached_at >= 0.0;
          smp.uv = tr.axis_point_uv;
          smp.uv_rest = *uv;
          smp.d0 = tr.d0;
          smp.d0_rest = (hit->point - (tip + world.scene.config().leds.offsets[0] * z)).norm();
          samples.push_back(smp);
        }
      }
      if (!trace && reached_at >= 0.0 && r.time_s >= reached_at + hold_s) {
        rt.ff_image_on = loop->procedure().image_breathing().on;
        rt.ff_depth_on = loop->procedure().depth_breathing().on;
        break;
      }
    }
    const Stage s = r.stage == Stage::Hold ? prev : r.stage;
    if (s != prev && reached_at < 0.0) {
      if (static_cast<int>(prev) < 6) rt.step[static_cast<std::size_t>(prev)] += r.time_s - t_prev;
      t_prev = r.time_s;
      prev = s;
    }
    if (trace && r.features.spots == trocar::control::Seen::Passed) {
      trace->t.push_back(r.time_s);
      trace->u.push_back(r.features.spot_uv.x());
      trace->v.push_back(r.features.spot_uv.y());
    }
    if (trace && r.features.leds == trocar::control::Seen::Passed) {
      trace->d0_t.push_back(r.time_s);
      trace->d0.push_back(1e3 * r.features.d0);
      trace->d0_true.push_back(1e3 * world.camera->truth().d0);
    }
    if (s == Stage::Position && reached_at < 0.0) {
      reached_at = r.time_s;
      rt.reached = true;
      rt.total = r.time_s;
    }
    // Step 6: the surgeon's set-points, 4 s apart.
    if (trace && reached_at >= 0.0 && r.time_s > reached_at + 4.0 * (setpoints + 1) && setpoints < 2) {
      const Vec2<double> c = world.centre_uv;
      const Vec2<double> uv = setpoints == 0 ? c + Vec2<double>(40.0, -25.0) : c + Vec2<double>(-30.0, 30.0);
      (void)loop->procedure().set_target(uv, setpoints == 0 ? world.d0_target + 0.01 : world.d0_target);
      ++setpoints;
    }
  }
  score(samples, world, rt);
  if (!rt.reached)
    std::printf(
        "seed %llu (%s): not at step 6 after %.0f s, stage %s%s%s\n", static_cast<unsigned long long>(seed),
        hidden ? "recovery" : "positioning", max_s, std::string(to_string(loop->procedure().stage())).c_str(),
        loop->procedure().failure().empty() ? "" : ": ", std::string(loop->procedure().failure()).c_str());
  return rt;
}

void stats(const char* label, const std::vector<double>& x, FILE* out) {
  if (x.empty()) return;
  double s = 0.0;
  for (double v : x) s += v;
  const auto [mn, mx] = std::minmax_element(x.begin(), x.end());
  std::fprintf(out, "%-10s %8.2f %8.2f %8.2f\n", label, s / static_cast<double>(x.size()), *mn, *mx);
}

}  // namespace

void print_mean(FILE* out, const char* label, const std::vector<double>& x, double scale, const char* unit) {
  if (x.empty()) return;
  double s = 0.0, mx = 0.0;
  for (double v : x) {
    s += v;
    mx = std::max(mx, v);
  }
  std::fprintf(out, "%-34s mean %6.2f %s, max %6.2f %s\n", label, scale * s / static_cast<double>(x.size()),
               unit, scale * mx, unit);
}

int main() {
  if (const char* sd = std::getenv("TROCAR_SEED")) {
    const bool hidden = std::getenv("TROCAR_POSITIONING") == nullptr;
    const RunTimes r = run(std::strtoull(sd, nullptr, 10), hidden, 40.0, nullptr, 1.0, true);
    std::printf(
        "reached %d in %.2f s (descend %.2f, depth %.2f); line %.2f px, overshoot image %.1f %% (servo %.1f "
        "%%), "
        "depth %.1f %% (servo %.1f %%, approach %.1f mm, organ %.1f mm), final %.2f px %.2f mm\n",
        r.reached ? 1 : 0, r.total, r.step[3], r.step[4], r.line_dev_px, 100.0 * r.overshoot_img,
        100.0 * r.overshoot_img_servo, 100.0 * r.overshoot_depth, 100.0 * r.overshoot_depth_servo,
        r.approach_mm, r.organ_mm, r.final_px, r.final_mm);
    return 0;
  }
  // Fig. 15-16 from the first world.
  Trace tr;
  const RunTimes first = run(1, true, 30.0, &tr);
  if (!first.reached) std::printf("run 1 did not reach step 6\n");
  plot::Figure traj(640, 520);
  traj.title("Image trajectory of the spot centre (Fig. 15 bottom left)").xlabel("u (px)").ylabel("v (px)");
  traj.line(tr.u, tr.v, "spot");
  (void)traj.save("image_trajectory.png");
  plot::Figure cen(800, 420);
  cen.title("Spot coordinates (Fig. 15 top, Fig. 16)").xlabel("t (s)").ylabel("px");
  cen.line(tr.t, tr.u, "u_p").line(tr.t, tr.v, "v_p");
  (void)cen.save("image_centring.png");
  plot::Figure dep(800, 420);
  dep.title("Depth d0 by the cross ratio (Fig. 15 bottom right)").xlabel("t (s)").ylabel("mm");
  dep.line(tr.d0_t, tr.d0, "measured d0").line(tr.d0_t, tr.d0_true, "true d0", 1);
  (void)dep.save("depth_d0.png");

  if (std::getenv("TROCAR_QUICK")) return 0;
  // Table I: 10 randomised recoveries (hidden instrument) and 10 positionings (spot in view).
  std::array<std::vector<double>, 6> rec, pos;
  // Trajectory quality of the 3-D positioning, with breathing (as in Table I) and without it.
  struct Quality {
    std::vector<double> dev, dev_servo, os_img, os_img_servo, os_depth, os_depth_servo, organ_px, organ_mm,
        approach_mm;
    void add(const RunTimes& r) {
      dev.push_back(r.line_dev_px);
      dev_servo.push_back(r.line_dev_servo_px);
      os_img.push_back(100.0 * r.overshoot_img);
      os_img_servo.push_back(100.0 * r.overshoot_img_servo);
      organ_px.push_back(r.organ_px);
      if (!r.depth_scored) return;
      os_depth.push_back(100.0 * r.overshoot_depth);
      os_depth_servo.push_back(100.0 * r.overshoot_depth_servo);
      organ_mm.push_back(r.organ_mm);
      approach_mm.push_back(r.approach_mm);
    }
  };
  std::array<Quality, 2> q;
  std::vector<double> rec_all, pos_all;
  int rec_ok = 0, pos_ok = 0;
  std::string per_seed;
  char line[512];
  double sent_w = 0.0, sent_vz = 0.0;
  for (std::uint64_t seed = 101; seed < 111; ++seed) {
    const RunTimes r = run(seed, true, 40.0, nullptr);
    if (r.reached) {
      ++rec_ok;
      for (int k = 0; k < 4; ++k)
        rec[static_cast<std::size_t>(k)].push_back(r.step[static_cast<std::size_t>(k)]);
      rec_all.push_back(r.step[0] + r.step[1] + r.step[2] + r.step[3]);
    }
    const RunTimes p = run(seed, false, 40.0, nullptr);
    if (p.reached) {
      ++pos_ok;
      for (int k = 2; k < 5; ++k)
        pos[static_cast<std::size_t>(k)].push_back(p.step[static_cast<std::size_t>(k)]);
      pos_all.push_back(p.step[2] + p.step[3] + p.step[4]);
      q[0].add(p);
    }
    const RunTimes nb = run(seed, false, 40.0, nullptr, 0.0);
    if (nb.reached)
      q[1].add(nb);
    else
      std::printf("seed %llu (positioning, no breathing): not at step 6\n",
                  static_cast<unsigned long long>(seed));
    std::snprintf(
        line, sizeof line,
        "seed %llu: recovery %s %5.2f s; positioning %s %5.2f s (descend %4.2f, depth %4.2f), "
        "line %4.2f px, overshoot image %4.1f %% depth %5.1f %% (servo %4.1f %%, approach %4.1f mm, "
        "organ %3.1f mm)%s; no breathing: image %4.1f %% depth %4.1f %%; sent max %.2f rad/s %.1f mm/s, "
        "%.1f rad/s2 %.2f m/s2; feed-forward image %s depth %s\n",
        static_cast<unsigned long long>(seed), r.reached ? "ok  " : "FAIL",
        r.step[0] + r.step[1] + r.step[2] + r.step[3], p.reached ? "ok  " : "FAIL",
        p.step[2] + p.step[3] + p.step[4], p.step[3], p.step[4], p.line_dev_px, 100.0 * p.overshoot_img,
        100.0 * p.overshoot_depth, 100.0 * p.overshoot_depth_servo, p.approach_mm, p.organ_mm,
        p.left_position ? " left step 6" : "", 100.0 * nb.overshoot_img, 100.0 * nb.overshoot_depth,
        std::max(r.max_w, p.max_w), 1e3 * std::max(r.max_vz, p.max_vz), std::max(r.max_dw, p.max_dw),
        std::max(r.max_dvz, p.max_dvz), p.ff_image_on ? "on" : "off", p.ff_depth_on ? "on" : "off");
    sent_w = std::max({sent_w, r.max_w, p.max_w});
    sent_vz = std::max({sent_vz, r.max_vz, p.max_vz});
    std::fputs(line, stdout);
    per_seed += line;
  }
  FILE* f = std::fopen("table_I.txt", "w");
  for (FILE* out : {stdout, f}) {
    if (!out) continue;
    std::fprintf(
        out,
        "Autonomous recovering task (%d of 10 runs reached step 6)\nstep         mean(s)   min(s)   max(s)\n",
        rec_ok);
    const char* names[] = {"1 scan", "2 identify", "3 centre", "4 descend", "5 depth"};
    for (int k = 0; k < 4; ++k) stats(names[k], rec[static_cast<std::size_t>(k)], out);
    stats("all", rec_all, out);
    std::fprintf(out, "Autonomous 3-D positioning task (%d of 10)\nstep         mean(s)   min(s)   max(s)\n",
                 pos_ok);
    for (int k = 2; k < 5; ++k) stats(names[k], pos[static_cast<std::size_t>(k)], out);
    stats("all", pos_all, out);
    const char* cond[] = {"with breathing", "without breathing"};
    for (std::size_t k = 0; k < 2; ++k) {
      std::fprintf(out, "3-D positioning trajectories, %s (%zu runs)\n", cond[k], q[k].dev.size());
      print_mean(out, "  true: distance from the line", q[k].dev, 1.0, "px");
      print_mean(out, "  servo: distance from the line", q[k].dev_servo, 1.0, "px");
      print_mean(out, "  true: image overshoot", q[k].os_img, 1.0, "%");
      print_mean(out, "  servo: image overshoot", q[k].os_img_servo, 1.0, "%");
      std::fprintf(out, "  (depth scored in %zu runs: the others left step 6 within 0.5 s)\n",
                   q[k].os_depth.size());
      print_mean(out, "  true: depth overshoot", q[k].os_depth, 1.0, "%");
      print_mean(out, "  servo: depth overshoot", q[k].os_depth_servo, 1.0, "%");
      print_mean(out, "  organ: axis point moved by", q[k].organ_px, 1.0, "px");
      print_mean(out, "  organ: d0 moved by", q[k].organ_mm, 1.0, "mm");
      print_mean(out, "  approach of the depth servo", q[k].approach_mm, 1.0, "mm");
    }
    std::fprintf(out, "largest command sent (recoveries and positionings): %.3f rad/s, %.1f mm/s\n", sent_w,
                 1e3 * sent_vz);
    std::fputs("per seed (with breathing):\n", out);
    std::fputs(per_seed.c_str(), out);
  }
  if (f) std::fclose(f);
  return 0;
}

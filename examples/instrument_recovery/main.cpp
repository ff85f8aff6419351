// Krupa 2003 §V in simulation: autonomous recovery of a hidden instrument and its 3-D positioning
// with the real detector output in the loop (rendered interlaced frames at 50 Hz, breathing).
// Writes image_trajectory.png, image_centring.png, depth_d0.png (as Fig. 15), setpoints.png (as
// Fig. 16) and table_I.txt (as Table I: time per step over 10 randomised runs), and prints them.
#include <algorithm>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <trocar/opencv/plot.hpp>
#include <vector>

#include "recovery_scene.hpp"

namespace {

using trocar::Vec2;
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
  // Scored on the simulator's truth (never seen by the loop), from the first centring cycle to
  // 2 s after step 6 is reached: the true axis point's image and the true d0.
  double line_dev_px{0.0};      // largest distance from the straight line start -> (u*, v*)
  double overshoot_img{0.0};    // largest excursion past (u*, v*) along that line / its length
  double overshoot_depth{0.0};  // largest excursion of d0 past d0* / |d0 - d0*| when step 5 began
  double final_px{0.0};         // |axis image - (u*, v*)| and |d0 - d0*| (mm) at the end
  double final_mm{0.0};
};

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
  auto loop =
      trocar::control::LaparoscopeLoop<trocar::sim::SimInterlacedCamera, trocar::sim::RcmRobot>::create(
          demo::loop_config(world), *world.camera, world.robot);
  if (!loop) return rt;
  Stage prev = Stage::Scan;
  Stage last_logged = Stage::Failed;
  debug = debug || (std::getenv("TROCAR_DEBUG") != nullptr && trace);
  bool scoring = false;
  Vec2<double> s0{0.0, 0.0};
  bool depth_started = false;
  std::vector<double> depth_true;  // true d0 from step 5 on
  double t_prev = 0.0;
  double reached_at = -1.0;
  int setpoints = 0;
  const int n = static_cast<int>(max_s / 0.02);
  for (int i = 0; i < n; ++i) {
    const auto r = loop->cycle();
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
    {
      const auto& tr = world.camera->truth();
      const Vec2<double> target = world.centre_uv;
      if (!scoring && (r.stage == Stage::Centre || r.stage == Stage::Descend) && tr.axis_hits_organ) {
        scoring = true;
        s0 = tr.axis_point_uv;
      }
      if (scoring && r.stage == Stage::DepthServo) depth_started = true;  // step 5 began: record d0
      if (depth_started && tr.axis_hits_organ && (reached_at < 0.0 || r.time_s < reached_at + 2.0))
        depth_true.push_back(tr.d0);
      if (scoring && tr.axis_hits_organ && (reached_at < 0.0 || r.time_s < reached_at + 2.0)) {
        const Vec2<double> line = target - s0;
        const double L = line.norm();
        if (L > 1.0) {
          const Vec2<double> dir = line / L, rel = tr.axis_point_uv - s0;
          const double along = rel.dot(dir);
          const double across = std::abs(rel.x() * dir.y() - rel.y() * dir.x());
          rt.line_dev_px = std::max(rt.line_dev_px, across);
          rt.overshoot_img = std::max(rt.overshoot_img, (along - L) / L);
        }
        rt.final_px = (tr.axis_point_uv - target).norm();
        rt.final_mm = 1e3 * std::abs(tr.d0 - world.d0_target);
      }
      if (!trace && reached_at >= 0.0 && r.time_s >= reached_at + 2.0) break;
    }
    const Stage s = r.stage == Stage::Hold ? prev : r.stage;
    if (s != prev) {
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
  // Depth overshoot of the true d0 about the value it settles at (mean of its last 0.5 s): the
  // cross ratio's bias (docs/servo.md) shifts where it settles, not how it gets there.
  if (depth_true.size() > 50) {
    double fin = 0.0;
    for (std::size_t i = depth_true.size() - 25; i < depth_true.size(); ++i) fin += depth_true[i] / 25.0;
    const double e0 = depth_true.front() - fin;
    if (std::abs(e0) > 1e-3)
      for (double d : depth_true) rt.overshoot_depth = std::max(rt.overshoot_depth, -(d - fin) / e0);
  }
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
    std::printf("reached %d in %.2f s; line %.2f px, overshoot %.1f %% / %.1f %%, final %.2f px %.2f mm\n",
                r.reached ? 1 : 0, r.total, r.line_dev_px, 100.0 * r.overshoot_img, 100.0 * r.overshoot_depth,
                r.final_px, r.final_mm);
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
  // Trajectory quality of the 3-D positioning, with breathing (as in Table I) and without it (the
  // method alone: breathing moves the spot by several pixels that a 1 rad/s loop cannot cancel).
  std::array<std::vector<double>, 2> dev, os_img, os_depth;
  std::vector<double> rec_all, pos_all;
  int rec_ok = 0, pos_ok = 0;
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
      dev[0].push_back(p.line_dev_px);
      os_img[0].push_back(p.overshoot_img);
      os_depth[0].push_back(p.overshoot_depth);
    }
    const RunTimes q = run(seed, false, 40.0, nullptr, 0.0);
    if (q.reached) {
      dev[1].push_back(q.line_dev_px);
      os_img[1].push_back(q.overshoot_img);
      os_depth[1].push_back(q.overshoot_depth);
    } else {
      std::printf("seed %llu (positioning, no breathing): not at step 6\n",
                  static_cast<unsigned long long>(seed));
    }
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
      std::fprintf(out, "3-D positioning trajectories, %s (%zu runs; true axis point and d0)\n", cond[k],
                   dev[k].size());
      print_mean(out, "  distance from the straight line", dev[k], 1.0, "px");
      print_mean(out, "  image overshoot", os_img[k], 100.0, "%");
      print_mean(out, "  depth overshoot", os_depth[k], 100.0, "%");
    }
  }
  if (f) std::fclose(f);
  return 0;
}

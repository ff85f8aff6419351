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
};

// Runs one world until the procedure reaches step 6 (or max_s). With `trace`, records the features
// and, after reaching, gives two surgeon set-points (Fig. 16).
RunTimes run(std::uint64_t seed, bool hidden, double max_s, Trace* trace) {
  RunTimes rt;
  demo::WorldOptions opt;
  opt.hidden = hidden;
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
  const bool debug = std::getenv("TROCAR_DEBUG") != nullptr && trace;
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
    if (debug && r.stage == Stage::Centre && last_logged != Stage::Centre) {
      const auto& e = loop->procedure().jacobian();
      std::printf("  Jhat [%.0f %.0f; %.0f %.0f] px/rad, condition %.2f, residual %.2f px\n", e.J(0, 0),
                  e.J(0, 1), e.J(1, 0), e.J(1, 1), e.condition, e.residual_px);
    }
    last_logged = r.stage;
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
      if (!trace) break;
    }
    // Step 6: the surgeon's set-points, 4 s apart.
    if (trace && reached_at >= 0.0 && r.time_s > reached_at + 4.0 * (setpoints + 1) && setpoints < 2) {
      const Vec2<double> c = world.centre_uv;
      const Vec2<double> uv = setpoints == 0 ? c + Vec2<double>(40.0, -25.0) : c + Vec2<double>(-30.0, 30.0);
      (void)loop->procedure().set_target(uv, setpoints == 0 ? world.d0_target + 0.01 : world.d0_target);
      ++setpoints;
    }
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

int main() {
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
  }
  if (f) std::fclose(f);
  return 0;
}

// A randomised laparoscopic scene for the closed loop of Krupa 2003 §V: camera, organ (ellipsoid
// cavity or tilted plane) with breathing, incision point and an RCM robot whose instrument starts
// hidden (spots and LEDs outside the view). Used by examples/instrument_recovery and tests/servo.
#pragma once

#include <cmath>
#include <cstdint>
#include <memory>
#include <numbers>
#include <optional>
#include <trocar/control/laparoscope_loop.hpp>
#include <trocar/core/random.hpp>
#include <trocar/sim/endoscope.hpp>
#include <trocar/sim/rcm_robot.hpp>

namespace trocar::demo {

struct WorldOptions {
  int width{384};  ///< render size (px); the field of view is 1 rad horizontally at any size
  int height{288};
  double breathing_scale{1.0};  ///< 0: no breathing; 1: amplitude drawn in [1.5, 3] mm
  bool hidden{true};            ///< start with the spots out of view (else inside it)
};

/// The scene, the robot and the camera; the scene's tool follows the robot.
struct World {
  sim::RcmRobot robot;
  sim::EndoscopeScene scene;
  std::unique_ptr<sim::SimInterlacedCamera> camera;
  sim::Organ<double> organ;
  double d0_target{0.02};
  Vec2<double> centre_uv{0.0, 0.0};
  double breathing_period{4.0};
};

[[nodiscard]] inline Result<std::unique_ptr<World>> make_world(std::uint64_t seed,
                                                               const WorldOptions& opt = {}) {
  trocar::Rng rng(seed * 0x9E3779B97F4A7C15ULL + 17);
  // Camera at the origin looking roughly along +z.
  sim::EndoscopeConfig cfg;
  cfg.intrinsics.width = opt.width;
  cfg.intrinsics.height = opt.height;
  cfg.intrinsics.fx = cfg.intrinsics.fy = 0.5 * opt.width / std::tan(0.5);
  cfg.intrinsics.cx = 0.5 * (opt.width - 1);
  cfg.intrinsics.cy = 0.5 * (opt.height - 1);
  cfg.field_period_s = 0.01;  // 50 interlaced frames per second
  cfg.specular_radius_px = 26.0 * opt.width / 768.0;
  cfg.speckles = 120;
  cfg.grid_step = 16;
  // Breathing.
  sim::Breathing<double> b;
  b.amplitude = opt.breathing_scale * rng.uniform(0.0015, 0.003);
  b.period = rng.uniform(3.5, 5.0);
  b.phase = rng.uniform(0.0, 2.0 * std::numbers::pi);
  b.direction = Vec3<double>(rng.normal(0.0, 0.3), rng.normal(0.0, 0.3), 1.0).normalized();
  // Organ: an ellipsoid cavity (its far wall 10-13 cm away) or a tilted plane.
  const double wall = rng.uniform(0.10, 0.13);
  const bool cavity = rng.bernoulli(0.5);
  const Vec3<double> axes(rng.uniform(0.14, 0.2), rng.uniform(0.12, 0.18), rng.uniform(0.08, 0.11));
  const Mat3<double> R_organ =
      Eigen::AngleAxisd(rng.uniform(-0.3, 0.3), Vec3<double>::UnitY()).toRotationMatrix();
  const Vec3<double> shift(rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), wall - axes.z());
  const Vec3<double> normal(rng.normal(0.0, 0.25), rng.normal(0.0, 0.25), -1.0);
  auto organ = cavity ? sim::Organ<double>::ellipsoid(shift, axes, R_organ, b)
                      : sim::Organ<double>::plane(Vec3<double>(0.0, 0.0, wall), normal, b);
  if (!organ) return organ.error();
  auto scene = sim::EndoscopeScene::create(cfg, *organ, seed);
  if (!scene) return scene.error();
  const Vec3<double> look(rng.normal(0.0, 0.05), rng.normal(0.0, 0.05), 1.0);
  scene->set_camera_pose(sim::look_at<double>(Vec3<double>::Zero(), look, Vec3<double>(0, 1, 0)));
  // The holder's head (the laser collimators, LaserHolder::head_offset behind the tip) must start
  // inside the cavity, or the beams would hit the abdominal wall from outside: redraw the incision
  // point and the aim until the head at the smallest start depth and the incision point are inside
  // (5 mm from the wall, more than the breathing). Seeds whose first draw passes are unchanged.
  const auto inside = [&](const Vec3<double>& p) {
    if (!cavity) return true;  // the plane is far beyond the incision point
    const Vec3<double> q = R_organ.transpose() * (p - shift);
    return q.cwiseQuotient(axes - Vec3<double>::Constant(0.005)).squaredNorm() < 1.0;
  };
  const auto& cam = scene->camera();
  Vec3<double> trocar, z, x;
  Mat3<double> Rq;
  std::optional<sim::RayHit<double>> hit;
  for (int attempt = 0;; ++attempt) {
    const double side = rng.bernoulli(0.5) ? 1.0 : -1.0, up = rng.bernoulli(0.5) ? 1.0 : -1.0;
    trocar = Vec3<double>(side * rng.uniform(0.035, 0.06), up * rng.uniform(0.015, 0.04),
                          rng.uniform(-0.01, 0.015));
    // The instrument aims at an organ point seen (or not) at a random pixel.
    const double phi = rng.uniform(0.0, 2.0 * std::numbers::pi);
    const double rho = opt.hidden ? rng.uniform(0.7, 1.1) : rng.uniform(0.1, 0.35);
    const Vec2<double> uv0(0.5 * (opt.width - 1) + rho * opt.width * std::cos(phi),
                           0.5 * (opt.height - 1) + rho * opt.height * std::sin(phi));
    hit = organ->intersect(cam.centre_world(), cam.ray_world(uv0), 0.0);
    if (!hit && attempt >= 20)
      return fail(Errc::kNotVisible, "make_world: the chosen line of sight misses the organ");
    if (!hit) continue;
    z = (hit->point - trocar).normalized();
    // Trocar frame: z towards the middle of the organ as seen by the camera.
    auto mid = organ->intersect(cam.centre_world(),
                                cam.ray_world(Vec2<double>(cfg.intrinsics.cx, cfg.intrinsics.cy)), 0.0);
    if (!mid) return fail(Errc::kNotVisible, "make_world: the camera does not see the organ");
    const Vec3<double> zq = (mid->point - trocar).normalized();
    Rq.col(2) = zq;
    Rq.col(0) = zq.unitOrthogonal();
    Rq.col(1) = zq.cross(Rq.col(0));
    // Tool frame: LEDs (+x) facing the camera.
    x = cam.centre_world() - hit->point;
    x = (x - z * z.dot(x)).normalized();
    const double head = scene->config().lasers.head_offset;
    const double start_depth = opt.hidden ? 0.025 : 0.05;  // the smallest drawn below
    if (inside(trocar) && inside(trocar + (start_depth + head) * z)) break;
    if (attempt >= 20) return fail(Errc::kNotVisible, "make_world: no incision point with the holder inside");
  }
  Mat3<double> Rt;
  Rt.col(0) = x;
  Rt.col(1) = z.cross(x);
  Rt.col(2) = z;
  sim::RcmRobotConfig rc;
  rc.period_s = 0.02;
  rc.T_world_trocar = se3::make_pose<double>(Rq, trocar);
  rc.R_trocar_tool = Rq.transpose() * Rt;
  rc.limits.min_depth = 0.01;
  rc.limits.max_depth = 0.2;
  rc.max_tilt = 1.2;
  rc.depth = opt.hidden ? rng.uniform(0.025, 0.04) : rng.uniform(0.05, 0.06);
  auto robot = sim::RcmRobot::create(rc);
  if (!robot) return robot.error();
  auto w = std::unique_ptr<World>(new World{std::move(*robot), std::move(*scene), nullptr, *organ});
  World* wp = w.get();
  w->scene.set_trocar(trocar);
  w->scene.set_tool_trajectory([wp](double) { return wp->robot.T_world_tool(); });
  w->camera = std::make_unique<sim::SimInterlacedCamera>(w->scene, 0.0);
  w->d0_target = rng.uniform(0.015, 0.025);
  w->centre_uv = Vec2<double>(cfg.intrinsics.cx, cfg.intrinsics.cy);
  w->breathing_period = b.period;
  return w;
}

/// The loop configuration for a world: image size, set-points, LED spacing of the simulated tool.
/// surface_leds: d0 from the metric surface-LED model (camera intrinsics and the shaft radius known,
/// geometry/surface_leds.hpp) instead of the paper's uncalibrated eq. (2), which assumes the LEDs on
/// the axis and reads d0 off by r cot(beta) for LEDs on the shaft surface; with the same knowledge
/// the loop predicts its tool's image and takes spots touching it as hidden, not failing.
[[nodiscard]] inline control::LaparoscopeLoopConfig loop_config(const World& w, bool surface_leds = false) {
  control::LaparoscopeLoopConfig c;
  const auto& k = w.scene.config();
  c.detector.confirm_radius = 6.0;
  // One of the four spots may hide behind the instrument or in the highlight: the remembered
  // pattern stands in for it (the paper stops on any missing spot; see docs/markers.md).
  c.detector.servo_min_lasers = 3;
  c.detector.laser_field = k.laser_field;
  c.procedure.image_width = k.intrinsics.width;
  c.procedure.image_height = k.intrinsics.height;
  c.procedure.spot_target = w.centre_uv;
  c.procedure.d0_target = w.d0_target;
  c.led_p1p2 = k.leds.offsets[0] - k.leds.offsets[1];
  c.led_p1p3 = k.leds.offsets[0] - k.leds.offsets[2];
  if (surface_leds) {
    c.depth.surface_leds = geometry::SurfaceLedModel<double>{k.intrinsics, k.tool_radius};
    c.predict_tool_occlusion = true;
    c.led_tip_offset = -k.leds.offsets[0];
    c.merge_spot_px = 2.0;
  }
  return c;
}

}  // namespace trocar::demo

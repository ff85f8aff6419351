// Simulated 2-DoF steering mirror (the S-334 of Tamadazte 2014 §V.A: two units in series, common
// pivot, +-1.5 degrees) reflecting a fixed laser beam, and a rig casting the beam on an organ
// watched by two 640x480 cameras (ground truth for Tamadazte 2014 eq. (6)).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "trocar/core/command.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/random.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/concepts.hpp"
#include "trocar/sim/camera.hpp"
#include "trocar/sim/devices.hpp"
#include "trocar/sim/organ.hpp"

namespace trocar::sim {

/// Configuration of a steering mirror.
struct MirrorConfig {
  /// Joint limits |q_i| <= max_angle and rate limits |dq_i/dt| <= max_rate.
  hw::MirrorLimits limits{};
  /// The mirror frame in the world: origin at the common pivot (the reflection point), z along the
  /// mirror normal at rest (q = 0), x the axis of the first unit (alpha).
  Pose3d T_world_mirror{Pose3d::Identity()};
  /// Initial joint positions (rad), inside the limits.
  Vec2<double> q0{Vec2<double>::Zero()};
};

/// A 2-DoF mirror with a common pivot: the first unit turns by alpha = q(0) about the mirror's x
/// axis, the second (carried by the first) by beta = q(1) about the rotated y axis, so the normal
/// is n = R_world_mirror Rx(alpha) Ry(beta) e_z. Velocity-controlled: command_velocity() sets joint
/// rates (saturated per axis to max_rate) held until the next command, and step(dt) integrates
/// them, stopping each axis at its joint limit. Satisfies hw::SteeringMirror; noexcept and
/// allocation-free.
template <typename S = double>
class BasicSteeringMirror {
 public:
  /// Checked construction: positive finite limits, a finite rigid mirror pose, q0 inside limits.
  [[nodiscard]] static Result<BasicSteeringMirror> create(const MirrorConfig& config) noexcept {
    const hw::MirrorLimits& l = config.limits;
    if (!std::isfinite(l.max_angle) || !(l.max_angle > 0.0) || !std::isfinite(l.max_rate) ||
        !(l.max_rate > 0.0))
      return fail(Errc::kInvalidArgument,
                  "SteeringMirror: joint and rate limits must be positive and finite");
    if (l.max_angle >= 0.25 * 3.14159265358979323846)
      return fail(Errc::kInvalidArgument, "SteeringMirror: max_angle must be below pi/4");
    if (!config.T_world_mirror.matrix().allFinite() || !config.q0.allFinite())
      return fail(Errc::kNotFinite, "SteeringMirror: non-finite pose or initial joints");
    const Mat3<double> R = config.T_world_mirror.linear();
    if ((R.transpose() * R - Mat3<double>::Identity()).cwiseAbs().maxCoeff() > 1e-6 || R.determinant() < 0.0)
      return fail(Errc::kInvalidArgument, "SteeringMirror: T_world_mirror must hold a rotation");
    if (config.q0.cwiseAbs().maxCoeff() > l.max_angle)
      return fail(Errc::kOutOfRange, "SteeringMirror: q0 is outside the joint limits");
    BasicSteeringMirror m;
    m.config_ = config;
    m.q_ = config.q0;
    return m;
  }

  // ---- hw::SteeringMirror ----------------------------------------------------------------------

  /// Set the joint rates (rad/s) from a checked command, each clamped to +-max_rate, held until
  /// the next command; a stop command stops both axes.
  Status command_velocity(const CheckedCommand<2>& c) noexcept {
    if (c.is_stop()) {
      qdot_cmd_.setZero();
      saturated_ = false;
      return ok();
    }
    const Vec2<double>& qdot = c.velocity();
    const double r = config_.limits.max_rate;
    qdot_cmd_ = Vec2<double>(std::clamp(qdot.x(), -r, r), std::clamp(qdot.y(), -r, r));
    saturated_ = qdot_cmd_ != qdot;
    return ok();
  }
  [[nodiscard]] Vec2<double> joint_positions() const noexcept { return q_; }
  [[nodiscard]] const hw::MirrorLimits& limits() const noexcept { return config_.limits; }

  // ---- simulation ------------------------------------------------------------------------------

  /// Integrate the held joint rates for dt seconds; an axis reaching its limit stops there.
  Status step(double dt) noexcept {
    if (!std::isfinite(dt) || !(dt > 0.0))
      return fail(Errc::kInvalidArgument, "SteeringMirror::step: dt must be positive");
    const double m = config_.limits.max_angle;
    at_limit_ = false;
    for (int i = 0; i < 2; ++i) {
      const double q = q_(i) + qdot_cmd_(i) * dt;
      if (q > m || q < -m) at_limit_ = true;
      const double qc = std::clamp(q, -m, m);
      qdot_(i) = (qc - q_(i)) / dt;
      q_(i) = qc;
    }
    time_ += dt;
    return ok();
  }
  /// Stop both axes (zero rates).
  void stop() noexcept { qdot_cmd_.setZero(); }

  /// Actual joint rates over the last step (zero on an axis held at its limit).
  [[nodiscard]] Vec2<double> joint_velocities() const noexcept { return qdot_; }
  /// The held (saturated) command.
  [[nodiscard]] Vec2<double> commanded_velocity() const noexcept { return qdot_cmd_; }
  /// True when the last command was clamped to max_rate; when the last step hit a joint limit.
  [[nodiscard]] bool saturated() const noexcept { return saturated_; }
  [[nodiscard]] bool at_limit() const noexcept { return at_limit_; }
  [[nodiscard]] double time_s() const noexcept { return time_; }

  [[nodiscard]] const Pose3d& T_world_mirror() const noexcept { return config_.T_world_mirror; }
  /// The common pivot (reflection point) in the world.
  [[nodiscard]] Vec3<double> pivot() const noexcept { return config_.T_world_mirror.translation(); }
  /// Mirror normal in the mirror frame at joints q.
  [[nodiscard]] static Vec3<double> normal_mirror(const Vec2<double>& q) noexcept {
    // Rx(a) Ry(b) e_z = (sin b, -sin a cos b, cos a cos b).
    const double sa = std::sin(q.x()), ca = std::cos(q.x()), sb = std::sin(q.y()), cb = std::cos(q.y());
    return Vec3<double>(sb, -sa * cb, ca * cb);
  }
  /// Unit mirror normal in the world at the current joints.
  [[nodiscard]] Vec3<double> normal() const noexcept {
    return config_.T_world_mirror.linear() * normal_mirror(q_);
  }
  /// Reflection of a direction by a mirror of unit normal n: d - 2 (d . n) n.
  [[nodiscard]] static Vec3<double> reflect(const Vec3<double>& d, const Vec3<double>& n) noexcept {
    return d - 2.0 * d.dot(n) * n;
  }
  /// Reflection of a world direction by the mirror at its current joints.
  [[nodiscard]] Vec3<double> reflect(const Vec3<double>& d_world) const noexcept {
    return reflect(d_world, normal());
  }

 private:
  BasicSteeringMirror() = default;

  MirrorConfig config_{};
  Vec2<double> q_{Vec2<double>::Zero()};
  Vec2<double> qdot_{Vec2<double>::Zero()};
  Vec2<double> qdot_cmd_{Vec2<double>::Zero()};
  bool saturated_{false};
  bool at_limit_{false};
  double time_{0.0};
};

/// S is unused: a class template only so that its member functions are compiled where they are
/// called, not in every includer (docs/index.md, "Compile time").
using SteeringMirror = BasicSteeringMirror<double>;

/// What one camera of the rig sees of the laser spot.
struct SpotView {
  bool visible{false};   ///< spot lit, in front of the camera, inside the image, not occluded, facing it
  bool in_front{false};  ///< in front of the camera
  bool in_image{false};  ///< projection inside the image
  bool occluded{false};  ///< the organ hides the spot from this camera
  /// The camera is on the far side of the surface at the spot (normal . (camera - spot) <= 0):
  /// it looks at the back of the lit surface and cannot see the spot.
  bool back_face{false};
  Vec2<double> uv{Vec2<double>::Zero()};        ///< exact projection (pixels), when in front
  Vec2<double> measured{Vec2<double>::Zero()};  ///< uv plus the rig's pixel noise, when visible
};

/// Ground truth of the rig at one instant.
struct MirrorObservation {
  double time_s{0.0};
  Vec2<double> q{Vec2<double>::Zero()};             ///< mirror joints (rad)
  bool beam_on{false};                              ///< the laser is firing
  bool reflected{false};                            ///< the beam meets the mirror's reflecting face
  Vec3<double> beam_world{Vec3<double>::UnitZ()};   ///< unit reflected direction, world
  Vec3<double> beam_mirror{Vec3<double>::UnitZ()};  ///< the same in the mirror frame (0z of eq. (6))
  bool hit{false};                                  ///< the reflected beam meets the organ
  Vec3<double> spot_world{Vec3<double>::Zero()};    ///< 3-D spot P (world), when hit
  Vec3<double> spot_normal{Vec3<double>::UnitZ()};  ///< organ normal at the spot
  double distance{0.0};                             ///< d: pivot to spot (m), when hit (eq. (6))
  SpotView view[2];                                 ///< left (0) and right (1) camera
};

/// Options of a mirror rig.
struct MirrorRigOptions {
  double frame_rate_hz{25.0};  ///< camera frame rate: advance_frame() steps 1 / rate
  double pixel_noise{0.0};     ///< standard deviation of the measured spot position (pixels)
  std::uint64_t seed{1};       ///< seed of the pixel noise
  bool laser_on{true};         ///< fire the laser at construction
};

/// A steering mirror, a fixed laser aimed at its pivot, an organ and two cameras: the set-up of
/// Tamadazte 2014 Fig. 2 and §V.A. The rig reports the ground truth of the laser spot: reflected
/// direction, 3-D spot, image points and visibility in both cameras. step() and observe() are
/// noexcept and allocation-free.
template <typename S = double>
class BasicMirrorRig {
 public:
  /// Checked construction: the laser source must be finite and away from the pivot, the frame rate
  /// positive and the pixel noise >= 0.
  [[nodiscard]] static Result<BasicMirrorRig> create(const BasicSteeringMirror<S>& mirror,
                                                     const Vec3<double>& laser_source,
                                                     const Organ<double>& organ,
                                                     const PinholeCamera<double>& left,
                                                     const PinholeCamera<double>& right,
                                                     const MirrorRigOptions& options = {}) {
    if (!laser_source.allFinite()) return fail(Errc::kNotFinite, "MirrorRig: non-finite laser source");
    const Vec3<double> d = mirror.pivot() - laser_source;
    if (!(d.norm() > 1e-9))
      return fail(Errc::kDegenerate, "MirrorRig: the laser source is at the mirror pivot");
    if (!std::isfinite(options.frame_rate_hz) || !(options.frame_rate_hz > 0.0))
      return fail(Errc::kInvalidArgument, "MirrorRig: the frame rate must be positive");
    if (!std::isfinite(options.pixel_noise) || !(options.pixel_noise >= 0.0))
      return fail(Errc::kInvalidArgument, "MirrorRig: the pixel noise must be finite and >= 0");
    return BasicMirrorRig(mirror, laser_source, d.normalized(), organ, left, right, options);
  }

  [[nodiscard]] BasicSteeringMirror<S>& mirror() noexcept { return mirror_; }
  [[nodiscard]] const BasicSteeringMirror<S>& mirror() const noexcept { return mirror_; }
  [[nodiscard]] Laser& laser() noexcept { return laser_; }
  [[nodiscard]] const Laser& laser() const noexcept { return laser_; }
  [[nodiscard]] const Organ<double>& organ() const noexcept { return organ_; }
  [[nodiscard]] Organ<double>& organ() noexcept { return organ_; }
  /// Camera 0 (left) or 1 (right).
  [[nodiscard]] const PinholeCamera<double>& camera(int i) const noexcept { return i == 0 ? left_ : right_; }
  [[nodiscard]] const Vec3<double>& laser_source() const noexcept { return source_; }
  /// Unit direction of the incoming beam (source to pivot), world.
  [[nodiscard]] const Vec3<double>& laser_direction() const noexcept { return incoming_; }
  [[nodiscard]] double time_s() const noexcept { return time_; }
  [[nodiscard]] double frame_period_s() const noexcept { return 1.0 / options_.frame_rate_hz; }

  /// Advance the mirror and the organ's breathing clock by dt seconds.
  Status step(double dt) noexcept {
    TROCAR_TRY(mirror_.step(dt));
    time_ += dt;
    return ok();
  }
  /// Advance by one camera frame (1 / frame_rate_hz).
  Status advance_frame() noexcept { return step(frame_period_s()); }

  /// Ground truth now, without pixel noise (measured == uv).
  [[nodiscard]] MirrorObservation truth() const noexcept { return compute(); }

  /// Ground truth now, with the pixel noise drawn from the rig's seeded generator in `measured`
  /// (visible views only). Two draws per camera are made on every call, visible or not, so the
  /// random stream does not depend on the geometry: a camera losing the spot does not change the
  /// noise of the other camera or of later frames.
  [[nodiscard]] MirrorObservation observe() noexcept {
    MirrorObservation o = compute();
    for (SpotView& v : o.view) {
      const Vec2<double> n(rng_.normal(), rng_.normal());
      if (v.visible) v.measured += n * options_.pixel_noise;
    }
    return o;
  }

  /// Where the beam would hit the organ for joints q (now), without moving the mirror.
  [[nodiscard]] MirrorObservation truth_at(const Vec2<double>& q) const noexcept { return compute_at(q); }

 private:
  BasicMirrorRig(const BasicSteeringMirror<S>& mirror, const Vec3<double>& source,
                 const Vec3<double>& incoming, const Organ<double>& organ, const PinholeCamera<double>& left,
                 const PinholeCamera<double>& right, const MirrorRigOptions& options)
      : mirror_(mirror),
        source_(source),
        incoming_(incoming),
        organ_(organ),
        left_(left),
        right_(right),
        options_(options),
        rng_(options.seed) {
    if (options.laser_on) (void)laser_.fire();
  }

  MirrorObservation compute() const noexcept { return compute_at(mirror_.joint_positions()); }

  MirrorObservation compute_at(const Vec2<double>& q) const noexcept {
    MirrorObservation o;
    o.time_s = time_;
    o.q = q;
    o.beam_on = laser_.is_firing();
    const Mat3<double> R = mirror_.T_world_mirror().linear();
    const Vec3<double> n = R * BasicSteeringMirror<S>::normal_mirror(q);
    o.reflected = incoming_.dot(n) < 0.0;  // the beam arrives on the reflecting (+z) face
    o.beam_world = BasicSteeringMirror<S>::reflect(incoming_, n).normalized();
    o.beam_mirror = R.transpose() * o.beam_world;
    if (!o.reflected) return o;
    const Vec3<double> pivot = mirror_.pivot();
    const auto hit = organ_.intersect(pivot, o.beam_world, time_);
    if (!hit) return o;
    o.hit = true;
    o.spot_world = hit->point;
    o.spot_normal = hit->normal;
    o.distance = hit->t;
    for (int i = 0; i < 2; ++i) {
      const PinholeCamera<double>& cam = camera(i);
      SpotView& v = o.view[i];
      const auto uv = cam.project(o.spot_world);
      if (!uv) continue;
      v.in_front = true;
      v.uv = *uv;
      v.measured = *uv;
      v.in_image = cam.in_image(*uv);
      // Occlusion: the camera's line of sight must meet the organ first at the spot.
      const Vec3<double> c = cam.centre_world();
      const Vec3<double> to_spot = o.spot_world - c;
      const double range = to_spot.norm();
      const auto first = organ_.intersect(c, to_spot, time_);
      v.occluded = first && first->t < range - 1e-6 * std::max(1.0, range) - 1e-9;
      // Back face: the lit side is the one the surface normal (turned towards the beam) points to.
      v.back_face = !(o.spot_normal.dot(c - o.spot_world) > 0.0);
      v.visible = o.beam_on && v.in_image && !v.occluded && !v.back_face;
    }
    return o;
  }

  BasicSteeringMirror<S> mirror_;
  Laser laser_{};
  Vec3<double> source_;
  Vec3<double> incoming_;
  Organ<double> organ_;
  PinholeCamera<double> left_;
  PinholeCamera<double> right_;
  MirrorRigOptions options_;
  double time_{0.0};
  Rng rng_;
};

/// S is unused: a class template only so that its member functions are compiled where they are
/// called, not in every includer (docs/index.md, "Compile time").
using MirrorRig = BasicMirrorRig<double>;

/// A ready-made rig like the test bench of Tamadazte 2014 §V.A, in metres: the mirror pivot at the world
/// origin, the laser arriving along +x, the beam reflected along +z at rest onto `organ` (a plane
/// or the 5 mm hills about 50 mm away), two 640x480 cameras 38 mm apart beside the mirror, looking
/// at the spot region. With `organ_shape` Ellipsoid the organ is a cavity wall around the spot.
template <typename S = double>
[[nodiscard]] Result<BasicMirrorRig<S>> make_default_mirror_rig(OrganShape organ_shape = OrganShape::Plane,
                                                                const MirrorRigOptions& options = {}) {
  constexpr double kDistance = 0.05;
  MirrorConfig mc;
  // Mirror frame: z = rest normal, bisector of -incoming (-x) and the rest beam (+z); x = the
  // alpha axis, perpendicular to the plane of incidence (world y).
  Mat3<double> R;
  R.col(0) = Vec3<double>(0.0, 1.0, 0.0);
  R.col(2) = Vec3<double>(-1.0, 0.0, 1.0).normalized();
  R.col(1) = R.col(2).cross(R.col(0));
  mc.T_world_mirror = se3::make_pose<double>(R, Vec3<double>::Zero());
  auto mirror = BasicSteeringMirror<S>::create(mc);
  if (!mirror) return mirror.error();

  Result<Organ<double>> organ = fail(Errc::kInvalidArgument, "make_default_mirror_rig: unknown organ shape");
  switch (organ_shape) {
    case OrganShape::Plane:
      organ = Organ<double>::plane(Vec3<double>(0, 0, kDistance), Vec3<double>(0, 0, -1));
      break;
    case OrganShape::Hills:
      organ = Organ<double>::hills(Vec3<double>(0, 0, kDistance), Vec3<double>(0, 0, -1));
      break;
    case OrganShape::Ellipsoid:
      organ = Organ<double>::ellipsoid(Vec3<double>(0, 0, 0.0), Vec3<double>(0.08, 0.08, kDistance));
      break;
  }
  if (!organ) return organ.error();

  const Intrinsics<double> k = make_intrinsics<double>(640, 480, 0.2);
  const Vec3<double> target(0.0, 0.0, kDistance);
  auto left = PinholeCamera<double>::create(k, look_at<double>(Vec3<double>(-0.019, -0.005, 0.0), target));
  auto right = PinholeCamera<double>::create(k, look_at<double>(Vec3<double>(0.019, -0.005, 0.0), target));
  if (!left) return left.error();
  if (!right) return right.error();
  return BasicMirrorRig<S>::create(*mirror, Vec3<double>(-0.03, 0.0, 0.0), *organ, *left, *right, options);
}

static_assert(hw::SteeringMirror<SteeringMirror>);

}  // namespace trocar::sim

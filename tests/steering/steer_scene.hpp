// Test scene of the steering module: the simulated mirror rig of trocar/sim/mirror.hpp with its exact
// and coarse (Tamadazte 2014 §V.B) weak calibrations, random starts and targets, and a point-to-point
// run of the trifocal law that records both image trajectories. Not part of the library.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <trocar/control/trifocal_steering.hpp>
#include <trocar/core/command.hpp>
#include <trocar/core/lie.hpp>
#include <trocar/core/random.hpp>
#include <trocar/geometry/fundamental.hpp>
#include <trocar/sim/mirror.hpp>
#include <vector>

namespace trocar::test {

/// Rig options with seeded pixel noise.
inline sim::MirrorRigOptions rig_options(double sigma, std::uint64_t seed) {
  sim::MirrorRigOptions opt;
  opt.pixel_noise = sigma;
  opt.seed = seed;
  return opt;
}

/// Calibration errors of a coarse weak calibration (Tamadazte 2014 §V.B: poses and D guessed).
struct CalibrationError {
  double translation_m{0.0};  ///< |error| of each camera's position in frame 0
  double rotation_rad{0.0};   ///< angle of each camera's orientation error
  double focal_rel{0.0};      ///< relative focal length error
  double centre_px{0.0};      ///< principal point error (pixels, per axis)
};

/// The fundamental matrices of a rig (frame 0 = the world: pivot at the origin, z along the rest beam).
struct RigFundamentals {
  Mat3<double> F_0L, F_0R, F_LR;
};

/// The camera pose and intrinsics of camera i, perturbed by `err` in random directions.
inline void perturbed_camera(const sim::MirrorRig& rig, int i, const CalibrationError& err, Rng& rng,
                             Mat3<double>& A, Pose3d& T) {
  const sim::PinholeCamera<double>& cam = rig.camera(i);
  hw::Intrinsics<double> k = cam.intrinsics();
  const double f = 1.0 + rng.uniform(-err.focal_rel, err.focal_rel);
  k.fx *= f;
  k.fy *= f;
  k.cx += rng.uniform(-err.centre_px, err.centre_px);
  k.cy += rng.uniform(-err.centre_px, err.centre_px);
  A = k.A();
  Vec3<double> dt(rng.normal(), rng.normal(), rng.normal());
  Vec3<double> dr(rng.normal(), rng.normal(), rng.normal());
  dt = dt.normalized() * err.translation_m;
  dr = dr.normalized() * err.rotation_rad;
  T = cam.T_world_cam();
  T.linear() = (so3::exp<double>(dr) * T.linear()).eval();
  T.translation() += dt;
}

inline RigFundamentals rig_fundamentals(const sim::MirrorRig& rig, const CalibrationError& err, Rng& rng) {
  Mat3<double> AL, AR;
  Pose3d TL, TR;
  perturbed_camera(rig, 0, err, rng, AL, TL);
  perturbed_camera(rig, 1, err, rng, AR, TR);
  RigFundamentals f;
  f.F_0L = *geometry::laser_fundamental<double>(AL, TL);
  f.F_0R = *geometry::laser_fundamental<double>(AR, TR);
  f.F_LR = *geometry::fundamental_from_pose<double>(AL, AR, Pose3d(TL.inverse() * TR));
  return f;
}

/// Drive the mirror to joints q (through a wide gate, a few frames).
inline bool move_mirror_to(sim::MirrorRig& rig, const Vec2<double>& q) {
  CommandLimits<2> wide;
  wide.max_velocity = Vec2<double>::Constant(1e3);
  wide.max_acceleration = Vec2<double>::Constant(1e6);
  auto gate = CommandGate<2>::create(wide, rig.frame_period_s());
  for (int k = 0; k < 10; ++k) {
    const Vec2<double> e = q - rig.mirror().joint_positions();
    if (e.norm() < 1e-12) break;
    (void)rig.mirror().command_velocity(gate->check(e / rig.frame_period_s()));
    if (!rig.advance_frame()) return false;
  }
  (void)rig.mirror().command_velocity(gate->stop(StopReason::kRequested, nullptr));
  return (rig.mirror().joint_positions() - q).norm() < 1e-9;
}

/// D identified in the images with the given F (Tamadazte 2014 §V.B), from moves of `d` rad about the current
/// joints.
inline Result<Mat2<double>> identify_d(sim::MirrorRig& rig, const RigFundamentals& f, double d = 0.004) {
  const Vec2<double> q0 = rig.mirror().joint_positions();
  auto spot = [&](control::StereoSpot<double>& s) {
    const sim::MirrorObservation o = rig.observe();
    s.p_L = o.view[0].measured;
    s.p_R = o.view[1].measured;
    return o.view[0].visible && o.view[1].visible;
  };
  control::StereoSpot<double> s0, s1, s2;
  if (!spot(s0)) return fail(Errc::kNotVisible, "identify_d: spot not visible");
  if (!move_mirror_to(rig, q0 + Vec2<double>(d, 0)) || !spot(s1))
    return fail(Errc::kNotVisible, "identify_d: spot lost");
  if (!move_mirror_to(rig, q0 + Vec2<double>(0, d)) || !spot(s2))
    return fail(Errc::kNotVisible, "identify_d: spot lost");
  if (!move_mirror_to(rig, q0)) return fail(Errc::kDeviceError, "identify_d: cannot go back");
  return control::identify_mirror_d<double>(f.F_0L, f.F_0R, s0, s1, d, s2, d);
}

/// A joint position whose spot both cameras see, uniform in [-r, r]^2.
inline Vec2<double> random_visible_joints(const sim::MirrorRig& rig, Rng& rng, double r) {
  for (int k = 0; k < 1000; ++k) {
    const Vec2<double> q(rng.uniform(-r, r), rng.uniform(-r, r));
    const sim::MirrorObservation o = rig.truth_at(q);
    if (o.view[0].visible && o.view[1].visible) return q;
  }
  return Vec2<double>::Zero();
}

/// What one point-to-point run recorded.
struct SteerRun {
  std::vector<Vec2<double>> uv_L, uv_R;  ///< true spot before each iteration
  std::vector<Vec2<double>> qdot;        ///< commanded joint rates
  Vec2<double> target_L{Vec2<double>::Zero()}, target_R{Vec2<double>::Zero()};  ///< true final spots
  int iterations_to{-1};  ///< first iteration with |e_L| and |e_R| < tol, -1 if never
  bool failed{false};     ///< the law refused or the spot was lost
  Errc error{Errc::kInvalidArgument};
};

/// Distance of p from the segment [a, b].
inline double segment_distance(const Vec2<double>& p, const Vec2<double>& a, const Vec2<double>& b) {
  const Vec2<double> ab = b - a;
  const double L2 = ab.squaredNorm();
  const double t = L2 > 0.0 ? std::clamp((p - a).dot(ab) / L2, 0.0, 1.0) : 0.0;
  return (a + t * ab - p).norm();
}

/// Largest distance of a trajectory from the straight segment between its start and `end`.
inline double max_line_deviation(const std::vector<Vec2<double>>& path, const Vec2<double>& end) {
  double m = 0.0;
  for (const Vec2<double>& p : path) m = std::max(m, segment_distance(p, path.front(), end));
  return m;
}

/// Steer from the current joints to the spot of joints q_target (seen in the left image) for n
/// iterations, the right target transferred each cycle via LF_R from the current spots.
inline SteerRun steer_to(sim::MirrorRig& rig, const control::TrifocalSteeringLaw<double>& law,
                         const Mat3<double>& F_LR, CommandGate<2>& gate, const Vec2<double>& q_target, int n,
                         double tol = 0.5) {
  SteerRun run;
  const sim::MirrorObservation goal = rig.truth_at(q_target);
  run.target_L = goal.view[0].uv;
  run.target_R = goal.view[1].uv;
  gate.reset();
  for (int i = 0; i < n; ++i) {
    const sim::MirrorObservation t = rig.truth();
    run.uv_L.push_back(t.view[0].uv);
    run.uv_R.push_back(t.view[1].uv);
    if (run.iterations_to < 0 && (t.view[0].uv - run.target_L).norm() < tol &&
        (t.view[1].uv - run.target_R).norm() < tol)
      run.iterations_to = i;
    const sim::MirrorObservation o = rig.observe();
    if (!o.view[0].visible || !o.view[1].visible) {
      run.failed = true;
      run.error = Errc::kNotVisible;
      break;
    }
    const Vec2<double>& pL = o.view[0].measured;
    const Vec2<double>& pR = o.view[1].measured;
    auto pR_star = geometry::transfer_point_anchored<double>(F_LR, run.target_L, pL, pR);
    Result<control::TrifocalCommand<double>> c =
        pR_star ? law.compute(pL, pR, run.target_L, *pR_star)
                : Result<control::TrifocalCommand<double>>(pR_star.error());
    if (!c) {
      run.failed = true;
      run.error = c.error().code;
      (void)rig.mirror().command_velocity(gate.stop(StopReason::kSafetyCheck, nullptr));
      break;
    }
    const CheckedCommand<2> cmd = gate.check(c->qdot);
    run.qdot.push_back(cmd.velocity());
    (void)rig.mirror().command_velocity(cmd);
    (void)rig.advance_frame();
  }
  (void)rig.mirror().command_velocity(gate.stop(StopReason::kRequested, nullptr));
  return run;
}

}  // namespace trocar::test

// The laser calibration chain of Gras 2016 §III in simulation: a stereoscope on robot 1, a laser
// on robot 2, hand-eye from time-matched samples, base-to-base (eq. (2)-(3)), pivot tool, laser
// axis (eq. (4)), grid compensation (eq. (5), T_error), then laser targeting of stereo points.
// Shared by examples/laser_calibration and tests/calib/test_chain.cpp.
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <span>
#include <vector>

#include "trocar/calib/base_to_base.hpp"
#include "trocar/calib/grid_compensation.hpp"
#include "trocar/calib/hand_eye.hpp"
#include "trocar/calib/pivot.hpp"
#include "trocar/calib/sample_matching.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/random.hpp"
#include "trocar/geometry/lines3d.hpp"
#include "trocar/geometry/registration.hpp"
#include "trocar/hw/types.hpp"

namespace trocar::example {

inline constexpr double kDeg = std::numbers::pi / 180.0;

/// Noise and sizes of the simulated chain. Defaults follow Gras 2016 §III where it states them
/// (0.2 px stereo reprojection, over 4000 base-to-base samples, a 60 mm working distance) and
/// the KUKA iiwa's readback repeatability elsewhere.
struct ChainConfig {
  std::uint64_t seed{1};
  // robots (both): readback noise per reading, rate, timestamp jitter
  double robot_sigma_t{0.05e-3};       ///< m per axis
  double robot_sigma_r{0.005 * kDeg};  ///< rad per axis
  double robot_rate_hz{250.0};
  double jitter_s{0.2e-3};  ///< uniform ± on the true sampling times
  /// Absolute-accuracy error of each robot: its readback position is off by G (p - c), G with
  /// N(0, σ²) entries (m per m): the kinematic error that rigid calibrations average over the
  /// workspace and that T_error removes locally.
  double robot_distortion{0.001};
  // stereoscope
  double focal_px{1000.0};
  double baseline_m{0.005};
  double baseline_bias{0.005};    ///< relative error of the calibrated baseline
  double pixel_sigma{0.2};        ///< px, per coordinate
  double disparity_bias_px{0.5};  ///< stereo calibration error (a 0.03° vergence error)
  double camera_rate_hz{30.0};
  double camera_clock_offset_s{0.0123};  ///< t_robot = t_camera + offset (known from a sync step)
  double working_distance_m{0.06};
  // grid: rows x cols points, spacing
  int grid_rows{4};
  int grid_cols{11};
  double grid_spacing_m{0.005};
  // sizes
  double hand_eye_seconds{20.0};
  int base_samples{4000};
  int pivot_poses{100};
  int laser_poses{20};
  double align_sigma_m{0.2e-3};  ///< manual alignment of the laser dot (per axis, across the beam)
  int corner_shots{5};
  int targets{100};
};

/// What each stage got, against the simulated truth.
struct ChainReport {
  std::size_t camera_frames{0}, matched{0}, refused{0};
  double hand_eye_rot{0}, hand_eye_trans{0};
  double b2b_rot{0}, b2b_trans{0}, b2b_rms{0};
  double pivot_tip{0}, pivot_point{0}, pivot_rmse{0};
  double laser_dir{0}, laser_origin{0}, eq4_dir{0}, nominal_dir{0};
  double corner_err{0}, t_error_rms{0};
  double predicted_sigma{0};  ///< σ of a target's stereo error across the beam (from pixel noise)
  std::vector<double> err_final, err_no_compensation, err_nominal_laser;  ///< per target, m
};

namespace chain_detail {

inline Vec3<double> gauss3(Rng& r, double s) {
  return Vec3<double>(r.normal(0, s), r.normal(0, s), r.normal(0, s));
}

inline Pose3d noisy(Rng& r, const Pose3d& T, double sr, double st) {
  Pose3d N = T;
  N.linear() = so3::exp<double>(gauss3(r, sr)) * T.linear();
  N.translation() += gauss3(r, st);
  return N;
}

/// A rotation whose z axis is `z` (unit), rolled by `roll` about it.
inline Mat3<double> look_along(const Vec3<double>& z, double roll) {
  const Mat3<double> R0 = Eigen::Quaterniond::FromTwoVectors(Vec3<double>::UnitZ(), z).toRotationMatrix();
  return R0 * so3::exp<double>(Vec3<double>(0, 0, roll));
}

/// The simulated world: true transforms and the devices' noise.
struct World {
  ChainConfig c;
  Rng rng;
  Pose3d T_b1_b2, X1;             // base1 <- base2, flange1 <- cam
  Pose3d T_b1_grid;               // calibration grid (hand-eye target and compensation grid)
  Pose3d T_f1_f2;                 // the board coupling the flanges
  Vec3<double> tip_f2;            // pivot tool tip in flange 2
  Vec3<double> pivot_b2;          // pivot point in base 2
  Vec3<double> laser_o, laser_d;  // true beam in flange 2
  Vec3<double> nominal_o{0, 0, 0.085};
  std::vector<Vec3<double>> grid;  // grid points in the grid frame
  std::vector<Vec2<double>> grid_uv;
  Mat3<double> G1, G2;  // the robots' kinematic error fields
  Vec3<double> c1{0.5, 0.0, 0.4}, c2{0.5, 0.0, 0.3};

  explicit World(const ChainConfig& cfg) : c(cfg), rng(cfg.seed) {
    T_b1_b2 = se3::make_pose<double>(so3::exp<double>(Vec3<double>(0.02, -0.03, std::numbers::pi * 0.97)),
                                     Vec3<double>(1.1, 0.15, 0.02));
    X1 = se3::make_pose<double>(so3::exp<double>(Vec3<double>(0.3, -0.2, 1.2)),
                                Vec3<double>(0.03, -0.01, 0.12));
    // z of the grid points into the table: the cameras and the laser look down along it
    T_b1_grid = se3::make_pose<double>(Mat3<double>(so3::exp<double>(Vec3<double>(0, 0, 0.4)) *
                                                    so3::exp<double>(Vec3<double>(std::numbers::pi, 0, 0))),
                                       Vec3<double>(0.55, 0.05, 0.05));
    T_f1_f2 = se3::make_pose<double>(so3::exp<double>(Vec3<double>(std::numbers::pi, 0.1, 0)),
                                     Vec3<double>(0.0, 0.05, 0.2));
    tip_f2 = Vec3<double>(0.001, -0.0015, 0.12);
    pivot_b2 = Vec3<double>(0.45, -0.1, 0.08);
    laser_o = Vec3<double>(0.0008, -0.0005, 0.085);
    laser_d = so3::exp<double>(Vec3<double>(1.2 * kDeg, -0.9 * kDeg, 0)) * Vec3<double>::UnitZ();
    for (int i = 0; i < 9; ++i) G1(i / 3, i % 3) = rng.normal(0, c.robot_distortion);
    for (int i = 0; i < 9; ++i) G2(i / 3, i % 3) = rng.normal(0, c.robot_distortion);
    for (int j = 0; j < c.grid_rows; ++j)
      for (int i = 0; i < c.grid_cols; ++i) {
        grid.emplace_back(i * c.grid_spacing_m, j * c.grid_spacing_m, 0.0);
        grid_uv.emplace_back(double(i) / (c.grid_cols - 1), double(j) / (c.grid_rows - 1));
      }
  }

  /// What robot 1 or 2 reads back at the true flange pose T (kinematic error and noise).
  Pose3d read1(const Pose3d& T) { return read(T, G1, c1); }
  Pose3d read2(const Pose3d& T) { return read(T, G2, c2); }
  /// Where robot 2's flange really goes when commanded to T (its controller believes its readback).
  Pose3d reach2(const Pose3d& T_cmd) {
    Pose3d T = noisy(rng, T_cmd, c.robot_sigma_r, c.robot_sigma_t);
    T.translation() -= G2 * (T_cmd.translation() - c2);
    return T;
  }
  Pose3d read(const Pose3d& T, const Mat3<double>& G, const Vec3<double>& centre) {
    Pose3d N = noisy(rng, T, c.robot_sigma_r, c.robot_sigma_t);
    N.translation() += G * (T.translation() - centre);
    return N;
  }

  /// Triangulated point (left camera frame, with the calibrated, biased baseline) of a true point.
  Vec3<double> triangulate(const Vec3<double>& p_cam) {
    const double f = c.focal_px;
    const double ul = f * p_cam.x() / p_cam.z() + rng.normal(0, c.pixel_sigma);
    const double vl = f * p_cam.y() / p_cam.z() + rng.normal(0, c.pixel_sigma);
    const double ur = f * (p_cam.x() - c.baseline_m) / p_cam.z() + rng.normal(0, c.pixel_sigma);
    const double vr = f * p_cam.y() / p_cam.z() + rng.normal(0, c.pixel_sigma);
    const double z = f * c.baseline_m * (1.0 + c.baseline_bias) / (ul - ur + c.disparity_bias_px);
    return Vec3<double>(ul * z / f, 0.5 * (vl + vr) * z / f, z);
  }

  /// The grid's pose in the camera from one stereo frame (triangulate, then register).
  Pose3d measure_grid(const Pose3d& T_cam_grid) {
    std::vector<Vec3<double>> p(grid.size());
    for (std::size_t k = 0; k < grid.size(); ++k) p[k] = triangulate(T_cam_grid * grid[k]);
    auto r = geometry::register_points<double>(p, grid);
    return r ? r->T_a_b : Pose3d::Identity();
  }

  /// Camera pose about the grid centre at time t (slow orbit, tilts up to about 25°, roll 30°).
  Pose3d T_grid_cam(double t) const {
    const Vec3<double> centre(0.5 * (c.grid_cols - 1) * c.grid_spacing_m,
                              0.5 * (c.grid_rows - 1) * c.grid_spacing_m, 0);
    const double a = 25 * kDeg * std::sin(0.31 * t), b = 25 * kDeg * std::sin(0.23 * t + 1.0);
    const double roll = 30 * kDeg * std::sin(0.17 * t + 0.5);
    const double dist = c.working_distance_m + 0.008 * std::sin(0.41 * t);
    const Vec3<double> z = Vec3<double>(std::sin(a), std::sin(b), 1.0).normalized();  // looks along +z_grid
    Pose3d T = Pose3d::Identity();
    T.linear() = look_along(z, roll);
    T.translation() = centre - dist * T.linear().col(2);
    return T;
  }
};

}  // namespace chain_detail

/// Runs the whole chain once.
inline Result<ChainReport> run_chain(const ChainConfig& cfg) {
  chain_detail::World w(cfg);
  Rng& rng = w.rng;
  ChainReport rep;
  const double dt_robot = 1.0 / cfg.robot_rate_hz;

  // ---- 1. hand-eye of the stereoscope on robot 1, from time-matched samples ----------------------
  std::vector<hw::CartesianState> r1;
  for (double t = 0.0; t < cfg.hand_eye_seconds + 0.1; t += dt_robot) {
    const double tt = t + rng.uniform(-cfg.jitter_s, cfg.jitter_s);
    hw::CartesianState s;
    s.timestamp_s = tt;
    const Pose3d T_b1_f1 = w.T_b1_grid * w.T_grid_cam(tt) * w.X1.inverse();
    s.T_base_tool = w.read1(T_b1_f1);
    r1.push_back(s);
  }
  std::vector<hw::PoseSample> cam;
  for (double tc = 0.05; tc + cfg.camera_clock_offset_s < cfg.hand_eye_seconds;
       tc += 1.0 / cfg.camera_rate_hz) {
    const double t = tc + cfg.camera_clock_offset_s + rng.uniform(-cfg.jitter_s, cfg.jitter_s);
    const Pose3d T_cam_grid = w.T_grid_cam(t).inverse();
    cam.push_back(hw::PoseSample{tc, w.measure_grid(T_cam_grid), true, 0.0});
  }
  rep.camera_frames = cam.size();
  calib::SampleMatchOptions mo;
  mo.pose_to_robot_offset_s = cfg.camera_clock_offset_s;
  mo.max_time_difference_s = 1.5 * dt_robot;
  auto matched = calib::match_samples<hw::CartesianState>(r1, cam, mo);
  if (!matched) return matched.error();
  rep.matched = matched->accepted();
  rep.refused = matched->refused();
  calib::HandEyeOptions ho;
  ho.method = calib::HandEyeMethod::kDaniilidis;  // the paper's dual-quaternion method
  auto he = calib::calibrate_hand_eye(matched->eye_in_hand(), ho);
  if (!he) return he.error();
  const Pose3d X1_hat = he->T_flange_cam;
  rep.hand_eye_rot = so3::angle_between<double>(X1_hat.linear(), w.X1.linear());
  rep.hand_eye_trans = (X1_hat.translation() - w.X1.translation()).norm();

  // ---- 2. base-to-base, flanges screwed to one board, robot 2 read on its own clock -------------
  std::vector<hw::CartesianState> k1, k2;
  const double phase = 0.37 * dt_robot;
  for (int i = 0; i < cfg.base_samples + 2; ++i) {
    const double t = i * dt_robot;
    const auto pose1 = [&](double s) {
      const Vec3<double> wv(0.6 * std::sin(0.7 * s), 0.5 * std::sin(0.53 * s + 1.0),
                            0.8 * std::sin(0.37 * s + 2.0));
      const Vec3<double> p(0.5 + 0.15 * std::sin(0.29 * s), 0.15 * std::sin(0.43 * s + 0.3),
                           0.4 + 0.1 * std::sin(0.61 * s));
      return se3::make_pose<double>(so3::exp<double>(wv), p);
    };
    const double t1 = t + rng.uniform(-cfg.jitter_s, cfg.jitter_s);
    const double t2 = t + phase + rng.uniform(-cfg.jitter_s, cfg.jitter_s);
    hw::CartesianState a, b;
    a.timestamp_s = t1;
    a.T_base_tool = w.read1(pose1(t1));
    b.timestamp_s = t2;
    b.T_base_tool = w.read2(Pose3d(w.T_b1_b2.inverse() * pose1(t2) * w.T_f1_f2));
    k1.push_back(a);
    k2.push_back(b);
  }
  const std::vector<hw::PoseSample> k2s = calib::as_pose_samples<hw::CartesianState>(k2);
  calib::SampleMatchOptions mo2;
  mo2.max_time_difference_s = 1.5 * dt_robot;
  auto pairs = calib::match_samples<hw::CartesianState>(k1, k2s, mo2);
  if (!pairs) return pairs.error();
  calib::HandEyeOptions ho2;
  ho2.method = calib::HandEyeMethod::kDaniilidis;
  auto b2b = calib::calibrate_base_to_base<double>(pairs->T_base_flange, pairs->T_cam_target, ho2);
  if (!b2b) return b2b.error();
  const Pose3d T_b1_b2_hat = b2b->T_base1_base2;
  rep.b2b_rot = so3::angle_between<double>(T_b1_b2_hat.linear(), w.T_b1_b2.linear());
  rep.b2b_trans = (T_b1_b2_hat.translation() - w.T_b1_b2.translation()).norm();
  rep.b2b_rms = b2b->translation_rms;

  // ---- 3. pivot tool on robot 2 -----------------------------------------------------------------
  std::vector<Pose3d> piv;
  for (int i = 0; i < cfg.pivot_poses; ++i) {
    const Vec3<double> axis = Vec3<double>(rng.normal(), rng.normal(), 0).normalized();
    const Mat3<double> R = chain_detail::look_along(Vec3<double>(0, 0, -1), rng.uniform(-1, 1)) *
                           so3::exp<double>(Vec3<double>(rng.uniform(5, 30) * kDeg * axis));
    const Pose3d T = se3::make_pose<double>(R, Vec3<double>(w.pivot_b2 - R * w.tip_f2));
    piv.push_back(w.read2(T));
  }
  auto pc = calib::calibrate_pivot<double>(piv);
  if (!pc) return pc.error();
  rep.pivot_tip = (pc->p_flange_tip - w.tip_f2).norm();
  rep.pivot_point = (pc->p_base_pivot - w.pivot_b2).norm();
  rep.pivot_rmse = pc->rmse;

  // ---- 4. laser axis from poses aimed at the pivot (eq. (4)) ------------------------------------
  const auto beam_pose = [&](const Vec3<double>& o, const Vec3<double>& d, const Vec3<double>& target,
                             const Vec3<double>& dir_base, double standoff, double roll) {
    // flange pose whose beam (o, d) runs along dir_base through target, standoff from the tip
    const Mat3<double> R = Eigen::Quaterniond::FromTwoVectors(d, dir_base).toRotationMatrix();
    const Mat3<double> Rr = so3::exp<double>(Vec3<double>(roll * dir_base)) * R;
    return se3::make_pose<double>(Rr, Vec3<double>(target - Rr * (o + standoff * d)));
  };
  const auto random_down = [&](double max_tilt) {
    const Vec3<double> axis = Vec3<double>(rng.normal(), rng.normal(), 0).normalized();
    return Vec3<double>(so3::exp<double>(Vec3<double>(rng.uniform(0, max_tilt) * axis)) *
                        Vec3<double>(0, 0, -1));
  };
  const auto across = [&](const Vec3<double>& d, double s) {  // Gaussian offset perpendicular to d
    const Vec3<double> g = chain_detail::gauss3(rng, s);
    return Vec3<double>(g - d * d.dot(g));
  };
  std::vector<Pose3d> las;
  for (int i = 0; i < cfg.laser_poses; ++i) {
    const Vec3<double> u = random_down(30 * kDeg);
    const Vec3<double> aim = w.pivot_b2 + across(u, cfg.align_sigma_m);
    const Pose3d T = beam_pose(w.laser_o, w.laser_d, aim, u, rng.uniform(0.05, 0.15), rng.uniform(-1, 1));
    las.push_back(w.read2(T));
  }
  auto ax = calib::laser_axis<double>(las, pc->p_base_pivot, w.nominal_o);
  if (!ax) return ax.error();
  const geometry::Line3<double> beam = ax->beam_flange;
  rep.laser_dir = std::acos(std::clamp(beam.direction.dot(w.laser_d), -1.0, 1.0));
  {
    const Vec3<double> at = beam.origin + 0.1 * beam.direction;  // beam point at a 10 cm standoff
    const Vec3<double> v = at - w.laser_o;
    rep.laser_origin = (v - w.laser_d * w.laser_d.dot(v)).norm();
  }
  const Pose3d T_f2_laser_nominal = se3::make_pose<double>(Mat3<double>::Identity(), w.nominal_o);
  auto d4 = calib::laser_direction<double>(las, T_f2_laser_nominal, pc->p_base_pivot);
  if (!d4) return d4.error();
  rep.eq4_dir = std::acos(std::clamp(d4->direction.dot(w.laser_d), -1.0, 1.0));
  rep.nominal_dir = std::acos(std::clamp(w.laser_d.z(), -1.0, 1.0));

  // ---- 5. grid compensation: stereo grid in base 2 against laser lines on its corners -----------
  const Pose3d T_b2_b1_hat = T_b1_b2_hat.inverse();
  const Pose3d T_b2_grid = w.T_b1_b2.inverse() * w.T_b1_grid;
  std::vector<Vec3<double>> p_stereo(w.grid.size());
  {
    const Pose3d T_grid_cam = w.T_grid_cam(3.0);
    const Pose3d T_b1_f1 = w.T_b1_grid * T_grid_cam * w.X1.inverse();
    const Pose3d T_b1_f1_read = w.read1(T_b1_f1);
    for (std::size_t k = 0; k < w.grid.size(); ++k)
      p_stereo[k] = T_b2_b1_hat * (T_b1_f1_read * (X1_hat * w.triangulate(T_grid_cam.inverse() * w.grid[k])));
  }
  const std::array<int, 4> corner_index{0, (cfg.grid_rows - 1) * cfg.grid_cols,
                                        cfg.grid_rows * cfg.grid_cols - 1,
                                        cfg.grid_cols - 1};  // corners 1 (0,0), 2 (0,1), 3 (1,1), 4 (1,0)
  std::array<std::vector<geometry::Line3<double>>, 4> lines;
  double corner_sq = 0.0;
  for (int k = 0; k < 4; ++k) {
    const Vec3<double> corner =
        T_b2_grid * w.grid[static_cast<std::size_t>(corner_index[static_cast<std::size_t>(k)])];
    for (int s = 0; s < cfg.corner_shots; ++s) {
      const Vec3<double> u = random_down(25 * kDeg);
      const Pose3d T = beam_pose(w.laser_o, w.laser_d, Vec3<double>(corner + across(u, cfg.align_sigma_m)), u,
                                 rng.uniform(0.06, 0.14), rng.uniform(-1, 1));
      const Pose3d Tr = w.read2(T);
      lines[static_cast<std::size_t>(k)].push_back(
          geometry::Line3<double>{Tr * beam.origin, Tr.linear() * beam.direction});
    }
  }
  std::array<std::span<const geometry::Line3<double>>, 4> line_views{lines[0], lines[1], lines[2], lines[3]};
  auto comp = calib::compensate_laser_targeting<double>(line_views, w.grid_uv, p_stereo);
  if (!comp) return comp.error();
  for (int k = 0; k < 4; ++k) {
    const Vec3<double> corner =
        T_b2_grid * w.grid[static_cast<std::size_t>(corner_index[static_cast<std::size_t>(k)])];
    corner_sq += (comp->corners[static_cast<std::size_t>(k)].point - corner).squaredNorm();
  }
  rep.corner_err = std::sqrt(corner_sq / 4.0);
  rep.t_error_rms = comp->rms;

  // ---- 6. targeting: stereo point -> base 2 -> T_error -> aim the laser; hit on the surface -----
  const double z = cfg.working_distance_m;
  rep.predicted_sigma = z * cfg.pixel_sigma / cfg.focal_px;  // lateral σ of one stereo point
  const Vec3<double> n_b2 = T_b2_grid.linear().col(2);       // surface normal (towards the robots)
  for (int i = 0; i < cfg.targets; ++i) {
    const Vec3<double> q_grid(rng.uniform(-0.005, 0.055), rng.uniform(-0.005, 0.02),
                              rng.uniform(-0.01, 0.01));
    const Vec3<double> q_b2 = T_b2_grid * q_grid;
    // robot 1 brings the target into view at the working distance, camera tilted up to 15°
    const Vec3<double> axis = Vec3<double>(rng.normal(), rng.normal(), 0).normalized();
    Pose3d T_grid_cam = Pose3d::Identity();
    T_grid_cam.linear() = chain_detail::look_along(
        Vec3<double>(so3::exp<double>(Vec3<double>(rng.uniform(0, 15) * kDeg * axis)) *
                     Vec3<double>(0, 0, 1)),
        rng.uniform(-1, 1));
    T_grid_cam.translation() = q_grid - z * T_grid_cam.linear().col(2);
    const Pose3d T_b1_f1 = w.T_b1_grid * T_grid_cam * w.X1.inverse();
    const Pose3d T_b1_f1_read = w.read1(T_b1_f1);
    const Vec3<double> p_cam = w.triangulate(T_grid_cam.inverse() * q_grid);
    const Vec3<double> p_b2 = T_b2_b1_hat * (T_b1_f1_read * (X1_hat * p_cam));
    const Vec3<double> u = random_down(20 * kDeg);
    const double standoff = rng.uniform(0.06, 0.14), roll = rng.uniform(-1, 1);
    const auto hit = [&](const Pose3d& T_cmd) {  // true beam of a commanded pose on the target's surface
      const Pose3d T = w.reach2(T_cmd);
      const Vec3<double> o = T * w.laser_o, d = T.linear() * w.laser_d;
      const double s = n_b2.dot(q_b2 - o) / n_b2.dot(d);
      return Vec3<double>(o + s * d);
    };
    const Vec3<double> aim = comp->T_error * p_b2;
    rep.err_final.push_back(
        (hit(beam_pose(beam.origin, beam.direction, aim, u, standoff, roll)) - q_b2).norm());
    rep.err_no_compensation.push_back(
        (hit(beam_pose(beam.origin, beam.direction, p_b2, u, standoff, roll)) - q_b2).norm());
    rep.err_nominal_laser.push_back(
        (hit(beam_pose(w.nominal_o, Vec3<double>::UnitZ(), p_b2, u, standoff, roll)) - q_b2).norm());
  }
  return rep;
}

/// RMS of a list.
inline double rms(const std::vector<double>& v) {
  double s = 0.0;
  for (double x : v) s += x * x;
  return v.empty() ? 0.0 : std::sqrt(s / static_cast<double>(v.size()));
}

/// The q-quantile (0..1) of a list.
inline double quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  const auto k = static_cast<std::size_t>(std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

}  // namespace trocar::example

// Synthetic hand-eye scenes with known truth for the calib tests and benchmarks.
#pragma once

#include <cmath>
#include <cstdint>
#include <numbers>
#include <random>
#include <vector>

#include "trocar/core/lie.hpp"

namespace trocar::test {

inline constexpr double kDeg = std::numbers::pi / 180.0;

inline Vec3<double> random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Vec3<double> v(n(rng), n(rng), n(rng));
  return v.normalized();
}

/// A pose rotated by an angle in [lo, hi] about a random axis, translated by up to `t` per axis.
inline Pose3d random_pose(std::mt19937_64& rng, double lo, double hi, double t) {
  std::uniform_real_distribution<double> a(lo, hi), u(-t, t);
  return se3::make_pose<double>(so3::exp<double>(Vec3<double>(a(rng) * random_unit(rng))),
                                Vec3<double>(u(rng), u(rng), u(rng)));
}

/// Right perturbation T exp((σ_t n_t, σ_r n_r)) with Gaussian n.
inline Pose3d perturb(std::mt19937_64& rng, const Pose3d& T, double sigma_r, double sigma_t) {
  std::normal_distribution<double> n(0.0, 1.0);
  const Vec3<double> w(n(rng) * sigma_r, n(rng) * sigma_r, n(rng) * sigma_r);
  const Vec3<double> v(n(rng) * sigma_t, n(rng) * sigma_t, n(rng) * sigma_t);
  Pose3d D = se3::make_pose<double>(so3::exp<double>(w), v);
  return T * D;
}

/// Eye-in-hand scene: X = T_flange_cam, Y = T_base_target; stations whose consecutive rotations
/// are lo..hi apart; camera poses T_cam_target = X⁻¹ T_base_flange⁻¹ Y (noise-free unless asked).
struct HandEyeScene {
  Pose3d X, Y;
  std::vector<Pose3d> T_base_flange, T_cam_target;  // measured (noisy)
  std::vector<Pose3d> T_base_flange_true, T_cam_target_true;

  /// walk: each station rotated lo..hi from the previous one (a random walk); otherwise lo..hi
  /// from one nominal station, with the target about 0.5 m in front of the camera.
  static HandEyeScene make(std::uint64_t seed, int n, double lo, double hi, double sigma_r = 0.0,
                           double sigma_t = 0.0, bool walk = true) {
    std::mt19937_64 rng(seed);
    HandEyeScene s;
    s.X = random_pose(rng, 10 * kDeg, 120 * kDeg, 0.1);
    s.Y = random_pose(rng, 0.0, 150 * kDeg, 1.0);
    Pose3d T = random_pose(rng, 0.0, 180 * kDeg, 0.5);
    if (!walk) {  // nominal station: camera 0.5 m from the target along its z axis
      const Pose3d T_cam_target0 = se3::make_pose<double>(Mat3<double>::Identity(), Vec3<double>(0, 0, 0.5));
      T = s.Y * T_cam_target0.inverse() * s.X.inverse();
    }
    const Pose3d T0 = T;
    for (int i = 0; i < n; ++i) {
      if (i > 0)
        T = walk ? Pose3d(T * random_pose(rng, lo, hi, 0.2)) : Pose3d(T0 * random_pose(rng, lo, hi, 0.05));
      s.T_base_flange_true.push_back(T);
      s.T_cam_target_true.push_back(s.X.inverse() * T.inverse() * s.Y);
    }
    for (int i = 0; i < n; ++i) {
      s.T_base_flange.push_back(perturb(rng, s.T_base_flange_true[i], sigma_r, sigma_t));
      s.T_cam_target.push_back(perturb(rng, s.T_cam_target_true[i], sigma_r, sigma_t));
    }
    return s;
  }
};

inline double rotation_error(const Pose3d& a, const Pose3d& b) {
  return so3::angle_between<double>(a.linear(), b.linear());
}
inline double translation_error(const Pose3d& a, const Pose3d& b) {
  return (a.translation() - b.translation()).norm();
}

}  // namespace trocar::test

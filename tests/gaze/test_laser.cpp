// Laser targeting from the gaze's 3-D point: the chain camera -> base 1 -> base 2 -> T_error
// recovers a world point exactly, and the pointing law on the simulated Cartesian arm brings a
// tilted beam onto random targets within its tolerance, the tip staying put, every command
// through the arm's CommandGate.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <trocar/control/gaze_laser.hpp>
#include <trocar/core/command.hpp>
#include <trocar/core/lie.hpp>
#include <trocar/core/random.hpp>
#include <trocar/sim/cartesian_arm.hpp>

namespace {

using namespace trocar;

Pose3d random_pose(Rng& rng, double t_scale) {
  const Vec3<double> w(rng.normal(), rng.normal(), rng.normal());
  Pose3d T = Pose3d::Identity();
  T.linear() = Eigen::AngleAxisd(rng.uniform(0.0, 3.0), w.normalized()).toRotationMatrix();
  T.translation() = Vec3<double>(rng.normal(), rng.normal(), rng.normal()) * t_scale;
  return T;
}

TEST(GazeLaser, TheChainCarriesTheGazePointIntoTheLaserBase) {
  Rng rng(1);
  for (int i = 0; i < 200; ++i) {
    control::LaserChain<double> chain;
    chain.T_flange1_camera = random_pose(rng, 0.05);
    chain.T_base2_base1 = random_pose(rng, 0.5);
    const Pose3d T_base1_flange1 = random_pose(rng, 0.4);
    const Vec3<double> p_base1(rng.normal(), rng.normal(), rng.normal());
    const Vec3<double> p_camera = (T_base1_flange1 * chain.T_flange1_camera).inverse() * p_base1;
    const Vec3<double> p = *control::laser_target(chain, T_base1_flange1, p_camera);
    EXPECT_LT((p - chain.T_base2_base1 * p_base1).norm(), 1e-12);
    chain.T_error = random_pose(rng, 0.002);
    const Vec3<double> q = *control::laser_target(chain, T_base1_flange1, p_camera);
    EXPECT_LT((q - chain.T_error * (chain.T_base2_base1 * p_base1)).norm(), 1e-12);
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(control::laser_target(control::LaserChain<double>{}, Pose3d::Identity(), Vec3<double>(nan, 0, 0))
                .code(),
            Errc::kNotFinite);
}

TEST(GazeLaser, PointingBringsTheBeamOntoRandomTargetsAboutItsTip) {
  Rng rng(2);
  const auto pointer = *control::LaserPointer<double>::create();
  int converged = 0;
  const int trials = 30;
  for (int trial = 0; trial < trials; ++trial) {
    sim::CartesianArmConfig ac;
    ac.T_base_tool = random_pose(rng, 0.3);
    auto arm = *sim::CartesianArm::create(ac);
    auto gate = *CommandGate<6>::create(arm.limits(), arm.period_s());
    // The beam: from a tip 80 mm along the flange's z, tilted a few degrees off it (a mount's error).
    const Vec3<double> tilt(rng.normal() * 0.05, rng.normal() * 0.05, 1.0);
    const geometry::Line3<double> beam =
        *geometry::Line3<double>::make(Vec3<double>(0.002, -0.001, 0.08), tilt);
    // A target 60-200 mm from the tip, within 40 degrees of the beam.
    const Vec3<double> o = ac.T_base_tool * beam.origin, d = ac.T_base_tool.linear() * beam.direction;
    Vec3<double> n = d.cross(Vec3<double>(rng.normal(), rng.normal(), rng.normal())).normalized();
    const double a = rng.uniform(0.05, 0.7), range = rng.uniform(0.06, 0.2);
    const Vec3<double> target = o + range * (Eigen::AngleAxisd(a, n) * d);
    bool on = false;
    int k = 0;
    for (; k < 400 && !on; ++k) {
      const auto r = pointer.step(arm.T_base_tool(), beam, target);
      ASSERT_TRUE(r);
      on = r->on_target;
      const auto cmd = gate.check(r->twist);
      ASSERT_FALSE(cmd.is_stop());
      ASSERT_TRUE(arm.send(cmd));
    }
    ASSERT_TRUE(on) << "trial " << trial;
    // The tip barely moved (the arm integrates a rotation about it in finite steps).
    EXPECT_LT((arm.T_base_tool() * beam.origin - o).norm(), 0.001) << "trial " << trial;
    // Exponential at 4 /s after the rate limit: |angle| / 0.5 rad/s plus ln(angle range / miss) / 4.
    EXPECT_LE(k * arm.period_s(), a / 0.5 + std::log(range * a / 0.0005) / 4.0 + 0.2) << "trial " << trial;
    converged += on;
  }
  EXPECT_EQ(converged, trials);
}

TEST(GazeLaser, BadInputIsRefused) {
  const auto pointer = *control::LaserPointer<double>::create();
  const geometry::Line3<double> beam{};
  EXPECT_EQ(pointer.step(Pose3d::Identity(), beam, Vec3<double>(0, 0, 0.001)).code(), Errc::kDegenerate);
  geometry::Line3<double> zero;
  zero.direction.setZero();
  EXPECT_EQ(pointer.step(Pose3d::Identity(), zero, Vec3<double>(0, 0, 0.1)).code(), Errc::kInvalidArgument);
  EXPECT_EQ(pointer.step(Pose3d::Identity(), beam, Vec3<double>(std::nan(""), 0, 0.1)).code(),
            Errc::kNotFinite);
  // Straight behind: a finite turn, not on target.
  const auto back = pointer.step(Pose3d::Identity(), beam, Vec3<double>(0, 0, -0.1));
  ASSERT_TRUE(back);
  EXPECT_FALSE(back->on_target);
  EXPECT_TRUE(back->twist.allFinite());
  EXPECT_GT(back->twist.tail<3>().norm(), 0.0);
  control::LaserPointingConfig<double> c;
  c.gain = 0;
  EXPECT_FALSE(control::LaserPointer<double>::create(c));
}

}  // namespace

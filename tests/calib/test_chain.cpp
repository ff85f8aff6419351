#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <trocar/calib/hand_eye.hpp>
#include <trocar/calib/sample_matching.hpp>
#include <trocar/core/random.hpp>
#include <trocar/geometry/registration.hpp>
#include <trocar/geometry/registration_ransac.hpp>
#include <vector>

#include "../../examples/laser_calibration/laser_chain.hpp"
#include "scene.hpp"

namespace {

using trocar::Errc;
using trocar::Mat3;
using trocar::Pose3d;
using trocar::Rng;
using trocar::Vec3;
using trocar::test::kDeg;
namespace calib = trocar::calib;
namespace geo = trocar::geometry;
namespace hw = trocar::hw;
using V3 = Vec3<double>;

/// A smooth motion with known curvature: translation A sin(Ω t + φ_k) per axis, rotation by
/// θ0 sin(Ω_r t) about a fixed axis.
struct Motion {
  double A{0.05}, Om{2 * std::numbers::pi * 0.5}, th0{0.5}, Om_r{2 * std::numbers::pi * 0.3};
  V3 axis{V3(1, 2, -1).normalized()};
  Pose3d T0{trocar::se3::make_pose<double>(trocar::so3::exp<double>(V3(0.3, 0.1, -0.2)), V3(0.4, 0.0, 0.3))};

  [[nodiscard]] Pose3d at(double t) const {
    const V3 p(A * std::sin(Om * t), A * std::sin(Om * t + 1.0), A * std::sin(Om * t + 2.0));
    const Mat3<double> R = trocar::so3::exp<double>(V3(th0 * std::sin(Om_r * t) * axis));
    return trocar::se3::make_pose<double>(Mat3<double>(T0.linear() * R), V3(T0.translation() + p));
  }
  [[nodiscard]] double accel_bound() const { return std::sqrt(3.0) * A * Om * Om; }  // max |p''|
  [[nodiscard]] double angular_accel_bound() const { return th0 * Om_r * Om_r; }     // max |θ''|
};

/// Robot readings at 250 Hz with jittered times and a 200 ms communication gap, tracker samples
/// at 60 Hz on a clock `offset` behind the robot's, every 17th marked not seen.
struct Streams {
  std::vector<hw::CartesianState> robot;
  std::vector<hw::PoseSample> tracker;
  std::vector<double> true_time;  // of each tracker sample, robot clock
  static constexpr double kOffset = 0.0371, kGapFrom = 1.5, kGapTo = 1.7;

  static Streams make(const Motion& m, std::uint64_t seed) {
    Rng rng(seed);
    Streams s;
    for (int i = 0; i * 0.004 < 4.0; ++i) {
      const double t = i * 0.004 + rng.uniform(-0.3e-3, 0.3e-3);
      if (t >= kGapFrom && t < kGapTo) continue;
      hw::CartesianState st;
      st.timestamp_s = t;
      st.T_base_tool = m.at(t);
      s.robot.push_back(st);
    }
    for (int j = 0; j / 60.0 < 4.2; ++j) {
      const double tau = j / 60.0 - 0.1 + rng.uniform(-0.2e-3, 0.2e-3);  // tracker clock
      hw::PoseSample p;
      p.timestamp_s = tau;
      p.valid = j % 17 != 5;
      p.T_tracker_marker = m.at(tau + kOffset);
      s.tracker.push_back(p);
      s.true_time.push_back(tau + kOffset);
    }
    return s;
  }
};

// Independent of the matcher's merge: a reading within `bound` before and one within `bound`
// after t (interpolation), or one within `bound` of t (nearest).
std::size_t expected_refused(const Streams& s, double bound, bool interpolate) {
  std::size_t n = 0;
  for (std::size_t j = 0; j < s.tracker.size(); ++j) {
    if (!s.tracker[j].valid) continue;
    const double t = s.true_time[j];
    const auto near = [&](double lo, double hi) {
      return std::any_of(s.robot.begin(), s.robot.end(), [&](const hw::CartesianState& r) {
        return r.timestamp_s >= lo && r.timestamp_s <= hi;
      });
    };
    const bool ok = interpolate ? near(t - bound, t) && near(t, t + bound) : near(t - bound, t + bound);
    if (!ok) ++n;
  }
  return n;
}

TEST(SampleMatching, SixtyHzTrackerOnTwoFiftyHzRobotRefusesExactlyTheSamplesOutsideTheBound) {
  const Motion m;
  const Streams s = Streams::make(m, 3);
  const std::size_t invalid = static_cast<std::size_t>(
      std::count_if(s.tracker.begin(), s.tracker.end(), [](const hw::PoseSample& p) { return !p.valid; }));
  for (const bool interpolate : {true, false}) {
    calib::SampleMatchOptions o;
    o.method = interpolate ? calib::MatchMethod::kInterpolate : calib::MatchMethod::kNearest;
    o.max_time_difference_s = interpolate ? 0.005 : 0.0025;
    o.pose_to_robot_offset_s = Streams::kOffset;
    const auto r = calib::match_samples<hw::CartesianState>(s.robot, s.tracker, o);
    ASSERT_TRUE(r) << r.error().message;
    const std::size_t expected = expected_refused(s, o.max_time_difference_s, interpolate);
    EXPECT_GT(expected, 12u);  // the gap holds 12 tracker samples, plus the ends
    EXPECT_EQ(r->refused(), expected);
    EXPECT_EQ(r->invalid, invalid);
    EXPECT_EQ(r->accepted() + r->refused() + r->invalid, s.tracker.size());
    for (double dt : r->time_difference_s) EXPECT_LE(dt, o.max_time_difference_s);
    for (double t : r->timestamp_s)
      EXPECT_FALSE(t > Streams::kGapFrom + 0.005 && t < Streams::kGapTo - 0.005);
  }
}

TEST(SampleMatching, InterpolationErrorIsBoundedByTheMotionsCurvature) {
  const Motion m;
  const Streams s = Streams::make(m, 4);
  calib::SampleMatchOptions o;
  o.pose_to_robot_offset_s = Streams::kOffset;
  const auto r = calib::match_samples<hw::CartesianState>(s.robot, s.tracker, o);
  ASSERT_TRUE(r);
  o.method = calib::MatchMethod::kNearest;
  o.max_time_difference_s = 0.0025;
  const auto nn = calib::match_samples<hw::CartesianState>(s.robot, s.tracker, o);
  ASSERT_TRUE(nn);
  ASSERT_GT(r->accepted(), 180u);
  double worst_ratio = 0.0, nn_mean = 0.0, in_mean = 0.0;
  for (std::size_t i = 0; i < r->accepted(); ++i) {
    const double t = r->timestamp_s[i];
    const auto it = std::lower_bound(s.robot.begin(), s.robot.end(), t,
                                     [](const hw::CartesianState& a, double x) { return a.timestamp_s < x; });
    ASSERT_TRUE(it != s.robot.begin() && it != s.robot.end());
    const double t0 = std::prev(it)->timestamp_s, t1 = it->timestamp_s;
    // linear interpolation of f: |error| <= (t - t0)(t1 - t) max|f''| / 2
    const double w = 0.5 * (t - t0) * (t1 - t);
    const Pose3d truth = m.at(t);
    const double e_t = (r->T_base_flange[i].translation() - truth.translation()).norm();
    const double e_r = trocar::so3::angle_between<double>(r->T_base_flange[i].linear(), truth.linear());
    EXPECT_LE(e_t, w * m.accel_bound() + 1e-12);
    EXPECT_LE(e_r, w * m.angular_accel_bound() + 1e-12);
    worst_ratio = std::max(worst_ratio, e_t / (w * m.accel_bound() + 1e-300));
    in_mean += e_t / static_cast<double>(r->accepted());
  }
  for (std::size_t i = 0; i < nn->accepted(); ++i)
    nn_mean += (nn->T_base_flange[i].translation() - m.at(nn->timestamp_s[i]).translation()).norm() /
               static_cast<double>(nn->accepted());
  EXPECT_GT(worst_ratio, 0.05);        // the bound is not vacuous
  EXPECT_LT(in_mean * 50.0, nn_mean);  // nearest neighbour errs by velocity x time, far more

  // without the clock offset the pairs are 37 ms apart: errors of centimetres, not micrometres
  o.method = calib::MatchMethod::kInterpolate;
  o.max_time_difference_s = 0.005;
  o.pose_to_robot_offset_s = 0.0;
  const auto off = calib::match_samples<hw::CartesianState>(s.robot, s.tracker, o);
  ASSERT_TRUE(off);
  double off_max = 0.0;
  for (std::size_t i = 0; i < off->accepted(); ++i)
    off_max =
        std::max(off_max, (off->T_base_flange[i].translation() - off->T_cam_target[i].translation()).norm());
  EXPECT_GT(off_max, 0.005);
}

TEST(SampleMatching, InterpolatePoseIsExactForConstantVelocity) {
  const V3 w(0.3, -0.5, 0.9), v(0.02, 0.01, -0.03);
  const Pose3d A = trocar::se3::make_pose<double>(trocar::so3::exp<double>(V3(0.1, 0.2, 0.3)), V3(0.1, 0, 0));
  const auto at = [&](double t) {
    return trocar::se3::make_pose<double>(Mat3<double>(A.linear() * trocar::so3::exp<double>(V3(t * w))),
                                          V3(A.translation() + t * v));
  };
  for (double s : {0.0, 0.25, 0.5, 0.9, 1.0}) {
    const Pose3d T = calib::interpolate_pose<double>(at(0.0), at(1.0), s);
    EXPECT_LT(trocar::so3::angle_between<double>(T.linear(), at(s).linear()), 1e-12);
    EXPECT_LT((T.translation() - at(s).translation()).norm(), 1e-12);
  }
}

TEST(SampleMatching, RefusesEmptyUnsortedAndNonFiniteInput) {
  const Motion m;
  const Streams s = Streams::make(m, 5);
  const std::vector<hw::CartesianState> none;
  const std::vector<hw::PoseSample> no_poses;
  EXPECT_EQ(calib::match_samples<hw::CartesianState>(none, s.tracker).error().code, Errc::kEmptyInput);
  EXPECT_EQ(calib::match_samples<hw::CartesianState>(s.robot, no_poses).error().code, Errc::kEmptyInput);
  auto robot = s.robot;
  std::swap(robot[10], robot[11]);
  EXPECT_EQ(calib::match_samples<hw::CartesianState>(robot, s.tracker).error().code, Errc::kInvalidArgument);
  auto tracker = s.tracker;
  tracker[3].timestamp_s = tracker[2].timestamp_s;
  EXPECT_EQ(calib::match_samples<hw::CartesianState>(s.robot, tracker).error().code, Errc::kInvalidArgument);
  tracker = s.tracker;
  tracker[7].timestamp_s = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(calib::match_samples<hw::CartesianState>(s.robot, tracker).error().code, Errc::kNotFinite);
  robot = s.robot;
  robot[4].timestamp_s = std::numeric_limits<double>::infinity();
  EXPECT_EQ(calib::match_samples<hw::CartesianState>(robot, s.tracker).error().code, Errc::kNotFinite);
  robot = s.robot;
  robot[4].T_base_tool.translation().x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(calib::match_samples<hw::CartesianState>(robot, s.tracker).error().code, Errc::kNotFinite);
  calib::SampleMatchOptions bad;
  bad.max_time_difference_s = 0.0;
  EXPECT_EQ(calib::match_samples<hw::CartesianState>(s.robot, s.tracker, bad).error().code,
            Errc::kInvalidArgument);
}

TEST(SampleMatching, MatchedSamplesFeedHandEyeAtTheNoiseLevel) {
  // an RCM robot's readback works the same way; here a camera on the flange sees a fixed target
  const trocar::test::HandEyeScene sc = trocar::test::HandEyeScene::make(7, 2, 5 * kDeg, 20 * kDeg);
  const Pose3d X = sc.X, Y = sc.Y;
  Motion m;
  m.T0 = sc.T_base_flange_true[0];
  m.th0 = 0.6;
  // the rotation axis turns with time so that the motions span SO(3)
  const auto truth = [&m](double t) {
    Motion mt = m;
    mt.axis = V3(std::sin(0.7 * t), std::cos(0.5 * t), 0.5).normalized();
    return mt.at(t);
  };
  Rng rng(8);
  std::vector<hw::RcmState> robot;
  for (int i = 0; i < 2500; ++i) {
    hw::RcmState st;
    st.timestamp_s = i * 0.004 + rng.uniform(-0.3e-3, 0.3e-3);
    st.T_world_tool = truth(st.timestamp_s);
    robot.push_back(st);
  }
  // a camera on a clock 20 ms behind the robot's, 0.1° / 0.1 mm noise on its target poses
  const double offset = 0.02;
  std::mt19937_64 g(9);
  std::vector<hw::PoseSample> cam;
  for (int j = 0; j < 500; ++j) {
    const double t = 0.05 + j / 60.0;
    const Pose3d T_cam_target = X.inverse() * truth(t).inverse() * Y;
    cam.push_back(
        hw::PoseSample{t - offset, trocar::test::perturb(g, T_cam_target, 0.1 * kDeg, 0.1e-3), true, 0.0});
  }
  calib::SampleMatchOptions o;
  o.pose_to_robot_offset_s = offset;
  const auto r = calib::match_samples<hw::RcmState>(robot, cam, o);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->accepted(), cam.size());
  calib::HandEyeOptions ho;
  ho.method = calib::HandEyeMethod::kDaniilidis;
  const auto he = calib::calibrate_hand_eye(r->eye_in_hand(), ho);
  ASSERT_TRUE(he) << he.error().message;
  const double e_r = trocar::test::rotation_error(he->T_flange_cam, X);
  const double e_t = trocar::test::translation_error(he->T_flange_cam, X);
  std::printf("hand-eye from matched samples: %.4f deg, %.4f mm\n", e_r / kDeg, e_t * 1e3);
  // 500 stations at 0.1° / 0.1 mm (closed form, rotations within ±34°): measured 0.028° / 0.30 mm;
  // the bounds leave under 3x for other platforms' rounding, and fail at the 20 ms offset below
  EXPECT_LT(e_r, 0.08 * kDeg);
  EXPECT_LT(e_t, 0.8e-3);
  // the same samples paired without the clock offset: each robot pose is 20 ms early
  o.pose_to_robot_offset_s = 0.0;
  const auto late = calib::match_samples<hw::RcmState>(robot, cam, o);
  ASSERT_TRUE(late);
  const auto he_late = calib::calibrate_hand_eye(late->eye_in_hand(), ho);
  ASSERT_TRUE(he_late);
  EXPECT_GT(trocar::test::translation_error(he_late->T_flange_cam, X), 0.8e-3);
}

// ---- RANSAC registration ---------------------------------------------------------------------

struct RansacScene {
  std::vector<V3> a, b;
  std::vector<bool> inlier;
  Pose3d T;
  double scale{1.0};
};

RansacScene make_ransac_scene(std::uint64_t seed, int n, double outlier_fraction, double sigma,
                              bool with_scale) {
  std::mt19937_64 g(seed);
  Rng rng(seed + 1);
  RansacScene s;
  s.T = trocar::test::random_pose(g, 0.0, 170 * kDeg, 0.5);
  s.scale = with_scale ? 1.7 : 1.0;
  const int n_out = static_cast<int>(std::lround(outlier_fraction * n));
  for (int i = 0; i < n; ++i) {
    const V3 p(rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05));
    s.b.push_back(p);
    const bool in = i >= n_out;
    s.inlier.push_back(in);
    if (in)
      s.a.push_back(V3(s.scale * (s.T.linear() * p) + s.T.translation() +
                       V3(rng.normal(0, sigma), rng.normal(0, sigma), rng.normal(0, sigma))));
    else
      s.a.push_back(
          V3(s.T.translation() + V3(rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(-0.1, 0.1))));
  }
  return s;
}

TEST(RegistrationRansac, ThirtyAndSixtyPercentOutliersLeaveTheNoiseLevelError) {
  const double sigma = 0.5e-3;
  const int n = 100;
  for (const double frac : {0.3, 0.6})
    for (const bool with_scale : {false, true})
      for (std::uint64_t seed = 1; seed <= 5; ++seed) {
        const RansacScene s = make_ransac_scene(seed * 31 + (with_scale ? 7 : 0), n, frac, sigma, with_scale);
        trocar::RansacOptions o;
        o.threshold = 3.0 * std::sqrt(3.0) * sigma;  // P(chi2_3 > 27) ~ 6e-6: no inlier lost
        o.max_iterations = 2000;
        Rng rng(seed);
        const auto r = geo::register_points_ransac<double>(s.a, s.b, o, rng, with_scale);
        ASSERT_TRUE(r) << r.error().message;
        const std::size_t n_in = static_cast<std::size_t>(std::count(s.inlier.begin(), s.inlier.end(), true));
        EXPECT_EQ(r->inliers.size(), n_in);
        for (std::size_t i : r->inliers) EXPECT_TRUE(s.inlier[i]);
        // least squares over the inliers: rotation σ ~ σ / (spread √n), translation σ ~ σ / √n
        const double spread = 0.05;
        EXPECT_LT(trocar::test::rotation_error(r->registration.T_a_b, s.T),
                  5.0 * sigma / (spread * std::sqrt(double(n_in))));
        EXPECT_LT((r->registration.T_a_b.translation() - s.T.translation()).norm(),
                  5.0 * sigma * std::sqrt(3.0 / double(n_in)) +
                      5.0 * sigma / spread * 0.1 / std::sqrt(double(n_in)));
        EXPECT_NEAR(r->registration.rms, std::sqrt(3.0) * sigma, 0.3 * std::sqrt(3.0) * sigma);
        if (with_scale) {
          EXPECT_NEAR(r->registration.scale, s.scale, 5.0 * sigma / (spread * std::sqrt(double(n_in))));
        }
        // the plain least-squares fit is spoiled by the same outliers
        const auto plain = geo::register_points<double>(s.a, s.b, with_scale);
        ASSERT_TRUE(plain);
        EXPECT_GT(plain->rms, 10.0 * r->registration.rms);
      }
}

TEST(RegistrationRansac, RefusesBadInput) {
  std::vector<V3> a(10, V3::Zero()), b(9, V3::Zero());
  trocar::RansacOptions o;
  Rng rng(1);
  EXPECT_EQ(geo::register_points_ransac<double>(a, b, o, rng).error().code, Errc::kInvalidArgument);
  b.resize(10);
  a[3].x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(geo::register_points_ransac<double>(a, b, o, rng).error().code, Errc::kNotFinite);
  std::vector<V3> line_a, line_b;
  for (int i = 0; i < 10; ++i) {
    line_a.emplace_back(0.01 * i, 0, 0);
    line_b.emplace_back(0.01 * i, 0, 0);
  }
  EXPECT_FALSE(geo::register_points_ransac<double>(line_a, line_b, o, rng));  // collinear: no sample
}

// ---- the whole chain (a smaller version of examples/laser_calibration) ---------------------------

TEST(LaserChain, TargetingErrorOfTheWholeChainIsAtTheStereoNoiseLevel) {
  trocar::example::ChainConfig c;
  c.seed = 11;
  c.hand_eye_seconds = 8.0;
  c.base_samples = 600;
  c.pivot_poses = 40;
  c.laser_poses = 12;
  c.targets = 40;
  const auto r = trocar::example::run_chain(c);
  ASSERT_TRUE(r) << r.error().message;
  EXPECT_EQ(r->refused, 0u);
  EXPECT_GT(r->matched, 200u);
  const double final_rms = trocar::example::rms(r->err_final);
  // bound from the noise: a target's stereo error across the beam has σ ≈ z σ_px / f per axis
  // (depth error mostly runs along the beam), the laser alignment and robot readback add σ_align
  // and σ_t. T_error, fitted from 44 points and 4x5 lines, adds its own error: over 40 seeds the
  // RMS was 1.2σ to 4.0σ (mean 2.3σ), so 5σ fails only when a stage is off.
  const double sigma = std::hypot(r->predicted_sigma, c.align_sigma_m, c.robot_sigma_t);
  EXPECT_LT(final_rms, 2e-3);  // the paper's goal
  EXPECT_LT(final_rms, 5.0 * sigma);
  // each stage matters: without T_error, or with the laser along flange z, the error is larger
  EXPECT_GT(trocar::example::rms(r->err_nominal_laser), 2.0 * final_rms);
}

}  // namespace

#include <gtest/gtest.h>

#include <algorithm>
#include <trocar/calib/base_to_base.hpp>
#include <trocar/calib/grid_compensation.hpp>
#include <trocar/calib/insertion_point.hpp>
#include <trocar/calib/pivot.hpp>
#include <trocar/geometry/lines3d.hpp>
#include <trocar/geometry/registration.hpp>
#include <vector>

#include "alloc_counter.hpp"
#include "scene.hpp"

namespace {

using trocar::Errc;
using trocar::Mat3;
using trocar::Pose3d;
using trocar::Vec2;
using trocar::Vec3;
using trocar::test::kDeg;
using trocar::test::perturb;
using trocar::test::random_pose;
using trocar::test::random_unit;
namespace calib = trocar::calib;
namespace geo = trocar::geometry;
using V3 = Vec3<double>;

/// Poses of a flange whose tip (in the flange) stays on the pivot (in the base), tilted up to 40°.
std::vector<Pose3d> pivot_poses(std::mt19937_64& rng, const V3& tip, const V3& pivot, int n, double sigma_t) {
  std::vector<Pose3d> out;
  std::normal_distribution<double> g(0.0, sigma_t);
  for (int i = 0; i < n; ++i) {
    const double angle = std::uniform_real_distribution<double>(5 * kDeg, 40 * kDeg)(rng);
    const Mat3<double> R = trocar::so3::exp<double>(V3(angle * random_unit(rng)));
    Pose3d T = trocar::se3::make_pose<double>(R, V3(pivot - R * tip));
    T.translation() += V3(g(rng), g(rng), g(rng));
    out.push_back(T);
  }
  return out;
}

TEST(Pivot, ReachesTheNoiseFloorAndRejectsTenPercentGrossOutliers) {
  const V3 tip(0.01, -0.02, 0.15), pivot(0.4, 0.1, -0.2);
  const double sigma = 0.25e-3;
  std::vector<double> err_clean, err_dirty;
  for (int k = 0; k < 10; ++k) {
    std::mt19937_64 rng(10 + k);
    std::vector<Pose3d> poses = pivot_poses(rng, tip, pivot, 100, sigma);
    const auto c = calib::calibrate_pivot<double>(poses);
    ASSERT_TRUE(c) << c.error().message;
    err_clean.push_back((c->p_flange_tip - tip).norm());
    EXPECT_NEAR(c->rmse, std::sqrt(3.0) * sigma, 0.3 * std::sqrt(3.0) * sigma);  // RMSE of 3-D noise
    EXPECT_LE(c->outliers.size(), 2u);
    for (int i = 0; i < 100; i += 10) poses[i].translation() += 0.01 * random_unit(rng);  // 10 mm off
    const auto d = calib::calibrate_pivot<double>(poses);
    ASSERT_TRUE(d);
    err_dirty.push_back((d->p_flange_tip - tip).norm());
    for (int i = 0; i < 100; i += 10)
      EXPECT_NE(std::find(d->outliers.begin(), d->outliers.end(), i), d->outliers.end());
  }
  std::sort(err_clean.begin(), err_clean.end());
  std::sort(err_dirty.begin(), err_dirty.end());
  EXPECT_LE(err_clean[5], sigma);  // issue 16 goal: at the noise floor, 0.25 mm with 100 poses
  EXPECT_LE(err_dirty[5], sigma);
  // Degenerate: every pose the same rotation.
  std::vector<Pose3d> same(5, Pose3d::Identity());
  EXPECT_EQ(calib::calibrate_pivot<double>(same).code(), Errc::kDegenerate);
  EXPECT_EQ(calib::calibrate_pivot<double>(std::span(same).first(2)).code(), Errc::kInsufficientData);
}

TEST(Laser, DirectionOfEq4AndAxisWithTipOrigin) {
  std::mt19937_64 rng(4);
  const V3 p_base_pivot(0.5, 0.0, 0.1);
  const Pose3d T_flange_laser =
      trocar::se3::make_pose<double>(trocar::so3::exp<double>(V3(0.02, -0.03, 0.5)), V3(0.0, 0.01, 0.12));
  const V3 d_laser = V3(0.03, -0.02, 1.0).normalized();  // not quite the laser's z axis
  std::vector<Pose3d> poses;
  for (int i = 0; i < 30; ++i) {
    // choose a beam length and a rotation, then place the flange so that the beam hits the pivot
    const double len = std::uniform_real_distribution<double>(0.05, 0.3)(rng);
    const Mat3<double> R = trocar::so3::exp<double>(V3(0.6 * random_unit(rng)));
    const V3 p_flange_on_beam = T_flange_laser * V3(len * d_laser);
    poses.push_back(trocar::se3::make_pose<double>(R, V3(p_base_pivot - R * p_flange_on_beam)));
  }
  const auto d = calib::laser_direction<double>(poses, T_flange_laser, p_base_pivot);
  ASSERT_TRUE(d);
  EXPECT_LT((d->direction - d_laser).norm(), 1e-12);
  EXPECT_LT(d->rms_angle, 1e-12);
  const V3 nominal_tip = T_flange_laser.translation() + V3(0.002, -0.001, 0.0);
  const auto a = calib::laser_axis<double>(poses, p_base_pivot, nominal_tip);
  ASSERT_TRUE(a) << a.error().message;
  EXPECT_LT((a->beam_flange.direction - T_flange_laser.linear() * d_laser).norm(), 1e-9);
  EXPECT_LT(a->beam_flange.distance(T_flange_laser.translation()), 1e-9);
  EXPECT_LT(a->rms_distance, 1e-9);
  // With 0.1 mm noise on the robot, the direction's spread reports it.
  std::vector<Pose3d> noisy;
  for (const Pose3d& T : poses) noisy.push_back(perturb(rng, T, 0.0, 0.1e-3));
  const auto dn = calib::laser_direction<double>(noisy, T_flange_laser, p_base_pivot);
  ASSERT_TRUE(dn);
  EXPECT_GT(dn->rms_angle, 1e-5);
  EXPECT_LT(std::acos(std::min(1.0, dn->direction.dot(d_laser))), 3.0 * dn->rms_angle);
  EXPECT_EQ(calib::laser_direction<double>({}, T_flange_laser, p_base_pivot).code(), Errc::kEmptyInput);
}

TEST(Lines3d, ClosestPointIsExactAndParallelLinesAreRefused) {
  std::mt19937_64 rng(6);
  const V3 p(0.1, 0.2, 0.3);
  std::vector<geo::Line3<double>> lines;
  for (int i = 0; i < 6; ++i) {
    const V3 d = random_unit(rng);
    lines.push_back(*geo::Line3<double>::make(V3(p + 0.3 * d), d));
  }
  const auto r = geo::closest_point_to_lines<double>(lines);
  ASSERT_TRUE(r);
  EXPECT_LT((r->point - p).norm(), 1e-12);
  EXPECT_GT(r->condition, 0.05);
  std::vector<geo::Line3<double>> par = {*geo::Line3<double>::make(V3(0, 0, 0), V3(0, 0, 1)),
                                         *geo::Line3<double>::make(V3(1, 0, 0), V3(0, 0, 1))};
  EXPECT_EQ(geo::closest_point_to_lines<double>(par).code(), Errc::kDegenerate);
  EXPECT_EQ(geo::Line3<double>::make(V3(0, 0, 0), V3(0, 0, 0)).code(), Errc::kDegenerate);
}

TEST(Registration, KabschUmeyamaAndRotationMean) {
  std::mt19937_64 rng(8);
  const Pose3d T = random_pose(rng, 10 * kDeg, 170 * kDeg, 0.5);
  std::vector<V3> b, a, as;
  for (int i = 0; i < 10; ++i) {
    b.push_back(V3(0.2 * random_unit(rng)));
    a.push_back(T * b.back());
    as.push_back(2.5 * (T.linear() * b.back()) + T.translation());
  }
  const auto r = geo::register_points<double>(a, b);
  ASSERT_TRUE(r);
  EXPECT_LT((r->T_a_b.matrix() - T.matrix()).norm(), 1e-12);
  EXPECT_LT(r->rms, 1e-12);
  const auto s = geo::register_points<double>(as, b, true);
  ASSERT_TRUE(s);
  EXPECT_NEAR(s->scale, 2.5, 1e-12);
  EXPECT_LT((s->T_a_b.linear() - T.linear()).norm(), 1e-12);
  std::vector<V3> line = {V3(0, 0, 0), V3(1, 0, 0), V3(2, 0, 0)};
  EXPECT_EQ(geo::register_points<double>(line, line).code(), Errc::kDegenerate);
  // Rotation mean of noisy samples about a known rotation: within a few σ/√n.
  std::vector<Mat3<double>> Rs;
  const double sig = 2 * kDeg;
  std::normal_distribution<double> g(0.0, sig);
  for (int i = 0; i < 400; ++i)
    Rs.push_back(T.linear() * trocar::so3::exp<double>(V3(g(rng), g(rng), g(rng))));
  const auto m = geo::mean_rotation<double>(Rs);
  ASSERT_TRUE(m);
  EXPECT_LT(trocar::so3::angle_between<double>(m->R, T.linear()), 4 * sig / std::sqrt(400.0));
  EXPECT_NEAR(m->rms_angle, std::sqrt(3.0) * sig, 0.15 * std::sqrt(3.0) * sig);
}

TEST(BaseToBase, RecoversBothTransformsAndItsRms) {
  std::mt19937_64 rng(12);
  const Pose3d T_b1_b2 = random_pose(rng, 30 * kDeg, 120 * kDeg, 1.0);
  const Pose3d T_f1_f2 = random_pose(rng, 10 * kDeg, 90 * kDeg, 0.1);
  std::vector<Pose3d> K1, K2, K1n, K2n;
  for (int i = 0; i < 500; ++i) {
    K1.push_back(random_pose(rng, 0, 60 * kDeg, 0.5));
    K2.push_back(T_b1_b2.inverse() * K1.back() * T_f1_f2);  // T_base2_flange2
    K1n.push_back(perturb(rng, K1.back(), 0.05 * kDeg, 0.1e-3));
    K2n.push_back(perturb(rng, K2.back(), 0.05 * kDeg, 0.1e-3));
  }
  const auto exact = calib::calibrate_base_to_base<double>(K1, K2);
  ASSERT_TRUE(exact) << exact.error().message;
  EXPECT_LT((exact->T_base1_base2.matrix() - T_b1_b2.matrix()).norm(), 1e-9);
  EXPECT_LT((exact->T_flange1_flange2.matrix() - T_f1_f2.matrix()).norm(), 1e-9);
  const auto noisy = calib::calibrate_base_to_base<double>(K1n, K2n);
  ASSERT_TRUE(noisy);
  EXPECT_LT(trocar::test::translation_error(noisy->T_base1_base2, T_b1_b2), 0.5e-3);
  EXPECT_LT(trocar::test::rotation_error(noisy->T_base1_base2, T_b1_b2), 0.05 * kDeg);
  EXPECT_GT(noisy->translation_rms, 0.05e-3);
  EXPECT_LT(noisy->translation_rms, 5e-3);
  EXPECT_GE(noisy->inliers, 480u);
}

TEST(Grid, Eq5RebuildsTheGridAndCompensationRecoversTError) {
  std::mt19937_64 rng(14);
  const Pose3d T_base_grid = random_pose(rng, 10 * kDeg, 60 * kDeg, 0.3);
  const double w = 0.08, h = 0.05;
  auto grid_point = [&](const Vec2<double>& uv) { return V3(T_base_grid * V3(uv.x() * w, uv.y() * h, 0.0)); };
  const std::array<Vec2<double>, 4> corner_uv = {Vec2<double>(0, 0), Vec2<double>(0, 1), Vec2<double>(1, 1),
                                                 Vec2<double>(1, 0)};
  // Laser lines through each corner from 5 directions, with 0.2 mm of aiming noise.
  std::array<std::vector<geo::Line3<double>>, 4> lines;
  std::normal_distribution<double> g(0.0, 0.2e-3);
  for (int k = 0; k < 4; ++k)
    for (int i = 0; i < 5; ++i) {
      const V3 d = (V3(0, 0, 1) + 0.4 * random_unit(rng)).normalized();
      const V3 c = grid_point(corner_uv[k]) + V3(g(rng), g(rng), g(rng));
      lines[k].push_back(*geo::Line3<double>::make(V3(c - 0.2 * d), d));
    }
  std::vector<Vec2<double>> uv;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 4; ++j) uv.emplace_back(i / 4.0, j / 3.0);
  // Stereo points: the grid seen through a small calibration error.
  const Pose3d T_err = trocar::se3::make_pose<double>(trocar::so3::exp<double>(V3(0.01, -0.02, 0.015)),
                                                      V3(0.002, -0.003, 0.001));
  std::vector<V3> p_stereo;
  for (const auto& q : uv) p_stereo.push_back(T_err.inverse() * grid_point(q));
  const std::array<std::span<const geo::Line3<double>>, 4> spans = {lines[0], lines[1], lines[2], lines[3]};
  const auto c = calib::compensate_laser_targeting<double>(spans, uv, p_stereo);
  ASSERT_TRUE(c) << c.error().message;
  double worst = 0.0;
  for (std::size_t i = 0; i < uv.size(); ++i)
    worst = std::max(worst, (c->T_error * p_stereo[i] - grid_point(uv[i])).norm());
  EXPECT_LT(worst, 1e-3);  // below the paper's 2 mm with 0.2 mm aiming noise
  const auto exact = calib::grid_from_corners<double>({grid_point(corner_uv[0]), grid_point(corner_uv[1]),
                                                       grid_point(corner_uv[2]), grid_point(corner_uv[3])});
  ASSERT_TRUE(exact);
  EXPECT_LT((exact->at(Vec2<double>(0.25, 0.5)) - grid_point(Vec2<double>(0.25, 0.5))).norm(), 1e-12);
  EXPECT_EQ(calib::grid_from_corners<double>({V3(0, 0, 0), V3(1, 0, 0), V3(2, 0, 0), V3(3, 0, 0)}).code(),
            Errc::kDegenerate);
}

TEST(InsertionPoint, Eq1FollowsTheCameraWithoutAllocating) {
  std::mt19937_64 rng(16);
  const Pose3d X = random_pose(rng, 10 * kDeg, 90 * kDeg, 0.1);
  const Pose3d T_ref = random_pose(rng, 0, 90 * kDeg, 0.5), T_now = random_pose(rng, 0, 90 * kDeg, 0.5);
  const V3 p_base(0.3, -0.1, 0.2);
  const V3 p_ref = (T_ref * X).inverse() * p_base;
  trocar::test::AllocationCounter counter;
  const auto p_now = calib::update_insertion_point<double>(X, T_ref, T_now, p_ref);
  EXPECT_EQ(counter.count(), 0u);
  ASSERT_TRUE(p_now);
  EXPECT_LT((*p_now - (T_now * X).inverse() * p_base).norm(), 1e-12);
  EXPECT_EQ(calib::update_insertion_point<double>(X, T_ref, T_now, V3(std::nan(""), 0, 0)).code(),
            Errc::kNotFinite);
}

}  // namespace

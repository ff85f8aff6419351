// Per-cycle cost of the trifocal steering law (Tamadazte 2014 eq. (22)) with the anchored transfer of the
// right target, beside the plain way of the same job: a classic stereo IBVS, q_dot = -lambda J^+ e
// with the 4 x 2 image Jacobian of both cameras re-estimated and pseudo-inverted every cycle
// (Eigen's CompleteOrthogonalDecomposition, and cv::invert with DECOMP_SVD). Also the fundamental
// matrix estimators against cv::findFundamentalMat.
#include <benchmark/benchmark.h>

#include <Eigen/QR>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <trocar/control/trifocal_steering.hpp>
#include <trocar/core/lie.hpp>
#include <trocar/core/random.hpp>
#include <trocar/geometry/fundamental.hpp>
#include <trocar/sim/mirror.hpp>
#include <vector>

namespace {

using namespace trocar;

struct Scene {
  sim::MirrorRig rig;
  Mat3<double> F_0L, F_0R, F_LR;
  Mat2<double> D;
  Vec2<double> pL, pR, tL;
  Eigen::Matrix<double, 4, 2> J;  // d(p_L, p_R)/dq of the plain IBVS
};

Scene make_scene() {
  auto rig = sim::make_default_mirror_rig(sim::OrganShape::Hills);
  const auto& L = rig->camera(0);
  const auto& R = rig->camera(1);
  Scene s{*rig,
          *geometry::laser_fundamental<double>(L.A(), L.T_world_cam()),
          *geometry::laser_fundamental<double>(R.A(), R.T_world_cam()),
          *geometry::fundamental_from_pose<double>(L.A(), R.A(),
                                                   Pose3d(L.T_world_cam().inverse() * R.T_world_cam())),
          Mat2<double>::Zero(),
          Vec2<double>::Zero(),
          Vec2<double>::Zero(),
          Vec2<double>::Zero(),
          Eigen::Matrix<double, 4, 2>::Zero()};
  const double h = 1e-5;
  const sim::MirrorObservation o = s.rig.truth();
  s.pL = o.view[0].uv;
  s.pR = o.view[1].uv;
  s.tL = s.rig.truth_at(Vec2<double>(0.01, -0.005)).view[0].uv;
  const sim::MirrorObservation a = s.rig.truth_at(Vec2<double>(h, 0)), b = s.rig.truth_at(Vec2<double>(0, h));
  s.D = *control::identify_mirror_d<double>(s.F_0L, s.F_0R, {s.pL, s.pR}, {a.view[0].uv, a.view[1].uv}, h,
                                            {b.view[0].uv, b.view[1].uv}, h);
  s.J.col(0) << (a.view[0].uv - s.pL) / h, (a.view[1].uv - s.pR) / h;
  s.J.col(1) << (b.view[0].uv - s.pL) / h, (b.view[1].uv - s.pR) / h;
  return s;
}

void BM_TrifocalLaw(benchmark::State& state) {
  const Scene s = make_scene();
  const auto law = *control::TrifocalSteeringLaw<double>::create({s.F_0L, s.F_0R, s.D});
  Vec2<double> pL = s.pL, pR = s.pR;
  for (auto _ : state) {
    benchmark::DoNotOptimize(pL);
    benchmark::DoNotOptimize(pR);
    auto pR_star = geometry::transfer_point_anchored<double>(s.F_LR, s.tL, pL, pR);
    auto c = law.compute(pL, pR, s.tL, *pR_star);
    benchmark::DoNotOptimize(c);
  }
}
BENCHMARK(BM_TrifocalLaw);

void BM_TrifocalLawOnly(benchmark::State& state) {
  const Scene s = make_scene();
  const auto law = *control::TrifocalSteeringLaw<double>::create({s.F_0L, s.F_0R, s.D});
  Vec2<double> pL = s.pL, pR = s.pR;
  const Vec2<double> tR = s.pR + (s.tL - s.pL);
  for (auto _ : state) {
    benchmark::DoNotOptimize(pL);
    auto c = law.compute(pL, pR, s.tL, tR);
    benchmark::DoNotOptimize(c);
  }
}
BENCHMARK(BM_TrifocalLawOnly);

// The plain way: stereo IBVS with the stacked 4 x 2 Jacobian, pseudo-inverse every cycle.
void BM_StereoIbvsPseudoInverseEigen(benchmark::State& state) {
  const Scene s = make_scene();
  Eigen::Matrix<double, 4, 2> J = s.J;
  Eigen::Matrix<double, 4, 1> e;
  e << s.pL - s.tL, s.pR - (s.pR + s.tL - s.pL);
  for (auto _ : state) {
    benchmark::DoNotOptimize(J);
    const Eigen::CompleteOrthogonalDecomposition<Eigen::Matrix<double, 4, 2>> cod(J);
    const Vec2<double> qdot = -5.0 * cod.solve(e);
    benchmark::DoNotOptimize(qdot);
  }
}
BENCHMARK(BM_StereoIbvsPseudoInverseEigen);

void BM_StereoIbvsPseudoInverseOpenCv(benchmark::State& state) {
  const Scene s = make_scene();
  cv::Mat J(4, 2, CV_64F), e(4, 1, CV_64F), Jp;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 2; ++c) J.at<double>(r, c) = s.J(r, c);
  const Vec2<double> d = s.pL - s.tL;
  e.at<double>(0) = d.x();
  e.at<double>(1) = d.y();
  e.at<double>(2) = -d.x();
  e.at<double>(3) = -d.y();
  for (auto _ : state) {
    cv::invert(J, Jp, cv::DECOMP_SVD);
    cv::Mat qdot = -5.0 * Jp * e;
    benchmark::DoNotOptimize(qdot.data);
  }
}
BENCHMARK(BM_StereoIbvsPseudoInverseOpenCv);

// Fundamental matrix from 100 noisy correspondences with 30 % outliers.
struct Matches {
  std::vector<geometry::Correspondence<double>> data;
  std::vector<cv::Point2d> pj, pi;
};

Matches make_matches(bool outliers) {
  Rng rng(5);
  Mat3<double> A;
  A << 800, 0, 319.5, 0, 800, 239.5, 0, 0, 1;
  const Pose3d T_i_j = se3::make_pose<double>(so3::exp<double>(Vec3<double>(0.05, -0.1, 0.02)),
                                              Vec3<double>(0.03, 0.004, -0.002));
  const Pose3d T_j_i = T_i_j.inverse();
  Matches m;
  while (m.data.size() < 100) {
    const Vec3<double> X(rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.02), rng.uniform(0.04, 0.08));
    geometry::Correspondence<double> c{(A * X).hnormalized(), (A * (T_j_i * X)).hnormalized()};
    c.p_i += 0.3 * Vec2<double>(rng.normal(), rng.normal());
    c.p_j += 0.3 * Vec2<double>(rng.normal(), rng.normal());
    if (outliers && rng.uniform() < 0.3) c.p_j = Vec2<double>(rng.uniform(0, 639), rng.uniform(0, 479));
    m.data.push_back(c);
    m.pj.emplace_back(c.p_j.x(), c.p_j.y());
    m.pi.emplace_back(c.p_i.x(), c.p_i.y());
  }
  return m;
}

void BM_Fundamental8Point(benchmark::State& state) {
  const Matches m = make_matches(false);
  for (auto _ : state) {
    auto e = geometry::fundamental_8point<double>(m.data);
    benchmark::DoNotOptimize(e);
  }
}
BENCHMARK(BM_Fundamental8Point);

void BM_OpenCv8Point(benchmark::State& state) {
  const Matches m = make_matches(false);
  for (auto _ : state) {
    cv::Mat F = cv::findFundamentalMat(m.pj, m.pi, cv::FM_8POINT);
    benchmark::DoNotOptimize(F.data);
  }
}
BENCHMARK(BM_OpenCv8Point);

void BM_FundamentalRansac(benchmark::State& state) {
  const Matches m = make_matches(true);
  RansacWorkspace ws;
  ws.reserve(m.data.size());
  RansacOptions opt;
  opt.threshold = 1.0;
  opt.confidence = 0.99;
  Rng rng(1);
  for (auto _ : state) {
    auto e = geometry::estimate_fundamental<double>(std::span<const geometry::Correspondence<double>>(m.data),
                                                    opt, rng, ws);
    benchmark::DoNotOptimize(e);
  }
}
BENCHMARK(BM_FundamentalRansac);

void BM_OpenCvRansac(benchmark::State& state) {
  const Matches m = make_matches(true);
  for (auto _ : state) {
    cv::Mat F = cv::findFundamentalMat(m.pj, m.pi, cv::FM_RANSAC, 1.0, 0.99);
    benchmark::DoNotOptimize(F.data);
  }
}
BENCHMARK(BM_OpenCvRansac);

}  // namespace

BENCHMARK_MAIN();

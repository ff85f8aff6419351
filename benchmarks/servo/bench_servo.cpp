// Per-cycle cost of the servo laws: the multistage law (Krupa 2003 eq. (7), (8)), the general IBVS
// task on four points (8 x 6, L current or desired), an RLS Jacobian update, and, in the same
// binary, the plain OpenCV way of the IBVS step (cv::invert with DECOMP_SVD, then L^+ e).
#include <benchmark/benchmark.h>

#include <opencv2/core.hpp>
#include <trocar/control/ibvs.hpp>
#include <trocar/control/jacobian_estimators.hpp>
#include <trocar/control/multistage_law.hpp>

namespace {

namespace c = trocar::control;
using trocar::Mat2;
using trocar::Vec2;

Mat2<double> jacobian() {
  Mat2<double> J;
  J << 400, 30, -20, 360;
  return J;
}

void BM_MultistageCentring(benchmark::State& state) {
  const auto law = *c::MultistageLaw<double>::create(c::MultistageGains<double>{}, jacobian());
  Vec2<double> s(330, 250);
  const Vec2<double> s_star(320, 240);
  for (auto _ : state) {
    benchmark::DoNotOptimize(s);
    auto w = law.centring(s, s_star);
    benchmark::DoNotOptimize(w);
  }
}
BENCHMARK(BM_MultistageCentring);

void BM_MultistageDepth(benchmark::State& state) {
  c::MultistageGains<double> g;
  g.max_omega = 0.5;
  g.max_vz = 0.01;
  const auto law = *c::MultistageLaw<double>::create(g, jacobian());
  Vec2<double> s(330, 250);
  const Vec2<double> s_star(320, 240);
  double d0 = 0.03;
  for (auto _ : state) {
    benchmark::DoNotOptimize(s);
    benchmark::DoNotOptimize(d0);
    auto w = law.depth(s, s_star, d0, 0.02);
    benchmark::DoNotOptimize(w);
  }
}
BENCHMARK(BM_MultistageDepth);

// Four points at depth 0.4 m, slightly off their set point.
struct Points {
  c::IbvsTask<double, 8, 6>::Features s, s_star;
  c::IbvsTask<double, 8, 6>::Interaction L;
  Points() {
    const double xs[4] = {-0.12, 0.13, 0.11, -0.14}, ys[4] = {-0.1, -0.12, 0.13, 0.11};
    for (int i = 0; i < 4; ++i) {
      const double x = xs[i], y = ys[i], iz = 1 / 0.4;
      s(2 * i) = x;
      s(2 * i + 1) = y;
      L.row(2 * i) << -iz, 0, x * iz, x * y, -(1 + x * x), y;
      L.row(2 * i + 1) << 0, -iz, y * iz, 1 + y * y, -x * y, -x;
    }
    s_star = s * 1.2;
  }
};

void BM_IbvsTask(benchmark::State& state) {
  const Points p;
  c::IbvsConfig<double> cfg;
  cfg.interaction = state.range(0) == 0 ? c::InteractionChoice::kCurrent : c::InteractionChoice::kDesired;
  auto task = *c::IbvsTask<double, 8, 6>::create(cfg);
  (void)task.set_desired(p.s_star, p.L);
  auto s = p.s;
  for (auto _ : state) {
    benchmark::DoNotOptimize(s);
    auto v = task.compute(s, p.L, 0.0);
    benchmark::DoNotOptimize(v);
  }
  state.SetLabel(state.range(0) == 0 ? "L current" : "L desired");
}
BENCHMARK(BM_IbvsTask)->Arg(0)->Arg(1);

void BM_OpenCV_IbvsPinv(benchmark::State& state) {
  const Points p;
  cv::Mat L(8, 6, CV_64F), e(8, 1, CV_64F), Lp, v;
  for (int r = 0; r < 8; ++r) {
    for (int k = 0; k < 6; ++k) L.at<double>(r, k) = p.L(r, k);
    e.at<double>(r) = p.s(r) - p.s_star(r);
  }
  for (auto _ : state) {
    cv::invert(L, Lp, cv::DECOMP_SVD);
    v = -0.5 * Lp * e;
    benchmark::DoNotOptimize(v.data);
  }
}
BENCHMARK(BM_OpenCV_IbvsPinv);

void BM_RlsUpdate(benchmark::State& state) {
  auto rls = *c::RlsEstimator<double, 2, 2>::create(jacobian(), c::RlsConfig<double>{});
  Vec2<double> dq(0.01, -0.005), ds = jacobian() * dq;
  for (auto _ : state) {
    benchmark::DoNotOptimize(dq);
    auto st = rls.update(dq, ds);
    benchmark::DoNotOptimize(st);
  }
}
BENCHMARK(BM_RlsUpdate);

}  // namespace

BENCHMARK_MAIN();

// Per-cycle cost of the servo laws: the multistage law (Krupa 2003 eq. (7), (8)), the general IBVS
// task on four points (8 x 6, L current or desired; L current also along a moving camera and
// between unrelated matrices, where the Jacobi's warm start helps less or not at all), an RLS
// Jacobian update, and, in the same binary, the plain OpenCV way of the IBVS step (cv::invert with
// DECOMP_SVD, then L^+ e).
#include <benchmark/benchmark.h>

#include <cmath>
#include <opencv2/core.hpp>
#include <trocar/control/ibvs.hpp>
#include <trocar/control/jacobian_estimators.hpp>
#include <trocar/control/multistage_law.hpp>
#include <vector>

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

// Four points at depth z (0.4 m by default), turned by theta about the optical axis and shifted by
// dx, slightly off their set point.
struct Points {
  c::IbvsTask<double, 8, 6>::Features s, s_star;
  c::IbvsTask<double, 8, 6>::Interaction L;
  explicit Points(double theta = 0, double z = 0.4, double dx = 0) {
    const double xs[4] = {-0.12, 0.13, 0.11, -0.14}, ys[4] = {-0.1, -0.12, 0.13, 0.11};
    const double ct = std::cos(theta), st = std::sin(theta);
    for (int i = 0; i < 4; ++i) {
      const double x = ct * xs[i] - st * ys[i] + dx, y = st * xs[i] + ct * ys[i], iz = 1 / z;
      s(2 * i) = x;
      s(2 * i + 1) = y;
      L.row(2 * i) << -iz, 0, x * iz, x * y, -(1 + x * x), y;
      L.row(2 * i + 1) << 0, -iz, y * iz, 1 + y * y, -x * y, -x;
    }
    s_star = s * 1.2;
  }
};

// 256 cycles of a camera turning 2 mrad, approaching 0.2 mm and sliding 0.1 mm per cycle (a 50 Hz
// servo at 0.1 rad/s, 10 mm/s and 5 mm/s), back and forth so the sequence loops smoothly.
std::vector<Points> moving_sequence() {
  std::vector<Points> seq;
  for (int k = 0; k < 512; ++k) {
    const int j = k < 256 ? k : 511 - k;
    seq.emplace_back(0.002 * j, 0.4 - 0.0002 * j, 0.0001 * j);
  }
  return seq;
}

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

// L current along a trajectory (/0: L changes every cycle as a servo sees it) and alternating
// between two unrelated matrices (/1: the warm start never helps, the cold-start cost).
void BM_IbvsTaskSequence(benchmark::State& state) {
  const std::vector<Points> seq =
      state.range(0) == 0 ? moving_sequence() : std::vector<Points>{Points(), Points(1.3, 0.25, 0.05)};
  auto task = *c::IbvsTask<double, 8, 6>::create(c::IbvsConfig<double>{});
  (void)task.set_desired(seq[0].s_star);
  std::size_t k = 0;
  long sweeps = 0;
  for (auto _ : state) {
    const Points& p = seq[k];
    k = k + 1 == seq.size() ? 0 : k + 1;
    auto v = task.compute(p.s, p.L, 0.0);
    benchmark::DoNotOptimize(v);
    sweeps += task.diagnostics().sweeps;
  }
  state.counters["sweeps"] = benchmark::Counter(double(sweeps), benchmark::Counter::kAvgIterations);
  state.SetLabel(state.range(0) == 0 ? "L current, moving" : "L current, unrelated each cycle");
}
BENCHMARK(BM_IbvsTaskSequence)->Arg(0)->Arg(1);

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

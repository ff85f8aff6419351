// Cost of the checked command path per control cycle: CommandGate::check on 2, 4 and 6 axes with
// commands that saturate (the common case of a law far from its goal), beside a plain per-axis
// std::clamp of velocity and change (what a loop without the gate would do; it keeps neither the
// direction nor reports anything). OpenCV has no equivalent.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <random>
#include <trocar/core/command.hpp>
#include <vector>

namespace {

template <int N>
std::vector<Eigen::Matrix<double, N, 1>> raw_commands() {
  std::mt19937_64 eng(1);
  std::vector<Eigen::Matrix<double, N, 1>> v(1024);
  for (auto& x : v)
    for (int i = 0; i < N; ++i) x(i) = (static_cast<double>(eng() >> 11) * 0x1.0p-53 - 0.5) * 6.0;
  return v;
}

template <int N>
void BM_GateCheck(benchmark::State& state) {
  trocar::CommandLimits<N> l;
  l.max_velocity.setConstant(1.0);
  l.max_acceleration.setConstant(20.0);
  auto gate = *trocar::CommandGate<N>::create(l, 0.01);
  const auto raw = raw_commands<N>();
  std::size_t k = 0;
  for (auto _ : state) {
    const trocar::CheckedCommand<N> c = gate.check(raw[k++ & 1023u]);
    benchmark::DoNotOptimize(c.velocity().data());
  }
}

template <int N>
void BM_PlainClamp(benchmark::State& state) {
  const auto raw = raw_commands<N>();
  Eigen::Matrix<double, N, 1> last = Eigen::Matrix<double, N, 1>::Zero();
  std::size_t k = 0;
  for (auto _ : state) {
    const auto& r = raw[k++ & 1023u];
    for (int i = 0; i < N; ++i) {
      const double v = std::clamp(r(i), -1.0, 1.0);
      last(i) = std::clamp(v, last(i) - 0.2, last(i) + 0.2);
    }
    benchmark::DoNotOptimize(last.data());
  }
}

BENCHMARK(BM_GateCheck<2>);
BENCHMARK(BM_GateCheck<4>);
BENCHMARK(BM_GateCheck<6>);
BENCHMARK(BM_PlainClamp<4>);
BENCHMARK(BM_PlainClamp<6>);

}  // namespace

BENCHMARK_MAIN();

// Seeded random numbers for the simulators: std::mt19937_64 (fully specified by the standard) with
// uniform and Gaussian draws written out here, so that a seed gives the same scene on every
// standard library (std:: distributions are implementation-defined). Allocation-free.
#pragma once

#include <cmath>
#include <cstdint>
#include <numbers>
#include <random>

namespace trocar::sim {

/// A seeded generator: every random choice of a simulated device or scene comes from one.
class Rng {
 public:
  explicit Rng(std::uint64_t seed = 1) noexcept : engine_(seed) {}

  /// Uniform in [0, 1), 53 random bits.
  double uniform() noexcept { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  /// Uniform in [a, b).
  double uniform(double a, double b) noexcept { return a + (b - a) * uniform(); }
  /// Uniform integer in [0, n) (n > 0); the modulo bias is below 2^-40 for n < 2^24.
  std::uint64_t below(std::uint64_t n) noexcept { return n == 0 ? 0 : engine_() % n; }
  /// True with probability p.
  bool bernoulli(double p) noexcept { return uniform() < p; }
  /// Standard normal draw (Box-Muller, both values used).
  double normal() noexcept {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u1 = uniform();
    while (u1 <= 0.0) u1 = uniform();
    const double u2 = uniform();
    const double r = std::sqrt(-2.0 * std::log(u1));
    const double a = 2.0 * std::numbers::pi * u2;
    spare_ = r * std::sin(a);
    has_spare_ = true;
    return r * std::cos(a);
  }
  /// Normal draw with mean m and standard deviation s.
  double normal(double m, double s) noexcept { return m + s * normal(); }

  /// The underlying engine, for code that needs one.
  std::mt19937_64& engine() noexcept { return engine_; }

 private:
  std::mt19937_64 engine_;
  double spare_{0.0};
  bool has_spare_{false};
};

}  // namespace trocar::sim

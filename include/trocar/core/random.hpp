// Seeded random numbers for every layer (simulators, RANSAC, particle filters): std::mt19937_64,
// whose output is fixed by the standard, with uniform, Gaussian and index draws written out here,
// so that a seed gives the same stream on every standard library. Allocation-free. No paper.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <numbers>
#include <random>
#include <span>

#include "trocar/core/result.hpp"

namespace trocar {

/// A seeded generator: every random choice in trocar comes from one. It is also a
/// UniformRandomBitGenerator (operator(), min(), max()) for code that needs an engine.
class Rng {
 public:
  using result_type = std::uint64_t;

  explicit Rng(std::uint64_t seed = 1) noexcept : engine_(seed) {}

  /// Restart the stream from `seed` (as if newly constructed).
  void seed(std::uint64_t seed) noexcept {
    engine_.seed(seed);
    has_spare_ = false;
    spare_ = 0.0;
  }

  /// The next raw 64-bit output of std::mt19937_64.
  result_type operator()() noexcept { return engine_(); }
  static constexpr result_type min() noexcept { return std::mt19937_64::min(); }
  static constexpr result_type max() noexcept { return std::mt19937_64::max(); }

  /// Uniform in [0, 1), 53 random bits.
  double uniform() noexcept { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  /// Uniform in [a, b).
  double uniform(double a, double b) noexcept { return a + (b - a) * uniform(); }
  /// Uniform integer in [0, n) (n > 0; 0 for n = 0); the modulo bias is below 2^-40 for n < 2^24.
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

  /// out.size() distinct indices drawn uniformly from [0, n) without replacement, into the
  /// caller's buffer (Floyd's algorithm: every subset equally likely; the order within `out` is
  /// not uniform). O(k^2) for k = out.size(), meant for small samples (RANSAC, resampling seeds).
  /// kInvalidArgument when k > n.
  Status sample_without_replacement(std::size_t n, std::span<std::size_t> out) noexcept {
    const std::size_t k = out.size();
    if (k > n) return fail(Errc::kInvalidArgument, "Rng: sample larger than the population");
    std::size_t filled = 0;
    for (std::size_t j = n - k; j < n; ++j) {
      const auto t = static_cast<std::size_t>(below(static_cast<std::uint64_t>(j) + 1));
      bool taken = false;
      for (std::size_t i = 0; i < filled; ++i) {
        if (out[i] == t) {
          taken = true;
          break;
        }
      }
      out[filled++] = taken ? j : t;
    }
    return ok();
  }

  /// The underlying engine, for code that needs one.
  std::mt19937_64& engine() noexcept { return engine_; }

 private:
  std::mt19937_64 engine_;
  double spare_{0.0};
  bool has_spare_{false};
};

}  // namespace trocar

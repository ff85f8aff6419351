// Deterministic randomness for the simulator: splitmix64 hashing (so a frame's noise depends only
// on the seed and the frame time, never on call order) and a table of Gaussian samples.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>
#include "trocar/core/random.hpp"

namespace trocar::sim {

/// splitmix64: a fast, well-mixed 64-bit hash.
[[nodiscard]] constexpr std::uint64_t splitmix64(std::uint64_t x) noexcept {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

/// Hash of a seed, a time in seconds (to the microsecond) and an index.
[[nodiscard]] inline std::uint64_t hash_time(std::uint64_t seed, double t, std::uint64_t index) noexcept {
  const auto us = static_cast<std::int64_t>(std::llround(t * 1e6));
  return splitmix64(seed ^ splitmix64(static_cast<std::uint64_t>(us) ^ splitmix64(index + 0x51ED2701ULL)));
}

/// A table of N(0, 1) samples stored as int16 in units of 1/256, indexed cyclically.
class GaussianTable {
 public:
  static constexpr std::size_t kSize = 1u << 16;

  explicit GaussianTable(std::uint64_t seed = 1) : values_(kSize) {
    Rng rng(seed);  // same stream on every standard library
    for (auto& v : values_) {
      const double s = std::clamp(rng.normal(), -4.0, 4.0);
      v = static_cast<std::int16_t>(std::lround(s * 256.0));
    }
  }
  [[nodiscard]] std::int16_t operator[](std::size_t i) const noexcept { return values_[i & (kSize - 1)]; }
  [[nodiscard]] const std::int16_t* data() const noexcept { return values_.data(); }

 private:
  std::vector<std::int16_t> values_;
};

}  // namespace trocar::sim

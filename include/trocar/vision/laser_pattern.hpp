// Centre of the laser pattern from the visible spot centroids (Krupa 2003 §III, the image point the
// servo centres), robust to hidden spots through the remembered spot offsets.
#pragma once

#include <array>
#include <cstddef>
#include <limits>
#include <span>

#include "trocar/core/types.hpp"

namespace trocar::vision {

/// Centre of a laser pattern from the visible spot centroids, robust to hidden spots: while all
/// `expected` spots are seen it remembers each spot's offset from their mean; with some hidden it
/// matches the visible spots to the remembered ones (nearest predicted position) and averages
/// (spot - offset), which removes the bias of a plain mean over the visible spots.
class LaserPattern {
 public:
  static constexpr int kMax = 8;
  LaserPattern() noexcept { offset_.fill(Vec2<double>::Zero()); }  // Eigen leaves `{}` uninitialised
  /// Returns the centre; `corrected` says the remembered pattern was used.
  Vec2<double> update(std::span<const Vec2<double>> spots, int expected, bool& corrected) noexcept {
    corrected = false;
    // Non-finite spots are dropped: a NaN distance would leave a spot unassigned.
    std::array<Vec2<double>, kMax> pts;
    pts.fill(Vec2<double>::Zero());
    int n = 0;
    for (std::size_t i = 0; i < spots.size() && n < kMax; ++i)
      if (spots[i].allFinite()) pts[static_cast<std::size_t>(n++)] = spots[i];
    Vec2<double> mean = Vec2<double>::Zero();
    for (int i = 0; i < n; ++i) mean += pts[static_cast<std::size_t>(i)];
    if (n > 0) mean /= static_cast<double>(n);
    if (n == expected && n > 0) {
      for (int i = 0; i < n; ++i)
        offset_[static_cast<std::size_t>(i)] = pts[static_cast<std::size_t>(i)] - mean;
      count_ = n;
      last_ = mean;
      have_ = true;
      return mean;
    }
    if (!have_ || n == 0 || n > count_) {
      if (n > 0) last_ = mean;
      return mean;
    }
    // Greedy assignment of the visible spots to remembered ones by predicted position.
    std::array<bool, kMax> used{};
    Vec2<double> c = Vec2<double>::Zero();
    int assigned = 0;
    for (int i = 0; i < n; ++i) {
      const Vec2<double>& p = pts[static_cast<std::size_t>(i)];
      int best = -1;
      double best_d = std::numeric_limits<double>::infinity();
      for (int j = 0; j < count_; ++j) {
        if (used[static_cast<std::size_t>(j)]) continue;
        const double d = (p - (last_ + offset_[static_cast<std::size_t>(j)])).squaredNorm();
        if (d < best_d) {
          best_d = d;
          best = j;
        }
      }
      if (best < 0) continue;  // no remembered spot left (cannot happen with finite spots)
      used[static_cast<std::size_t>(best)] = true;
      c += p - offset_[static_cast<std::size_t>(best)];
      ++assigned;
    }
    if (assigned == 0) {
      last_ = mean;
      return mean;
    }
    c /= static_cast<double>(assigned);
    corrected = true;
    last_ = c;
    return c;
  }
  void reset() noexcept { have_ = false; }

 private:
  std::array<Vec2<double>, kMax> offset_{};
  Vec2<double> last_{0.0, 0.0};
  int count_{0};
  bool have_{false};
};

}  // namespace trocar::vision

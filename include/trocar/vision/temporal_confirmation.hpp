// Temporal filters of the detector's output (Krupa 2003 §III, "a temporal low-pass on the feature
// coordinates"): the first-order low-pass, and the confirmation of blobs by the previous frames.
#pragma once

#include <algorithm>
#include <array>
#include <cstddef>

#include "trocar/core/types.hpp"
#include "trocar/vision/blob.hpp"

namespace trocar::vision {

/// First-order low-pass on a feature coordinate: y += alpha (x - y); restarts after a loss.
class FeatureLowPass {
 public:
  explicit FeatureLowPass(double alpha = 0.5) noexcept : alpha_(std::clamp(alpha, 1e-3, 1.0)) {}
  /// Feeds a measurement; returns the filtered value.
  Vec2<double> update(const Vec2<double>& x) noexcept {
    if (!valid_ || !y_.allFinite()) {
      y_ = x;
      valid_ = true;
    } else {
      y_ += alpha_ * (x - y_);
    }
    return y_;
  }
  void reset() noexcept { valid_ = false; }
  [[nodiscard]] bool valid() const noexcept { return valid_; }
  [[nodiscard]] const Vec2<double>& value() const noexcept { return y_; }

 private:
  double alpha_;
  Vec2<double> y_{0.0, 0.0};
  bool valid_{false};
};

/// Temporal confirmation of blobs (MarkerDetectorConfig::confirm_radius): markers move 1-2 px a
/// frame, while the combing a fast instrument's edge leaves moves with the edge. A blob passes only
/// if a blob of its field lay near it in the previous frame, or a marker that passed was
/// remembered near it (so that a marker uncovered after an occlusion is not delayed).
class TemporalConfirmation {
 public:
  static constexpr int kHist = 64;  ///< blobs remembered per field

  /// Forgets the history and the memory.
  void reset() noexcept {
    n_hist_ = {0, 0};
    n_mem_ = {0, 0};
  }
  /// Fails the passing blobs of arr[0, n) that had no blob of their field within `radius` in the
  /// previous frame, nor a remembered marker within 2 radius (snr_passed off, unconfirmed on).
  /// Returns their number.
  int confirm(Blob* arr, int n, double radius) noexcept {
    const double r2 = radius * radius;
    int failed = 0;
    for (int i = 0; i < n; ++i) {
      Blob& b = arr[i];
      const std::size_t f = static_cast<std::size_t>(first_row(b.field));
      bool near = false;
      for (int k = 0; k < n_hist_[f] && !near; ++k) {
        const Point& p = hist_[f][static_cast<std::size_t>(k)];
        const double dx = p.x - b.centre.x(), dy = p.y - b.centre.y();
        near = dx * dx + dy * dy <= r2;
      }
      for (int k = 0; k < n_mem_[f] && !near; ++k) {
        const Memory& p = mem_[f][static_cast<std::size_t>(k)];
        const double dx = p.x - b.centre.x(), dy = p.y - b.centre.y();
        near = dx * dx + dy * dy <= 4.0 * r2;
      }
      if (!near && b.snr_passed) {
        b.snr_passed = false;
        b.unconfirmed = true;
        ++failed;
      }
    }
    return failed;
  }
  /// After a frame: every kept blob of las[0, nl) and led[0, ne) becomes the next frame's history;
  /// with radius > 0 the passing ones refresh the memory, which forgets a marker unseen for more
  /// than `memory` frames.
  void remember(const Blob* las, int nl, const Blob* led, int ne, double radius, int memory) noexcept {
    // History for the next frame's confirmation: every kept blob, passing or not.
    n_hist_ = {0, 0};
    const auto note = [&](const Blob* arr, int n) {
      for (int i = 0; i < n; ++i) {
        const std::size_t f = static_cast<std::size_t>(first_row(arr[i].field));
        if (n_hist_[f] < kHist)
          hist_[f][static_cast<std::size_t>(n_hist_[f]++)] = Point{arr[i].centre.x(), arr[i].centre.y()};
        // A blob whose fitted centre left its centroid (a spot partly covered, or merged with
        // combing) confirms near either next frame.
        if (n_hist_[f] < kHist && (arr[i].centre - arr[i].centroid).squaredNorm() > 1.0)
          hist_[f][static_cast<std::size_t>(n_hist_[f]++)] = Point{arr[i].centroid.x(), arr[i].centroid.y()};
      }
    };
    note(las, nl);
    note(led, ne);
    // Memory of passing markers: refreshed where seen, aged elsewhere, forgotten after confirm_memory.
    if (radius > 0.0) {
      const double r2 = radius * radius;
      for (std::size_t f = 0; f < 2; ++f)
        for (int k = 0; k < n_mem_[f]; ++k) ++mem_[f][static_cast<std::size_t>(k)].age;
      const auto refresh = [&](const Blob* arr, int n) {
        for (int i = 0; i < n; ++i) {
          if (!arr[i].snr_passed) continue;
          const std::size_t f = static_cast<std::size_t>(first_row(arr[i].field));
          const double qx = arr[i].centre.x(), qy = arr[i].centre.y();
          int best = -1;
          double best_d = 4.0 * r2;
          for (int k = 0; k < n_mem_[f]; ++k) {
            const Memory& p = mem_[f][static_cast<std::size_t>(k)];
            const double d2 = (p.x - qx) * (p.x - qx) + (p.y - qy) * (p.y - qy);
            if (d2 <= best_d) {
              best_d = d2;
              best = k;
            }
          }
          if (best < 0 && n_mem_[f] < kHist) best = n_mem_[f]++;
          if (best >= 0) mem_[f][static_cast<std::size_t>(best)] = Memory{qx, qy, 0};
        }
      };
      refresh(las, nl);
      refresh(led, ne);
      for (std::size_t f = 0; f < 2; ++f) {
        int w = 0;
        for (int k = 0; k < n_mem_[f]; ++k)
          if (mem_[f][static_cast<std::size_t>(k)].age <= memory)
            mem_[f][static_cast<std::size_t>(w++)] = mem_[f][static_cast<std::size_t>(k)];
        n_mem_[f] = w;
      }
    }
  }

 private:
  struct Point {
    double x, y;
  };
  std::array<std::array<Point, kHist>, 2> hist_{};
  std::array<int, 2> n_hist_{0, 0};
  struct Memory {
    double x, y;
    int age;
  };
  std::array<std::array<Memory, kHist>, 2> mem_{};
  std::array<int, 2> n_mem_{0, 0};
};

}  // namespace trocar::vision

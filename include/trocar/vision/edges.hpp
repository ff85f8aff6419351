// LED contours (Krupa 2003 §III): gradient, non-maxima suppression by gradient
// magnitude and direction (1-pixel-wide edges), hysteresis with two thresholds, edge tracking into
// ordered chains with sub-pixel positions, and merging of chains by mutual favorite pairing.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "trocar/core/image.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::vision {

/// Parameters of EdgeDetector::detect().
struct EdgeConfig {
  /// Hysteresis thresholds on the gradient magnitude (Sobel / 8, i.e. response units per pixel).
  /// With `relative`, they are fractions of the largest gradient magnitude in the view.
  float low{0.1f};
  float high{0.3f};
  bool relative{true};
  int min_chain_points{4};      ///< chains shorter than this (after tracking) are dropped
  bool merge{true};             ///< merge chains by mutual favorite pairing
  float merge_max_gap{4.0f};    ///< largest gap between two chain ends that may be bridged, pixels
  float merge_max_angle{0.7f};  ///< largest turn, radians, of the gap against either end's tangent
  int merge_max_rounds{8};      ///< pairing rounds (each round merges all mutual favorites)
};

/// An edge point in view coordinates (pixel centres at integers), with the unit gradient direction.
struct EdgePoint {
  float x{0};
  float y{0};
  float nx{0};  ///< gradient direction (towards higher response), unit
  float ny{0};
  float magnitude{0};  ///< gradient magnitude at the pixel
};

/// A chain of ordered edge points: points()[begin, end).
struct EdgeChain {
  int begin{0};
  int end{0};
  bool closed{false};  ///< the chain closes on itself (its last point neighbours its first)
  [[nodiscard]] int size() const noexcept { return end - begin; }
};

/// Edge detection, tracking and merging on float images (for instance the high-pass filtered LED
/// field). Owns its workspace: after a first call on the largest view it allocates nothing.
/// Positions are in the coordinates of the view given to detect().
class EdgeDetector {
 public:
  /// Labels of edge_map().
  static constexpr std::uint8_t kNone = 0, kWeak = 1, kStrong = 2, kEdge = 3;

  /// Fix the workspace for views of up to `width` x `height` pixels (warm-up). After it, detect()
  /// never allocates: a larger view returns Errc::kOutOfRange instead of growing the workspace.
  void reserve(int width, int height) {
    grow(static_cast<std::size_t>(std::max(width, 0)) * static_cast<std::size_t>(std::max(height, 0)));
    fixed_ = true;
  }

  /// Pixel capacity of the workspace, and whether reserve() fixed it.
  [[nodiscard]] std::size_t capacity() const noexcept { return capacity_; }
  [[nodiscard]] bool fixed() const noexcept { return fixed_; }

  /// Run the whole pipeline on `img`. Errors: empty view (kEmptyInput), a view smaller than 3x3
  /// (kInsufficientData), non-finite pixels or gradients (kNotFinite), bad thresholds
  /// (kInvalidArgument), a view larger than the reserve()d workspace or out of memory (kOutOfRange).
  /// Without reserve(), the workspace grows to the largest view seen (allocating only then).
  Status detect(ImageView<const float> img, const EdgeConfig& cfg = {}) noexcept {
    if (img.empty()) return fail(Errc::kEmptyInput, "EdgeDetector: empty view");
    if (img.width() < 3 || img.height() < 3)
      return fail(Errc::kInsufficientData, "EdgeDetector: view smaller than 3x3");
    if (!(cfg.low >= 0.0f) || !(cfg.high >= cfg.low) || cfg.min_chain_points < 1 ||
        !(cfg.merge_max_gap >= 0.0f))
      return fail(Errc::kInvalidArgument, "EdgeDetector: thresholds must satisfy 0 <= low <= high");
    const std::size_t need = static_cast<std::size_t>(img.width()) * static_cast<std::size_t>(img.height());
    if (need > capacity_) {
      if (fixed_) return fail(Errc::kOutOfRange, "EdgeDetector: view larger than the reserved workspace");
      try {
        grow(need);
      } catch (...) {
        return fail(Errc::kOutOfRange, "EdgeDetector: out of memory growing the workspace");
      }
    }
    return run(img, cfg);
  }

  /// All edge points, chain by chain.
  [[nodiscard]] std::span<const EdgePoint> points() const noexcept { return points_; }

 private:
  /// The pipeline on a view that fits the workspace (nothing below allocates).
  Status run(ImageView<const float> img, const EdgeConfig& cfg) noexcept {
    w_ = img.width();
    h_ = img.height();
    points_.clear();
    chains_.clear();
    if (!gradient(img)) return fail(Errc::kNotFinite, "EdgeDetector: non-finite pixel or gradient");
    float low = cfg.low, high = cfg.high;
    if (cfg.relative) {
      const float mx = *std::max_element(mag_.begin(), mag_.end());
      low *= mx;
      high *= mx;
    }
    // A flat view has no edges: leave the result empty.
    if (!(high > 0.0f)) {
      std::fill(label_.begin(), label_.end(), kNone);
      return ok();
    }
    suppress_non_maxima(low, high);
    hysteresis();
    track(cfg.min_chain_points);
    if (cfg.merge) {
      for (int round = 0; round < cfg.merge_max_rounds; ++round)
        if (!merge_round(cfg)) break;
    }
    return ok();
  }

 public:
  /// The chains (indices into points()), in the order found.
  [[nodiscard]] std::span<const EdgeChain> chains() const noexcept { return chains_; }
  /// The points of one chain.
  [[nodiscard]] std::span<const EdgePoint> chain_points(const EdgeChain& c) const noexcept {
    return std::span<const EdgePoint>(points_).subspan(static_cast<std::size_t>(c.begin),
                                                       static_cast<std::size_t>(c.size()));
  }
  /// Index of the longest chain, or -1 when there is none.
  [[nodiscard]] int longest_chain() const noexcept {
    int best = -1, len = 0;
    for (int i = 0; i < static_cast<int>(chains_.size()); ++i)
      if (chains_[static_cast<std::size_t>(i)].size() > len) {
        len = chains_[static_cast<std::size_t>(i)].size();
        best = i;
      }
    return best;
  }
  /// Per-pixel labels after hysteresis: kEdge for kept edge pixels (one pixel wide), kWeak for
  /// suppressed-by-hysteresis candidates, kNone otherwise. Valid until the next detect().
  [[nodiscard]] ImageView<const std::uint8_t> edge_map() const noexcept { return {label_.data(), w_, h_}; }
  /// Gradient magnitude (Sobel / 8). Valid until the next detect().
  [[nodiscard]] ImageView<const float> magnitude() const noexcept { return {mag_.data(), w_, h_}; }

  /// One pairing round on the current chains: every two chain ends that are each other's best
  /// candidate (gap at most merge_max_gap, both tangents within merge_max_angle of the gap,
  /// cost = gap / max_gap + (1 - cos) + (1 - cos)) are joined. Returns whether anything merged.
  bool merge_round(const EdgeConfig& cfg) noexcept {
    const int nc = static_cast<int>(chains_.size());
    if (nc == 0) return false;
    // Never grow here: the workspace (grown by detect() or set_chains()) holds every merge.
    if (static_cast<std::size_t>(2 * nc) > ends_.capacity() || points_.size() > scratch_.capacity() ||
        static_cast<std::size_t>(nc) > chains_scratch_.capacity())
      return false;
    ends_.resize(static_cast<std::size_t>(2 * nc));
    favorite_.resize(static_cast<std::size_t>(2 * nc));
    link_.resize(static_cast<std::size_t>(2 * nc));
    for (int c = 0; c < nc; ++c) {
      const EdgeChain& ch = chains_[static_cast<std::size_t>(c)];
      for (int side = 0; side < 2; ++side) {
        End& e = ends_[static_cast<std::size_t>(2 * c + side)];
        e.valid = !ch.closed && ch.size() >= 2;
        if (!e.valid) continue;
        const int k = std::min(3, ch.size() - 1);
        const EdgePoint& p = side == 0 ? points_[static_cast<std::size_t>(ch.begin)]
                                       : points_[static_cast<std::size_t>(ch.end - 1)];
        const EdgePoint& q = side == 0 ? points_[static_cast<std::size_t>(ch.begin + k)]
                                       : points_[static_cast<std::size_t>(ch.end - 1 - k)];
        e.x = p.x;
        e.y = p.y;
        float tx = p.x - q.x, ty = p.y - q.y;
        const float tn = std::hypot(tx, ty);
        if (tn > 0.0f) {
          tx /= tn;
          ty /= tn;
        }
        e.tx = tx;
        e.ty = ty;
      }
    }
    const float cos_max = std::cos(cfg.merge_max_angle);
    const float gap = std::max(cfg.merge_max_gap, 1e-6f);
    const int ne = 2 * nc;
    for (int i = 0; i < ne; ++i) {
      favorite_[static_cast<std::size_t>(i)] = -1;
      const End& a = ends_[static_cast<std::size_t>(i)];
      if (!a.valid) continue;
      float best = std::numeric_limits<float>::infinity();
      for (int j = 0; j < ne; ++j) {
        if (j == i) continue;
        const End& b = ends_[static_cast<std::size_t>(j)];
        if (!b.valid) continue;
        // A chain may close on itself only when it is long enough to bound a region.
        if (j / 2 == i / 2 && chains_[static_cast<std::size_t>(i / 2)].size() < 8) continue;
        const float gx = b.x - a.x, gy = b.y - a.y;
        const float d = std::hypot(gx, gy);
        if (d > gap) continue;
        float c1, c2;
        if (d > 1e-3f) {
          c1 = (a.tx * gx + a.ty * gy) / d;
          c2 = -(b.tx * gx + b.ty * gy) / d;
        } else {
          c1 = c2 = -(a.tx * b.tx + a.ty * b.ty);
        }
        // Adjacent ends (d <= sqrt 2) need only tangents that do not fold back.
        const float need = d <= 1.5f ? 0.0f : cos_max;
        if (c1 < need || c2 < need) continue;
        const float cost = d / gap + (1.0f - c1) + (1.0f - c2);
        if (cost < best) {
          best = cost;
          favorite_[static_cast<std::size_t>(i)] = j;
        }
      }
    }
    bool any = false;
    for (int i = 0; i < ne; ++i) {
      const int j = favorite_[static_cast<std::size_t>(i)];
      link_[static_cast<std::size_t>(i)] = (j >= 0 && favorite_[static_cast<std::size_t>(j)] == i) ? j : -1;
      any = any || link_[static_cast<std::size_t>(i)] >= 0;
    }
    if (!any) return false;
    // Rebuild the chains by walking the links: paths first (from an unlinked end), then cycles.
    visited_.assign(static_cast<std::size_t>(nc), 0);
    scratch_.clear();
    chains_scratch_.clear();
    for (int pass = 0; pass < 2; ++pass) {
      for (int c = 0; c < nc; ++c) {
        if (visited_[static_cast<std::size_t>(c)]) continue;
        int enter = -1;
        if (pass == 0) {
          if (link_[static_cast<std::size_t>(2 * c)] < 0)
            enter = 2 * c;
          else if (link_[static_cast<std::size_t>(2 * c + 1)] < 0)
            enter = 2 * c + 1;
          else
            continue;
        } else {
          enter = 2 * c;
        }
        EdgeChain out;
        out.begin = static_cast<int>(scratch_.size());
        bool closed = pass == 1 || chains_[static_cast<std::size_t>(c)].closed;
        int e = enter;
        while (e >= 0 && !visited_[static_cast<std::size_t>(e / 2)]) {
          const int cc = e / 2;
          visited_[static_cast<std::size_t>(cc)] = 1;
          const EdgeChain& ch = chains_[static_cast<std::size_t>(cc)];
          if (e % 2 == 0) {
            for (int k = ch.begin; k < ch.end; ++k) scratch_.push_back(points_[static_cast<std::size_t>(k)]);
          } else {
            for (int k = ch.end - 1; k >= ch.begin; --k)
              scratch_.push_back(points_[static_cast<std::size_t>(k)]);
          }
          const int exit_end = (e % 2 == 0) ? 2 * cc + 1 : 2 * cc;
          e = link_[static_cast<std::size_t>(exit_end)];
        }
        out.end = static_cast<int>(scratch_.size());
        out.closed = closed;
        chains_scratch_.push_back(out);
      }
    }
    points_.swap(scratch_);
    chains_.swap(chains_scratch_);
    return true;
  }

  /// Replace the chains by the given ones (for tests of merge_round and for callers that track
  /// edges themselves). Allocates (growing the workspace) when larger than it.
  void set_chains(std::span<const EdgePoint> pts, std::span<const EdgeChain> chains) {
    grow(std::max(pts.size(), chains.size()));
    points_.assign(pts.begin(), pts.end());
    chains_.assign(chains.begin(), chains.end());
  }

 private:
  void grow(std::size_t n) {
    if (n <= capacity_) return;
    capacity_ = n;
    gx_.reserve(n);
    gy_.reserve(n);
    mag_.reserve(n);
    label_.reserve(n);
    index_.reserve(n);
    stack_.reserve(n);
    points_.reserve(n);
    scratch_.reserve(n);
    walk_a_.reserve(n);
    walk_b_.reserve(n);
    chains_.reserve(n);
    chains_scratch_.reserve(n);
    ends_.reserve(2 * n);
    favorite_.reserve(2 * n);
    link_.reserve(2 * n);
    visited_.reserve(n);
  }

  struct End {
    float x, y, tx, ty;
    bool valid;
  };

  [[nodiscard]] std::size_t at(int x, int y) const noexcept {
    return static_cast<std::size_t>(y) * static_cast<std::size_t>(w_) + static_cast<std::size_t>(x);
  }

  static constexpr float kMaxMag = std::numeric_limits<float>::max();
  bool gradient(ImageView<const float> img) noexcept {
    const std::size_t n = static_cast<std::size_t>(w_) * static_cast<std::size_t>(h_);
    gx_.assign(n, 0.0f);
    gy_.assign(n, 0.0f);
    mag_.assign(n, 0.0f);
    label_.assign(n, kNone);
    bool finite = true;
    for (int y = 0; y < h_; ++y) {
      const float* r = img.row(y);
      for (int x = 0; x < w_; ++x) finite = finite && std::isfinite(r[x]);
    }
    if (!finite) return false;
    for (int y = 1; y + 1 < h_; ++y) {
      const float* up = img.row(y - 1);
      const float* mid = img.row(y);
      const float* dn = img.row(y + 1);
      for (int x = 1; x + 1 < w_; ++x) {
        const float gx =
            ((up[x + 1] - up[x - 1]) + 2.0f * (mid[x + 1] - mid[x - 1]) + (dn[x + 1] - dn[x - 1])) * 0.125f;
        const float gy =
            ((dn[x - 1] - up[x - 1]) + 2.0f * (dn[x] - up[x]) + (dn[x + 1] - up[x + 1])) * 0.125f;
        const std::size_t i = at(x, y);
        gx_[i] = gx;
        gy_[i] = gy;
        // In double: gx * gx overflows float for pixel values near FLT_MAX.
        const double m = std::sqrt(static_cast<double>(gx) * gx + static_cast<double>(gy) * gy);
        if (!std::isfinite(gx) || !std::isfinite(gy) || !(m <= static_cast<double>(kMaxMag))) return false;
        mag_[i] = static_cast<float>(m);
      }
    }
    return true;
  }

  /// Neighbour step along the quantised gradient direction (one of 4 sectors).
  void direction_step(std::size_t i, int& dx, int& dy) const noexcept {
    constexpr float kTan22 = 0.41421356f;
    const float ax = std::abs(gx_[i]), ay = std::abs(gy_[i]);
    if (ay <= kTan22 * ax) {
      dx = 1;
      dy = 0;
    } else if (ax <= kTan22 * ay) {
      dx = 0;
      dy = 1;
    } else {
      dx = 1;
      dy = (gx_[i] > 0.0f) == (gy_[i] > 0.0f) ? 1 : -1;
    }
  }

  void suppress_non_maxima(float low, float high) noexcept {
    for (int y = 1; y + 1 < h_; ++y) {
      for (int x = 1; x + 1 < w_; ++x) {
        const std::size_t i = at(x, y);
        const float m = mag_[i];
        if (!(m >= low) || m <= 0.0f) continue;
        int dx, dy;
        direction_step(i, dx, dy);
        const float mp = mag_[at(x + dx, y + dy)];
        const float mm = mag_[at(x - dx, y - dy)];
        // Strict on one side, so that a plateau of two equal pixels keeps exactly one.
        if (m > mm && m >= mp) label_[i] = m >= high ? kStrong : kWeak;
      }
    }
  }

  void hysteresis() noexcept {
    stack_.clear();
    for (int y = 0; y < h_; ++y)
      for (int x = 0; x < w_; ++x)
        if (label_[at(x, y)] == kStrong) {
          label_[at(x, y)] = kEdge;
          stack_.push_back(static_cast<int>(at(x, y)));
        }
    while (!stack_.empty()) {
      const int i = stack_.back();
      stack_.pop_back();
      const int x = i % w_, y = i / w_;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int u = x + dx, v = y + dy;
          if (u < 0 || v < 0 || u >= w_ || v >= h_) continue;
          const std::size_t j = at(u, v);
          if (label_[j] == kWeak) {
            label_[j] = kEdge;
            stack_.push_back(static_cast<int>(j));
          }
        }
    }
  }

  /// Sub-pixel edge point of pixel (x, y): the vertex of the parabola through the magnitudes
  /// along the quantised gradient direction.
  [[nodiscard]] EdgePoint subpixel(int x, int y) const noexcept {
    const std::size_t i = at(x, y);
    int dx, dy;
    direction_step(i, dx, dy);
    const float m0 = mag_[i];
    const float mp = mag_[at(x + dx, y + dy)];
    const float mm = mag_[at(x - dx, y - dy)];
    const float den = mm - 2.0f * m0 + mp;
    float off = den < 0.0f ? 0.5f * (mm - mp) / den : 0.0f;
    off = std::clamp(off, -0.5f, 0.5f);
    EdgePoint p;
    p.x = static_cast<float>(x) + off * static_cast<float>(dx);
    p.y = static_cast<float>(y) + off * static_cast<float>(dy);
    p.magnitude = m0;
    p.nx = m0 > 0.0f ? gx_[i] / m0 : 0.0f;
    p.ny = m0 > 0.0f ? gy_[i] / m0 : 0.0f;
    return p;
  }

  /// Walk from pixel `start` through unvisited edge pixels (4-neighbours first), appending to `out`.
  void walk(int start, std::vector<int>& out) noexcept {
    static constexpr int kDx[8] = {1, 0, -1, 0, 1, -1, -1, 1};
    static constexpr int kDy[8] = {0, 1, 0, -1, 1, 1, -1, -1};
    int cur = start;
    for (;;) {
      const int x = cur % w_, y = cur / w_;
      int next = -1;
      for (int k = 0; k < 8 && next < 0; ++k) {
        const int u = x + kDx[k], v = y + kDy[k];
        if (u < 0 || v < 0 || u >= w_ || v >= h_) continue;
        const std::size_t j = at(u, v);
        if (label_[j] == kEdge && index_[j] == 0) next = static_cast<int>(j);
      }
      if (next < 0) return;
      index_[static_cast<std::size_t>(next)] = 1;
      out.push_back(next);
      cur = next;
    }
  }

  [[nodiscard]] int edge_neighbours(int x, int y) const noexcept {
    int n = 0;
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        if (dx == 0 && dy == 0) continue;
        const int u = x + dx, v = y + dy;
        if (u < 0 || v < 0 || u >= w_ || v >= h_) continue;
        n += label_[at(u, v)] == kEdge ? 1 : 0;
      }
    return n;
  }

  void track(int min_points) noexcept {
    const std::size_t n = static_cast<std::size_t>(w_) * static_cast<std::size_t>(h_);
    index_.assign(n, 0);  // 1 = visited
    // Pass 0 starts at chain ends (at most one neighbour), pass 1 at anything left (loops).
    for (int pass = 0; pass < 2; ++pass) {
      for (int y = 0; y < h_; ++y) {
        for (int x = 0; x < w_; ++x) {
          const std::size_t i = at(x, y);
          if (label_[i] != kEdge || index_[i] != 0) continue;
          if (pass == 0 && edge_neighbours(x, y) > 1) continue;
          index_[i] = 1;
          walk_a_.clear();
          walk_b_.clear();
          walk(static_cast<int>(i), walk_a_);
          walk(static_cast<int>(i), walk_b_);
          const int len = 1 + static_cast<int>(walk_a_.size() + walk_b_.size());
          if (len < min_points) continue;
          EdgeChain c;
          c.begin = static_cast<int>(points_.size());
          for (auto it = walk_b_.rbegin(); it != walk_b_.rend(); ++it)
            points_.push_back(subpixel(*it % w_, *it / w_));
          points_.push_back(subpixel(x, y));
          for (const int j : walk_a_) points_.push_back(subpixel(j % w_, j / w_));
          c.end = static_cast<int>(points_.size());
          const int first = walk_b_.empty() ? static_cast<int>(i) : walk_b_.back();
          const int last = walk_a_.empty() ? static_cast<int>(i) : walk_a_.back();
          const int fx = first % w_, fy = first / w_, lx = last % w_, ly = last / w_;
          c.closed = len >= 4 && std::abs(fx - lx) <= 1 && std::abs(fy - ly) <= 1;
          chains_.push_back(c);
        }
      }
    }
  }

  int w_{0};
  int h_{0};
  std::size_t capacity_{0};
  bool fixed_{false};
  std::vector<float> gx_, gy_, mag_;
  std::vector<std::uint8_t> label_;
  std::vector<std::uint8_t> index_;
  std::vector<int> stack_;
  std::vector<EdgePoint> points_, scratch_;
  std::vector<int> walk_a_, walk_b_;
  std::vector<EdgeChain> chains_, chains_scratch_;
  std::vector<End> ends_;
  std::vector<int> favorite_, link_;
  std::vector<std::uint8_t> visited_;
};

}  // namespace trocar::vision

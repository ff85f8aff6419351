// The geode of Agustinos 2014 §III.A: the directions an instrument can take through its insertion
// point, as a subdivided icosahedron cut to a hemisphere; its triangular cells hold the particles.
// Built once (allocates); sampling and cell lookup are noexcept and allocation-free.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <vector>

#include "trocar/core/random.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::vision {

/// A hemisphere of unit directions around +z of its own frame, split into the triangles of an
/// icosahedron subdivided `level` times (20 * 4^level faces on the whole sphere; the cells kept
/// are those whose centroid has z > 0). Level 3 gives 640 cells of about 8 degrees.
template <Scalar S>
class Geode {
 public:
  using Cell = std::array<Vec3<S>, 3>;

  /// Checked construction: level in [0, 6].
  [[nodiscard]] static Result<Geode> create(int level) {
    if (level < 0 || level > 6) return fail(Errc::kInvalidArgument, "Geode: level must be in [0, 6]");
    Geode g;
    const S t = (S(1) + std::sqrt(S(5))) / S(2);
    const std::array<Vec3<S>, 12> v = {Vec3<S>(-1, t, 0),  Vec3<S>(1, t, 0),   Vec3<S>(-1, -t, 0),
                                       Vec3<S>(1, -t, 0),  Vec3<S>(0, -1, t),  Vec3<S>(0, 1, t),
                                       Vec3<S>(0, -1, -t), Vec3<S>(0, 1, -t),  Vec3<S>(t, 0, -1),
                                       Vec3<S>(t, 0, 1),   Vec3<S>(-t, 0, -1), Vec3<S>(-t, 0, 1)};
    constexpr int kFaces[20][3] = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                   {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                   {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                   {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
    std::vector<Cell> faces;
    for (const auto& f : kFaces)
      faces.push_back(Cell{v[f[0]].normalized(), v[f[1]].normalized(), v[f[2]].normalized()});
    for (int l = 0; l < level; ++l) {
      std::vector<Cell> next;
      next.reserve(faces.size() * 4);
      for (const Cell& c : faces) {
        const Vec3<S> a = (c[0] + c[1]).normalized(), b = (c[1] + c[2]).normalized(),
                      d = (c[2] + c[0]).normalized();
        next.push_back(Cell{c[0], a, d});
        next.push_back(Cell{a, c[1], b});
        next.push_back(Cell{d, b, c[2]});
        next.push_back(Cell{a, b, d});
      }
      faces.swap(next);
    }
    for (const Cell& c : faces) {
      const Vec3<S> m = (c[0] + c[1] + c[2]).normalized();
      if (m.z() > S(0)) {
        g.cells_.push_back(c);
        g.centres_.push_back(m);
      }
    }
    g.level_ = level;
    g.cell_angle_ = std::acos(std::min(S(1), g.cells_.front()[0].dot(g.cells_.front()[1])));
    return g;
  }

  [[nodiscard]] std::size_t size() const noexcept { return cells_.size(); }
  [[nodiscard]] int level() const noexcept { return level_; }
  /// Angle between two corners of a cell (rad): the cell's size.
  [[nodiscard]] S cell_angle() const noexcept { return cell_angle_; }
  [[nodiscard]] const Cell& cell(std::size_t i) const noexcept { return cells_[i]; }
  /// Unit centroid direction of cell i.
  [[nodiscard]] const Vec3<S>& centre(std::size_t i) const noexcept { return centres_[i]; }

  /// A direction drawn in a uniformly chosen cell, uniformly over the cell's flat triangle, then
  /// normalised (the geode's frame).
  [[nodiscard]] Vec3<S> sample(Rng& rng, std::size_t* cell_index = nullptr) const noexcept {
    const auto i = static_cast<std::size_t>(rng.below(cells_.size()));
    if (cell_index != nullptr) *cell_index = i;
    S a = S(rng.uniform()), b = S(rng.uniform());
    if (a + b > S(1)) {
      a = S(1) - a;
      b = S(1) - b;
    }
    const Cell& c = cells_[i];
    return (c[0] + a * (c[1] - c[0]) + b * (c[2] - c[0])).normalized();
  }

  /// The cell whose centroid is nearest to direction d (geode frame); O(size()).
  [[nodiscard]] std::size_t cell_of(const Vec3<S>& d) const noexcept {
    std::size_t best = 0;
    S best_dot = S(-2);
    for (std::size_t i = 0; i < centres_.size(); ++i) {
      const S c = centres_[i].dot(d);
      if (c > best_dot) {
        best_dot = c;
        best = i;
      }
    }
    return best;
  }

 private:
  Geode() = default;
  std::vector<Cell> cells_;
  std::vector<Vec3<S>> centres_;
  int level_{0};
  S cell_angle_{0};
};

}  // namespace trocar::vision

// RANSAC problems shared by tests/core/test_ransac.cpp and benchmarks/core: 2-D lines (total
// least squares refit) and 3-D rigid transforms (Kabsch fit, written here for the tests only; the
// library's registration lives in geometry), with seeded scenes of inliers and gross outliers.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <array>
#include <cmath>
#include <cstddef>
#include <numbers>
#include <optional>
#include <span>
#include <trocar/core/lie.hpp>
#include <trocar/core/random.hpp>
#include <trocar/core/ransac.hpp>
#include <vector>

namespace trocar::test {

// ---- 2-D lines ---------------------------------------------------------------------------------

struct Line2 {
  Eigen::Vector2d n{1, 0};  // unit normal
  double c{0};              // n . p + c = 0
};

struct LineProblem {
  using Datum = Eigen::Vector2d;
  using Model = Line2;
  static constexpr std::size_t kSampleSize = 2;

  static std::optional<Line2> through(const Datum& a, const Datum& b) {
    const Eigen::Vector2d d = b - a;
    const double len = d.norm();
    if (!(len > 1e-12)) return std::nullopt;
    Line2 l;
    l.n = Eigen::Vector2d(-d.y(), d.x()) / len;
    l.c = -l.n.dot(a);
    return l;
  }
  bool degenerate(std::span<const Datum> s) const { return (s[1] - s[0]).norm() < 1e-9; }
  std::optional<Line2> fit(std::span<const Datum> s) const { return through(s[0], s[1]); }
  double residual(const Line2& l, const Datum& p) const { return std::abs(l.n.dot(p) + l.c); }
  // Total least squares: the normal is the scatter matrix's minor axis.
  std::optional<Line2> refit(std::span<const Datum> data, std::span<const std::size_t> in,
                             const Line2&) const {
    if (in.size() < 2) return std::nullopt;
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    for (std::size_t i : in) mean += data[i];
    mean /= static_cast<double>(in.size());
    double sxx = 0, syy = 0, sxy = 0;
    for (std::size_t i : in) {
      const Eigen::Vector2d q = data[i] - mean;
      sxx += q.x() * q.x();
      syy += q.y() * q.y();
      sxy += q.x() * q.y();
    }
    const double major = 0.5 * std::atan2(2 * sxy, sxx - syy);
    Line2 l;
    l.n = Eigen::Vector2d(-std::sin(major), std::cos(major));
    l.c = -l.n.dot(mean);
    return l;
  }
};
static_assert(trocar::RansacProblem<LineProblem> && trocar::RansacRefit<LineProblem>);
static_assert(trocar::RansacDegeneracy<LineProblem>);

struct LineScene {
  Line2 truth;
  Eigen::Vector2d origin;  // point of the true line, t = 0
  Eigen::Vector2d dir;
  std::vector<Eigen::Vector2d> data;
  std::vector<double> t;  // line coordinate of each inlier
  std::size_t n_in{0};    // data[0, n_in) are inliers
};

inline LineScene make_line_scene(Rng& rng, std::size_t n, double outlier_ratio, double sigma) {
  LineScene s;
  const double phi = rng.uniform(0, std::numbers::pi);
  s.dir = Eigen::Vector2d(std::cos(phi), std::sin(phi));
  s.truth.n = Eigen::Vector2d(-s.dir.y(), s.dir.x());
  s.truth.c = rng.uniform(-0.3, 0.3);
  s.origin = -s.truth.c * s.truth.n;
  s.n_in = n - static_cast<std::size_t>(std::lround(outlier_ratio * static_cast<double>(n)));
  for (std::size_t i = 0; i < s.n_in; ++i) {
    const double t = rng.uniform(-1, 1);
    s.t.push_back(t);
    s.data.push_back(s.origin + t * s.dir + Eigen::Vector2d(rng.normal(0, sigma), rng.normal(0, sigma)));
  }
  // An outlier is a datum the model does not explain: uniform in the box, at least 6 sigma off.
  while (s.data.size() < n) {
    const Eigen::Vector2d p(rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5));
    if (std::abs(s.truth.n.dot(p) + s.truth.c) > 6 * sigma) s.data.push_back(p);
  }
  return s;
}

// ---- 3-D rigid transforms ----------------------------------------------------------------------

struct Pair3 {
  Eigen::Vector3d a{0, 0, 0};  // point in frame b
  Eigen::Vector3d b{0, 0, 0};  // the same point measured in frame a: b = T_a_b a + noise
};

// Kabsch: the rotation maximising sum b_i' . R a_i' over centred points, with the reflection fix.
template <class Indices>
std::optional<trocar::Pose3d> kabsch(std::span<const Pair3> d, const Indices& use) {
  Eigen::Vector3d ma = Eigen::Vector3d::Zero(), mb = Eigen::Vector3d::Zero();
  double count = 0;
  for (std::size_t i : use) {
    ma += d[i].a;
    mb += d[i].b;
    count += 1;
  }
  if (count < 3) return std::nullopt;
  ma /= count;
  mb /= count;
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  for (std::size_t i : use) H += (d[i].a - ma) * (d[i].b - mb).transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  if (!(svd.singularValues()(1) > 1e-12 * (svd.singularValues()(0) + 1e-300))) return std::nullopt;
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0 ? -1 : 1;
  const Eigen::Matrix3d R = svd.matrixV() * D * svd.matrixU().transpose();
  return trocar::se3::make_pose<double>(R, mb - R * ma);
}

struct RigidProblem {
  using Datum = Pair3;
  using Model = trocar::Pose3d;
  static constexpr std::size_t kSampleSize = 3;

  bool degenerate(std::span<const Pair3> s) const {
    return (s[1].a - s[0].a).cross(s[2].a - s[0].a).norm() < 1e-8;  // collinear (m^2)
  }
  std::optional<Model> fit(std::span<const Pair3> s) const {
    constexpr std::array<std::size_t, 3> all{0, 1, 2};
    return kabsch(s, all);
  }
  double residual(const Model& T, const Pair3& d) const { return (T * d.a - d.b).norm(); }
  std::optional<Model> refit(std::span<const Pair3> data, std::span<const std::size_t> in,
                             const Model&) const {
    return kabsch(data, in);
  }
};
static_assert(trocar::RansacRefit<RigidProblem> && trocar::RansacDegeneracy<RigidProblem>);

struct RigidScene {
  trocar::Pose3d T_a_b;
  std::vector<Pair3> data;
  std::size_t n_in{0};
};

inline RigidScene make_rigid_scene(Rng& rng, std::size_t n, double outlier_ratio, double sigma) {
  RigidScene s;
  trocar::Vec6<double> xi;
  for (int i = 0; i < 3; ++i) xi(i) = rng.uniform(-0.1, 0.1);
  for (int i = 3; i < 6; ++i) xi(i) = rng.uniform(-1.5, 1.5);
  s.T_a_b = trocar::se3::exp<double>(xi);
  s.n_in = n - static_cast<std::size_t>(std::lround(outlier_ratio * static_cast<double>(n)));
  for (std::size_t i = 0; i < n; ++i) {
    Pair3 p;
    p.a = Eigen::Vector3d(rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05));
    if (i < s.n_in) {
      p.b = s.T_a_b * p.a + Eigen::Vector3d(rng.normal(0, sigma), rng.normal(0, sigma), rng.normal(0, sigma));
    } else {
      do {  // a wrong correspondence, at least 8 sigma from where the truth puts it
        p.b = s.T_a_b.translation() +
              Eigen::Vector3d(rng.uniform(-0.08, 0.08), rng.uniform(-0.08, 0.08), rng.uniform(-0.08, 0.08));
      } while ((s.T_a_b * p.a - p.b).norm() < 8 * sigma);
    }
    s.data.push_back(p);
  }
  return s;
}

}  // namespace trocar::test

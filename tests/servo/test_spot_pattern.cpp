#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <array>
#include <cmath>
#include <numbers>
#include <random>
#include <trocar/geometry/spot_pattern.hpp>

namespace {

using trocar::Errc;
using trocar::Mat3;
using trocar::Vec2;
using trocar::Vec3;
namespace g = trocar::geometry;

Vec2<double> project(const Vec3<double>& p, double f, const Vec2<double>& c) {
  return Vec2<double>(f * p.x() / p.z() + c.x(), f * p.y() / p.z() + c.y());
}

// Four beams diverging symmetrically about a tool axis (opposite pairs coplanar with it, as the
// laser-pointing holder of Krupa 2003 Fig. 2) on random oblique planes, seen by a pinhole camera:
// the diagonals' intersection is the image of the axis point to rounding, in any spot order, while
// the spots' centre of mass is pixels off.
TEST(SpotPattern, DiagonalsMeetAtTheAxisPointOnObliquePlanes) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double f = 350.0;
  const Vec2<double> c(191.5, 143.5);
  double worst = 0.0, centroid_worst = 0.0;
  for (int trial = 0; trial < 200; ++trial) {
    // The tool: origin beside the camera, axis towards a point about 10 cm ahead.
    const Vec3<double> head(0.05 * u(rng), 0.03 * u(rng), 0.02 * u(rng));
    const Vec3<double> aim(0.02 * u(rng), 0.02 * u(rng), 0.1 + 0.02 * u(rng));
    const Vec3<double> z = (aim - head).normalized();
    const Vec3<double> x = z.unitOrthogonal(), y = z.cross(x);
    // An oblique plane through the aim point (up to 60 degrees from facing the camera).
    const Vec3<double> n = Vec3<double>(0.8 * u(rng), 0.8 * u(rng), -1.0).normalized();
    const auto hit = [&](const Vec3<double>& o, const Vec3<double>& d) {
      return Vec3<double>(o + d * ((aim - o).dot(n) / d.dot(n)));
    };
    const double roll = std::numbers::pi * u(rng), div = 0.06, r = 0.004;
    std::array<Vec2<double>, 4> spots{};
    Vec2<double> mean = Vec2<double>::Zero();
    for (int k = 0; k < 4; ++k) {
      const double a = roll + 0.5 * std::numbers::pi * k;
      const Vec3<double> radial = std::cos(a) * x + std::sin(a) * y;
      spots[static_cast<std::size_t>((k * 3) % 4)] =  // shuffled order
          project(hit(head + r * radial, (z + std::tan(div) * radial).normalized()), f, c);
      mean += spots[static_cast<std::size_t>((k * 3) % 4)] / 4.0;
    }
    const Vec2<double> axis = project(hit(head, z), f, c);
    auto p = g::spot_axis_point<double>(std::span<const Vec2<double>>(spots));
    ASSERT_TRUE(p) << p.error().message;
    worst = std::max(worst, (p->uv - axis).norm());
    centroid_worst = std::max(centroid_worst, (mean - axis).norm());
    EXPECT_GT(p->margin, 0.1);
  }
  EXPECT_LT(worst, 1e-6);
  EXPECT_GT(centroid_worst, 1.0);
}

TEST(SpotPattern, ErrorsForTooFewNonFiniteAndDegenerateSpots) {
  const std::array<Vec2<double>, 3> three{Vec2<double>(0, 0), Vec2<double>(1, 0), Vec2<double>(0, 1)};
  EXPECT_EQ(g::spot_axis_point<double>(std::span<const Vec2<double>>(three)).code(), Errc::kInsufficientData);
  std::array<Vec2<double>, 4> q{Vec2<double>(0, 0), Vec2<double>(10, 0), Vec2<double>(10, 10),
                                Vec2<double>(0, 10)};
  auto ok = g::spot_axis_point<double>(std::span<const Vec2<double>>(q));
  ASSERT_TRUE(ok);
  EXPECT_NEAR((ok->uv - Vec2<double>(5, 5)).norm(), 0.0, 1e-12);
  EXPECT_NEAR(ok->sine, 1.0, 1e-12);
  q[2] = Vec2<double>(NAN, 0.0);
  EXPECT_EQ(g::spot_axis_point<double>(std::span<const Vec2<double>>(q)).code(), Errc::kNotFinite);
  // Collinear spots: no quadrilateral.
  q = {Vec2<double>(0, 0), Vec2<double>(1, 0), Vec2<double>(2, 0), Vec2<double>(3, 0)};
  EXPECT_EQ(g::spot_axis_point<double>(std::span<const Vec2<double>>(q)).code(), Errc::kDegenerate);
  // A non-convex pattern (one spot inside the triangle of the others).
  q = {Vec2<double>(0, 0), Vec2<double>(10, 0), Vec2<double>(0, 10), Vec2<double>(3, 2)};
  EXPECT_EQ(g::spot_axis_point<double>(std::span<const Vec2<double>>(q)).code(), Errc::kDegenerate);
}

// One spot hidden (behind the tool, in a highlight): the three others and the last four-spot
// solution give the axis point on the complete diagonal, exactly when the wall's slant is the
// remembered one, whichever spot is hidden, in any order and after the pattern moved in the image.
TEST(SpotPattern, ThreeSpotsAndTheRememberedPatternGiveTheAxisPoint) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double f = 350.0;
  const Vec2<double> c(191.5, 143.5);
  double worst = 0.0;
  for (int trial = 0; trial < 100; ++trial) {
    const Vec3<double> head(0.05 * u(rng), 0.03 * u(rng), 0.02 * u(rng));
    const Vec3<double> aim(0.02 * u(rng), 0.02 * u(rng), 0.1 + 0.02 * u(rng));
    const Vec3<double> z = (aim - head).normalized();
    const Vec3<double> x = z.unitOrthogonal(), y = z.cross(x);
    const Vec3<double> n = Vec3<double>(0.8 * u(rng), 0.8 * u(rng), -1.0).normalized();
    const auto hit = [&](const Vec3<double>& o, const Vec3<double>& d) {
      return Vec3<double>(o + d * ((aim - o).dot(n) / d.dot(n)));
    };
    const double roll = std::numbers::pi * u(rng);
    std::array<Vec2<double>, 4> spots{};
    for (int k = 0; k < 4; ++k) {
      const double a = roll + 0.5 * std::numbers::pi * k;
      const Vec3<double> radial = std::cos(a) * x + std::sin(a) * y;
      spots[static_cast<std::size_t>(k)] =
          project(hit(head + 0.004 * radial, (z + 0.06 * radial).normalized()), f, c);
    }
    const Vec2<double> axis = project(hit(head, z), f, c);
    auto last = g::spot_axis_point<double>(std::span<const Vec2<double>>(spots));
    ASSERT_TRUE(last);
    const Vec2<double> moved(8.0 * u(rng), 8.0 * u(rng));  // the pattern moved in the image since
    for (int hidden = 0; hidden < 4; ++hidden) {
      std::array<Vec2<double>, 3> three{};
      for (int i = 0, j = 0; i < 4; ++i)
        if (i != hidden)
          three[static_cast<std::size_t>((j++ + trial) % 3)] = spots[static_cast<std::size_t>(i)] + moved;
      auto p = g::spot_axis_point_three<double>(std::span<const Vec2<double>>(three), *last);
      ASSERT_TRUE(p) << p.error().message;
      worst = std::max(worst, (p->uv - axis - moved).norm());
      EXPECT_NEAR(
          (last->q[static_cast<std::size_t>(p->hidden)] - spots[static_cast<std::size_t>(hidden)]).norm(),
          0.0, 1e-9);
      EXPECT_LT(p->residual, 1e-9);
      for (std::size_t k = 0; k < 4; ++k)  // the pattern now, the hidden spot included
        EXPECT_NEAR((p->q[k] - last->q[k] - moved).norm(), 0.0, 1e-9);
    }
  }
  EXPECT_LT(worst, 1e-6);
  // Errors: two spots, a non-finite one, and three blobs that are not the pattern.
  const std::array<Vec2<double>, 4> sq{Vec2<double>(0, 0), Vec2<double>(10, 0), Vec2<double>(10, 10),
                                       Vec2<double>(0, 10)};
  auto last = g::spot_axis_point<double>(std::span<const Vec2<double>>(sq));
  ASSERT_TRUE(last);
  const std::array<Vec2<double>, 2> two{sq[0], sq[1]};
  EXPECT_EQ(g::spot_axis_point_three<double>(std::span<const Vec2<double>>(two), *last).code(),
            Errc::kInsufficientData);
  std::array<Vec2<double>, 3> three{sq[0], sq[1], Vec2<double>(NAN, 0.0)};
  EXPECT_EQ(g::spot_axis_point_three<double>(std::span<const Vec2<double>>(three), *last).code(),
            Errc::kNotFinite);
  three = {sq[0], sq[1], Vec2<double>(30.0, 0.0)};
  EXPECT_EQ(g::spot_axis_point_three<double>(std::span<const Vec2<double>>(three), *last).code(),
            Errc::kDegenerate);
}

// Two spots hidden (one behind the tool, one lost on a highlight): the two others and the last
// four-spot solution, moved to where the loop expects it (a guess a few pixels off), give the axis
// point exactly for every pair of seen spots when the pattern only translated: on the diagonal at
// the remembered parameter for opposite spots, the remembered point moved with them for adjacent ones.
TEST(SpotPattern, TwoSpotsAndTheRememberedPatternGiveTheAxisPoint) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double f = 350.0;
  const Vec2<double> c(191.5, 143.5);
  double worst = 0.0;
  int diagonal = 0;
  for (int trial = 0; trial < 100; ++trial) {
    const Vec3<double> head(0.05 * u(rng), 0.03 * u(rng), 0.02 * u(rng));
    const Vec3<double> aim(0.02 * u(rng), 0.02 * u(rng), 0.1 + 0.02 * u(rng));
    const Vec3<double> z = (aim - head).normalized();
    const Vec3<double> x = z.unitOrthogonal(), y = z.cross(x);
    const Vec3<double> n = Vec3<double>(0.8 * u(rng), 0.8 * u(rng), -1.0).normalized();
    const auto hit = [&](const Vec3<double>& o, const Vec3<double>& d) {
      return Vec3<double>(o + d * ((aim - o).dot(n) / d.dot(n)));
    };
    const double roll = std::numbers::pi * u(rng);
    std::array<Vec2<double>, 4> spots{};
    for (int k = 0; k < 4; ++k) {
      const double a = roll + 0.5 * std::numbers::pi * k;
      const Vec3<double> radial = std::cos(a) * x + std::sin(a) * y;
      spots[static_cast<std::size_t>(k)] =
          project(hit(head + 0.004 * radial, (z + 0.06 * radial).normalized()), f, c);
    }
    const Vec2<double> axis = project(hit(head, z), f, c);
    auto last = g::spot_axis_point<double>(std::span<const Vec2<double>>(spots));
    ASSERT_TRUE(last);
    const Vec2<double> moved(8.0 * u(rng), 8.0 * u(rng));
    const Vec2<double> guess = moved + Vec2<double>(2.0 * u(rng), 2.0 * u(rng));
    for (int i = 0; i < 4; ++i)
      for (int j = i + 1; j < 4; ++j) {
        std::array<Vec2<double>, 2> two{spots[static_cast<std::size_t>(i)] + moved,
                                        spots[static_cast<std::size_t>(j)] + moved};
        if ((trial + i) % 2 == 1) std::swap(two[0], two[1]);
        auto p = g::spot_axis_point_two<double>(std::span<const Vec2<double>>(two), *last, guess);
        ASSERT_TRUE(p) << p.error().message;
        worst = std::max(worst, (p->uv - axis - moved).norm());
        EXPECT_EQ(p->diagonal, (j - i) == 2);
        if (p->diagonal) ++diagonal;
      }
  }
  EXPECT_LT(worst, 1e-6);
  EXPECT_EQ(diagonal, 200);
  // Errors: three spots, a non-finite one, two blobs farther apart than any two spots of the
  // pattern, and two blobs far from where the pattern is expected.
  const std::array<Vec2<double>, 4> sq{Vec2<double>(0, 0), Vec2<double>(10, 0), Vec2<double>(10, 10),
                                       Vec2<double>(0, 10)};
  auto last = g::spot_axis_point<double>(std::span<const Vec2<double>>(sq));
  ASSERT_TRUE(last);
  const Vec2<double> none = Vec2<double>::Zero();
  const std::array<Vec2<double>, 3> three{sq[0], sq[1], sq[2]};
  EXPECT_EQ(g::spot_axis_point_two<double>(std::span<const Vec2<double>>(three), *last, none).code(),
            Errc::kInsufficientData);
  std::array<Vec2<double>, 2> two{sq[0], Vec2<double>(NAN, 0.0)};
  EXPECT_EQ(g::spot_axis_point_two<double>(std::span<const Vec2<double>>(two), *last, none).code(),
            Errc::kNotFinite);
  two = {sq[0], Vec2<double>(30.0, 0.0)};
  EXPECT_EQ(g::spot_axis_point_two<double>(std::span<const Vec2<double>>(two), *last, none).code(),
            Errc::kDegenerate);
  two = {sq[0] + Vec2<double>(40.0, 0.0), sq[1] + Vec2<double>(40.0, 0.0)};
  EXPECT_EQ(g::spot_axis_point_two<double>(std::span<const Vec2<double>>(two), *last, none).code(),
            Errc::kDegenerate);
  // The right pair moved by the guess is found again.
  const Vec2<double> shift(40.0, 0.0);
  auto p = g::spot_axis_point_two<double>(std::span<const Vec2<double>>(two), *last, shift);
  ASSERT_TRUE(p);
  EXPECT_NEAR((p->uv - Vec2<double>(45.0, 5.0)).norm(), 0.0, 1e-12);
}

}  // namespace

// ceres::Jet through trocar's own SO(3)/SE(3) code: Scalar admits Jets, AutoDiffCostFunction
// Jacobians of pose residuals match the analytic Jacobian (-[R p]x J_l(w) for a rotated point,
// the identity for log(exp(xi))) and central differences in double, at zero, near-zero, moderate
// and near-pi rotations; a small Ceres solve recovers a pose through se3::exp. Jets also go through
// the geometry templates a cost would use: cross-ratio depth (Krupa 2003 eq. (2)), line fitting and
// line intersection.
#include <gtest/gtest.h>

#include <ceres/autodiff_cost_function.h>
#include <ceres/ceres.h>
#include <ceres/jet.h>

#include <array>
#include <cmath>
#include <complex>
#include <numbers>
#include <trocar/core/lie.hpp>
#include <trocar/core/random.hpp>
#include <trocar/core/types.hpp>
#include <trocar/geometry/cross_ratio.hpp>
#include <trocar/geometry/line.hpp>
#include <vector>

namespace {

using trocar::Mat3;
using trocar::Pose3;
using trocar::Vec2;
using trocar::Vec3;
using trocar::Vec6;
namespace so3 = trocar::so3;
namespace se3 = trocar::se3;
using Jet6 = ceres::Jet<double, 6>;

static_assert(trocar::Scalar<float> && trocar::Scalar<double> && trocar::Scalar<long double>);
static_assert(trocar::Scalar<ceres::Jet<double, 3>> && trocar::Scalar<Jet6>);
static_assert(trocar::Scalar<ceres::Jet<float, 2>>);
static_assert(!trocar::Scalar<int> && !trocar::Scalar<bool> && !trocar::Scalar<double*>);
static_assert(!trocar::Scalar<std::complex<double>>);
static_assert(!trocar::Scalar<Eigen::Vector3d>);

// r(w) = exp(w) p: the rotated point.
struct RotatedPoint {
  Eigen::Vector3d p;
  template <class T>
  bool operator()(const T* w, T* r) const {
    const Vec3<T> wv(w[0], w[1], w[2]);
    const Vec3<T> q = so3::exp<T>(wv) * p.cast<T>();
    for (int i = 0; i < 3; ++i) r[i] = q(i);
    return true;
  }
};

// r(xi) = log(T_meas^-1 exp(xi) T): the pose error of a measured pose against a perturbed one.
struct PoseError {
  trocar::Pose3d T_meas_inv;
  trocar::Pose3d T;
  template <class S>
  bool operator()(const S* xi, S* r) const {
    Vec6<S> x;
    for (int i = 0; i < 6; ++i) x(i) = xi[i];
    const Pose3<S> E = T_meas_inv.cast<S>() * se3::exp<S>(x) * T.cast<S>();
    const Vec6<S> e = se3::log<S>(E);
    for (int i = 0; i < 6; ++i) r[i] = e(i);
    return true;
  }
};

// r(xi) = log(exp(xi)) - xi, plus xi: Jacobian exactly the identity where |w| < pi.
struct LogExp {
  template <class S>
  bool operator()(const S* xi, S* r) const {
    Vec6<S> x;
    for (int i = 0; i < 6; ++i) x(i) = xi[i];
    const Vec6<S> e = se3::log<S>(se3::exp<S>(x));
    for (int i = 0; i < 6; ++i) r[i] = e(i);
    return true;
  }
};

template <int kOut, int kIn, class Functor>
Eigen::Matrix<double, kOut, kIn, Eigen::RowMajor> autodiff_jacobian(const Functor& f,
                                                                    const Eigen::Matrix<double, kIn, 1>& x,
                                                                    Eigen::Matrix<double, kOut, 1>* value) {
  ceres::AutoDiffCostFunction<Functor, kOut, kIn> cost(new Functor(f));
  Eigen::Matrix<double, kOut, kIn, Eigen::RowMajor> J;
  const double* params[] = {x.data()};
  double* jac[] = {J.data()};
  EXPECT_TRUE(cost.Evaluate(params, value->data(), jac));
  return J;
}

template <int kOut, int kIn, class Functor>
Eigen::Matrix<double, kOut, kIn> central_difference(const Functor& f, const Eigen::Matrix<double, kIn, 1>& x,
                                                    double h) {
  Eigen::Matrix<double, kOut, kIn> J;
  for (int j = 0; j < kIn; ++j) {
    Eigen::Matrix<double, kIn, 1> xp = x, xm = x;
    xp(j) += h;
    xm(j) -= h;
    Eigen::Matrix<double, kOut, 1> rp, rm;
    f(xp.data(), rp.data());
    f(xm.data(), rm.data());
    J.col(j) = (rp - rm) / (2 * h);
  }
  return J;
}

// Rotation angles that exercise every branch: exactly zero, both sides of each series threshold
// (1e-4 and 0.1), moderate, and just below pi.
const std::array<double, 9> kAngles{0.0, 1e-9, 9e-5, 1.1e-4, 0.09, 0.11, 1.3, 3.0, std::numbers::pi - 1e-3};

TEST(LieCeres, RotatedPointMatchesTheAnalyticJacobian) {
  const Eigen::Vector3d axis = Eigen::Vector3d(0.3, -0.8, 0.5).normalized();
  const Eigen::Vector3d p(0.02, -0.05, 0.11);
  for (double angle : kAngles) {
    const Eigen::Vector3d w = axis * angle;
    Eigen::Vector3d r;
    const auto J = autodiff_jacobian<3, 3>(RotatedPoint{p}, w, &r);
    const Mat3<double> R = so3::exp<double>(w);
    const Mat3<double> analytic = -trocar::skew(Vec3<double>(R * p)) * so3::left_jacobian<double>(w);
    EXPECT_LT((r - R * p).norm(), 1e-16);
    EXPECT_LT((Mat3<double>(J) - analytic).norm(), 1e-13 * p.norm()) << "angle " << angle;
  }
}

TEST(LieCeres, LogOfExpHasTheIdentityJacobian) {
  trocar::Rng rng(8);
  for (double angle : kAngles) {
    const Eigen::Vector3d axis = Eigen::Vector3d(rng.normal(), rng.normal(), rng.normal()).normalized();
    Vec6<double> xi;
    xi << rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), axis * angle;
    Vec6<double> r;
    const auto J = autodiff_jacobian<6, 6>(LogExp{}, xi, &r);
    EXPECT_LT((r - xi).norm(), 1e-12) << "angle " << angle;
    // Near pi the quaternion's w is ~5e-4, which costs ~3 digits.
    const double tol = angle > 3.1 ? 1e-9 : 1e-12;
    EXPECT_LT((Eigen::Matrix<double, 6, 6>(J) - Eigen::Matrix<double, 6, 6>::Identity()).norm(), tol)
        << "angle " << angle;
  }
}

TEST(LieCeres, PoseResidualMatchesCentralDifferences) {
  trocar::Rng rng(9);
  for (double angle : kAngles) {
    // T_meas^-1 exp(xi) T has a rotation of `angle` at xi = xi0; T is a random pose.
    Vec6<double> t;
    t << rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-1, 1),
        rng.uniform(-1, 1), rng.uniform(-1, 1);
    const trocar::Pose3d T = se3::exp<double>(t);
    Vec6<double> xi0;
    xi0 << 0.01, -0.02, 0.03, 0.2, -0.1, 0.05;
    Vec6<double> err;
    const Eigen::Vector3d axis = Eigen::Vector3d(0.6, 0.0, -0.8);
    err << 0.004, -0.003, 0.002, axis * angle;
    // E = T_meas^-1 exp(xi0) T = exp(err)  =>  T_meas = exp(xi0) T exp(err)^-1.
    const trocar::Pose3d T_meas = se3::exp<double>(xi0) * T * se3::exp<double>(err).inverse();
    const PoseError f{T_meas.inverse(), T};
    Vec6<double> r;
    const auto J = autodiff_jacobian<6, 6>(f, xi0, &r);
    EXPECT_LT((r - err).norm(), 1e-10) << "angle " << angle;
    // Central differences: truncation ~h^2 |r'''| and rounding ~1e-16 / h; h = 1e-6 gives
    // ~1e-10 in double, far inside the 1e-6 relative tolerance.
    const Eigen::Matrix<double, 6, 6> Jn = central_difference<6, 6>(f, xi0, 1e-6);
    const double scale = Jn.norm();
    EXPECT_LT((Eigen::Matrix<double, 6, 6>(J) - Jn).norm(), 1e-6 * scale) << "angle " << angle;
    EXPECT_TRUE(J.allFinite());
  }
}

// Recover T_a_b from exact point pairs with a Ceres solve that differentiates through se3::exp,
// starting from the identity: the pose error goes to rounding.
struct PointTransfer {
  Eigen::Vector3d a;  // in frame b
  Eigen::Vector3d b;  // the same point in frame a
  template <class S>
  bool operator()(const S* xi, S* r) const {
    Vec6<S> x;
    for (int i = 0; i < 6; ++i) x(i) = xi[i];
    const Vec3<S> q = se3::exp<S>(x) * a.cast<S>() - b.cast<S>();
    for (int i = 0; i < 3; ++i) r[i] = q(i);
    return true;
  }
};

TEST(LieCeres, SolvesAPoseThroughSe3Exp) {
  trocar::Rng rng(10);
  Vec6<double> truth;
  truth << 0.05, -0.02, 0.1, 0.4, -0.9, 0.3;
  const trocar::Pose3d T_a_b = se3::exp<double>(truth);
  double xi[6] = {0, 0, 0, 0, 0, 0};
  ceres::Problem problem;
  for (int i = 0; i < 20; ++i) {
    const Eigen::Vector3d a(rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1));
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<PointTransfer, 3, 6>(new PointTransfer{a, T_a_b * a}), nullptr, xi);
  }
  ceres::Solver::Options options;
  options.function_tolerance = 1e-16;
  options.parameter_tolerance = 1e-14;
  options.gradient_tolerance = 1e-16;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  EXPECT_TRUE(summary.IsSolutionUsable());
  EXPECT_LT(summary.iterations.size(), 20u);
  const Vec6<double> est = Eigen::Map<const Vec6<double>>(xi);
  EXPECT_LT((est - truth).norm(), 1e-9) << summary.BriefReport();
}

// ---- geometry -----------------------------------------------------------------------------------

namespace g = trocar::geometry;

// d0(tau) of eq. (2) through trocar's cross-ratio code; d d0 / d tau = alpha (beta - 1) / (tau - beta)^2.
struct DepthOfTau {
  template <class S>
  bool operator()(const S* tau, S* d0) const {
    const auto spacing = g::LedSpacing<S>::create(S(0.02), S(0.05));
    if (!spacing) return false;
    const auto d = g::depth_from_cross_ratio<S>(tau[0], *spacing);
    if (!d) return false;
    d0[0] = *d;
    return true;
  }
};

TEST(GeometryJets, CrossRatioDepthMatchesTheAnalyticDerivative) {
  const double alpha = 0.05, beta = 0.05 / 0.02;
  for (double tau : {1.01, 1.5, 2.4}) {
    Eigen::Matrix<double, 1, 1> x(tau), r;
    const auto J = autodiff_jacobian<1, 1>(DepthOfTau{}, x, &r);
    EXPECT_NEAR(r(0), alpha * (1 - tau) / (tau - beta), 1e-15);
    const double analytic = alpha * (beta - 1) / ((tau - beta) * (tau - beta));
    EXPECT_NEAR(J(0, 0), analytic, 1e-12 * std::abs(analytic));
  }
}

// The least-squares meeting point of a fitted line (through 4 points) and a line through 2 points.
struct FitAndIntersect {
  template <class S>
  bool operator()(const S* x, S* r) const {
    std::array<Vec2<S>, 4> pts;
    for (int i = 0; i < 4; ++i) pts[static_cast<std::size_t>(i)] = Vec2<S>(x[2 * i], x[2 * i + 1]);
    const auto fit = g::fit_line<S>(std::span<const Vec2<S>>(pts));
    const auto other = g::Line2<S>::through(Vec2<S>(x[8], x[9]), Vec2<S>(x[10], x[11]));
    if (!fit || !other) return false;
    const auto p = g::intersect<S>(fit->line, *other);
    if (!p) return false;
    r[0] = (*p)(0);
    r[1] = (*p)(1);
    r[2] = fit->rms_residual;
    return true;
  }
};

TEST(GeometryJets, LineFitAndIntersectionMatchCentralDifferences) {
  Eigen::Matrix<double, 12, 1> x;
  x << 10, 20.3, 30, 41.1, 50, 59.6, 70, 80.4,  // four noisy points near v = u + 10
      100, 0, 0, 100;                           // the line u + v = 100
  Eigen::Matrix<double, 3, 1> r;
  const auto J = autodiff_jacobian<3, 12>(FitAndIntersect{}, x, &r);
  const Eigen::Matrix<double, 3, 12> Jn = central_difference<3, 12>(FitAndIntersect{}, x, 1e-5);
  EXPECT_TRUE(J.allFinite());
  EXPECT_LT((Eigen::Matrix<double, 3, 12>(J) - Jn).norm(), 1e-6 * Jn.norm());
  EXPECT_GT(Jn.norm(), 0.1);  // the point moves with the data
}

}  // namespace

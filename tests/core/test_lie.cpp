#include <gtest/gtest.h>

#include <random>
#include <trocar/core/lie.hpp>

namespace {

using trocar::Mat3;
using trocar::Pose3d;
using trocar::Vec3;
using trocar::Vec6;
namespace so3 = trocar::so3;
namespace se3 = trocar::se3;

Vec3<double> random_rotation_vector(std::mt19937& rng, double max_angle) {
  std::normal_distribution<double> n(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, max_angle);
  Vec3<double> axis(n(rng), n(rng), n(rng));
  return axis.normalized() * u(rng);
}

Pose3d random_pose(std::mt19937& rng) {
  std::uniform_real_distribution<double> t(-0.2, 0.2);
  return se3::make_pose<double>(so3::exp<double>(random_rotation_vector(rng, 3.1)),
                                Vec3<double>(t(rng), t(rng), t(rng)));
}

TEST(Skew, CrossProductAndVee) {
  const Vec3<double> a(0.3, -1.2, 2.0), b(-0.7, 0.4, 1.1);
  EXPECT_LT((trocar::skew(a) * b - a.cross(b)).norm(), 1e-15);
  EXPECT_LT((trocar::vee(trocar::skew(a)) - a).norm(), 1e-15);
}

TEST(SO3, ExpLogRoundTripOverAllAngles) {
  std::mt19937 rng(7);
  for (int i = 0; i < 2000; ++i) {
    const Vec3<double> w = random_rotation_vector(rng, 3.14);
    const Mat3<double> R = so3::exp<double>(w);
    ASSERT_LT((R.transpose() * R - Mat3<double>::Identity()).norm(), 1e-12);
    ASSERT_NEAR(R.determinant(), 1.0, 1e-12);
    ASSERT_LT((so3::log<double>(R) - w).norm(), 1e-9) << "angle " << w.norm();
  }
  // Tiny and zero angles.
  for (double s : {0.0, 1e-12, 1e-8, 1e-5}) {
    const Vec3<double> w = Vec3<double>(1.0, -2.0, 0.5).normalized() * s;
    EXPECT_LT((so3::log<double>(so3::exp<double>(w)) - w).norm(), 1e-15 + 1e-10 * s);
  }
}

TEST(SO3, ExpMatchesAngleAxis) {
  std::mt19937 rng(11);
  for (int i = 0; i < 200; ++i) {
    const Vec3<double> w = random_rotation_vector(rng, 3.0);
    const Mat3<double> ref = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
    ASSERT_LT((so3::exp<double>(w) - ref).norm(), 1e-12);
  }
}

TEST(SO3, FloatIsAccurateToFloatPrecision) {
  const Vec3<float> w(0.4f, -0.3f, 1.2f);
  EXPECT_LT((so3::log<float>(so3::exp<float>(w)) - w).norm(), 1e-5f);
}

TEST(SE3, ExpLogRoundTrip) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 0.3);
  for (int i = 0; i < 1000; ++i) {
    Vec6<double> xi;
    xi << n(rng), n(rng), n(rng), random_rotation_vector(rng, 3.0);
    const Pose3d T = se3::exp<double>(xi);
    ASSERT_LT((se3::log<double>(T) - xi).norm(), 1e-9);
  }
}

TEST(SE3, GroupAxiomsOnRandomElements) {
  std::mt19937 rng(5);
  for (int i = 0; i < 500; ++i) {
    const Pose3d A = random_pose(rng), B = random_pose(rng), C = random_pose(rng);
    // Associativity.
    ASSERT_TRUE(((A * B) * C).matrix().isApprox((A * (B * C)).matrix(), 1e-12));
    // Identity and inverse.
    ASSERT_TRUE((A * Pose3d::Identity()).matrix().isApprox(A.matrix(), 1e-14));
    ASSERT_TRUE((A * A.inverse()).matrix().isApprox(Eigen::Matrix4d::Identity(), 1e-12));
    // Frame composition: p_a = T_a_b p_b, T_a_c = T_a_b T_b_c.
    const Pose3d T_a_b = A, T_b_c = B;
    const Vec3<double> p_c(0.1, -0.05, 0.3);
    const Vec3<double> p_a = T_a_b * (T_b_c * p_c);
    ASSERT_LT(((T_a_b * T_b_c) * p_c - p_a).norm(), 1e-14);
  }
}

TEST(SE3, AdjointTransportsTwists) {
  // exp(Ad_T xi) = T exp(xi) T^-1.
  std::mt19937 rng(9);
  for (int i = 0; i < 200; ++i) {
    const Pose3d T = random_pose(rng);
    Vec6<double> xi;
    xi << 0.1, -0.2, 0.05, random_rotation_vector(rng, 1.0);
    const Pose3d lhs = se3::exp<double>(se3::adjoint<double>(T) * xi);
    const Pose3d rhs = T * se3::exp<double>(xi) * T.inverse();
    ASSERT_TRUE(lhs.matrix().isApprox(rhs.matrix(), 1e-10));
  }
}

TEST(SO3, LeftJacobianInverse) {
  std::mt19937 rng(1);
  for (int i = 0; i < 200; ++i) {
    const Vec3<double> w = random_rotation_vector(rng, 3.0);
    ASSERT_LT(
        (so3::left_jacobian<double>(w) * so3::left_jacobian_inverse<double>(w) - Mat3<double>::Identity())
            .norm(),
        1e-10);
  }
}

}  // namespace

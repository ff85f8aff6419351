#include <gtest/gtest.h>

#include <Eigen/QR>
#include <Eigen/SVD>
#include <cmath>
#include <random>
#include <trocar/control/ibvs.hpp>
#include <trocar/core/lie.hpp>

#include "alloc_counter.hpp"

namespace {

using trocar::Errc;
using trocar::Pose3;
using trocar::Vec3;
using trocar::Vec6;
namespace c = trocar::control;

// Four points seen by a camera in normalised coordinates; the camera moves with the twist v =
// (linear, angular) in its own frame: T_world_cam <- T_world_cam exp(v dt).
using Task = c::IbvsTask<double, 8, 6>;
using F8 = Task::Features;
using L86 = Task::Interaction;

struct PointScene {
  Vec3<double> P_world[4] = {{-0.05, -0.05, 0}, {0.05, -0.05, 0}, {0.05, 0.05, 0}, {-0.05, 0.05, 0}};
  Pose3<double> T_world_cam{Pose3<double>::Identity()};

  void features(F8& s, L86& L) const {
    const Pose3<double> T_cam_world = T_world_cam.inverse();
    for (int i = 0; i < 4; ++i) {
      const Vec3<double> p = T_cam_world * P_world[i];
      const double x = p.x() / p.z(), y = p.y() / p.z(), iz = 1.0 / p.z();
      s(2 * i) = x;
      s(2 * i + 1) = y;
      L.row(2 * i) << -iz, 0, x * iz, x * y, -(1 + x * x), y;
      L.row(2 * i + 1) << 0, -iz, y * iz, 1 + y * y, -x * y, -x;
    }
  }
  void move(const Vec6<double>& v, double dt) {
    T_world_cam = T_world_cam * trocar::se3::exp<double>(Vec6<double>(v * dt));
  }
};

Pose3<double> camera_at(const Vec3<double>& eye, const Vec3<double>& rot) {
  // Looking down -z of the world at the points (z = 0) from above, rotated by `rot`.
  Pose3<double> T = Pose3<double>::Identity();
  Eigen::Matrix3d R;
  R << 1, 0, 0, 0, -1, 0, 0, 0, -1;
  T.linear() = R * trocar::so3::exp<double>(rot);
  T.translation() = eye;
  return T;
}

struct Goal {
  F8 s_star;
  L86 L_star;
};

Goal goal() {
  PointScene g;
  g.T_world_cam = camera_at(Vec3<double>(0, 0, 0.3), Vec3<double>::Zero());
  Goal out;
  g.features(out.s_star, out.L_star);
  return out;
}

double run(Task& task, PointScene& sc, int cycles, double dt, double lambda_expected, bool check_rate) {
  F8 s;
  L86 L;
  sc.features(s, L);
  const double e0 = (s - task.desired()).norm();
  double e = e0;
  for (int k = 1; k <= cycles; ++k) {
    const auto v = task.compute(s, L, k * dt);
    EXPECT_TRUE(v) << v.error().message;
    if (!v) return 1e9;
    sc.move(*v, dt);
    sc.features(s, L);
    const double en = (s - task.desired()).norm();
    // With L current and a small step the error decays as exp(-lambda t) to first order in dt.
    if (check_rate) {
      EXPECT_LT(en, e0 * std::exp(-lambda_expected * k * dt) * 1.05 + 1e-9) << k;
    }
    e = en;
  }
  return e / e0;
}

TEST(Ibvs, CurrentInteractionConvergesExponentially) {
  const Goal g = goal();
  c::IbvsConfig<double> cfg;
  cfg.gain = *c::AdaptiveGain<double>::constant(1.0);
  auto task = *Task::create(cfg);
  ASSERT_TRUE(task.set_desired(g.s_star, g.L_star));
  PointScene sc;
  sc.T_world_cam = camera_at(Vec3<double>(0.03, -0.02, 0.4), Vec3<double>(0.1, -0.1, 0.4));
  EXPECT_LT(run(task, sc, 600, 0.01, 1.0, true), 1.05 * std::exp(-6.0));
  EXPECT_EQ(task.diagnostics().rank, 6);
  EXPECT_GT(task.diagnostics().singular_values(5), 0.0);
  EXPECT_GE(task.diagnostics().singular_values(0), task.diagnostics().singular_values(5));
  EXPECT_NEAR(task.diagnostics().condition,
              task.diagnostics().singular_values(0) / task.diagnostics().singular_values(5), 1e-9);
}

TEST(Ibvs, DesiredMeanAndAdaptiveGainConverge) {
  const Goal g = goal();
  for (const auto choice : {c::InteractionChoice::kDesired, c::InteractionChoice::kMean}) {
    c::IbvsConfig<double> cfg;
    cfg.interaction = choice;
    cfg.gain = *c::AdaptiveGain<double>::create(4.0, 0.5, 30.0);
    auto task = *Task::create(cfg);
    ASSERT_TRUE(task.set_desired(g.s_star, g.L_star));
    PointScene sc;
    sc.T_world_cam = camera_at(Vec3<double>(0.02, 0.01, 0.35), Vec3<double>(0.05, 0.05, 0.3));
    EXPECT_LT(run(task, sc, 1500, 0.01, 0.0, false), 1e-3) << int(choice);
  }
  // The adaptive gain: lambda(0), lambda(inf), slope at 0.
  const auto lam = *c::AdaptiveGain<double>::create(4.0, 0.5, 30.0);
  EXPECT_DOUBLE_EQ(lam(0.0), 4.0);
  EXPECT_NEAR(lam(1e6), 0.5, 1e-12);
  EXPECT_NEAR((lam(1e-7) - lam(0.0)) / 1e-7, -30.0, 1e-4);
  EXPECT_EQ(lam.slope_at_zero(), 30.0);
  EXPECT_EQ(c::AdaptiveGain<double>::create(0.5, 4.0, 30.0).code(), Errc::kInvalidArgument);
  EXPECT_EQ(c::AdaptiveGain<double>::create(4.0, 0.5, 0.0).code(), Errc::kInvalidArgument);
  EXPECT_EQ(c::AdaptiveGain<double>::constant(0.0).code(), Errc::kInvalidArgument);
}

TEST(Ibvs, SmoothStartBeginsAtZeroAndJoinsTheLaw) {
  const Goal g = goal();
  c::IbvsConfig<double> cfg;
  cfg.smooth_start = 5.0;
  auto smooth = *Task::create(cfg);
  cfg.smooth_start = 0.0;
  auto plain = *Task::create(cfg);
  ASSERT_TRUE(smooth.set_desired(g.s_star));
  ASSERT_TRUE(plain.set_desired(g.s_star));
  PointScene sc;
  sc.T_world_cam = camera_at(Vec3<double>(0.03, -0.02, 0.4), Vec3<double>(0.1, -0.1, 0.4));
  F8 s;
  L86 L;
  sc.features(s, L);
  const auto v0 = smooth.compute(s, L, 2.0);
  ASSERT_TRUE(v0);
  EXPECT_LT(v0->norm(), 1e-15);  // v(t0) = 0: no velocity jump at the start
  // At t0 + 2 s the start term is exp(-10) of the first velocity.
  const auto vs = smooth.compute(s, L, 4.0);
  const auto vp = plain.compute(s, L, 4.0);
  ASSERT_TRUE(vs && vp);
  EXPECT_LT((*vs - *vp).norm(), 1e-4 * vp->norm());
  EXPECT_EQ(smooth.compute(s, L, 1.0).code(), Errc::kInvalidArgument);  // before the start
}

// One point (2 features) and 6 DoF: a 4-dimensional null space. A secondary velocity projected on
// it does not change the features' rate, so the main task is undisturbed.
TEST(Ibvs, SecondaryTaskStaysInTheNullSpace) {
  using T26 = c::IbvsTask<double, 2, 6>;
  c::IbvsConfig<double> cfg;
  auto task = *T26::create(cfg);
  ASSERT_TRUE(task.set_desired(T26::Features(0.01, -0.02)));
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0.0, 1.0);
  for (int i = 0; i < 50; ++i) {
    const double x = 0.2 * n(rng), y = 0.2 * n(rng), iz = 1.0 / (0.2 + std::abs(n(rng)));
    T26::Interaction L;
    L << -iz, 0, x * iz, x * y, -(1 + x * x), y, 0, -iz, y * iz, 1 + y * y, -x * y, -x;
    const T26::Features s(x, y);
    T26::Velocity q2;
    for (int k = 0; k < 6; ++k) q2(k) = n(rng);
    task.restart();
    const auto v_main = task.compute(s, L, 0.0);
    const auto v_both = task.compute(s, L, 0.0, &q2);
    ASSERT_TRUE(v_main && v_both);
    EXPECT_LT((L * (*v_both - *v_main)).norm(), 1e-12 * q2.norm() * L.norm());
    EXPECT_GT((*v_both - *v_main).norm(), 0.1 * q2.norm());  // it does move the robot
    EXPECT_EQ(task.diagnostics().rank, 2);
    const T26::Projector& P = task.null_space_projector();
    EXPECT_LT((P * P - P).norm(), 1e-10);
    EXPECT_NEAR(P.trace(), 4.0, 1e-10);
  }
}

// Four points (8 x 6, full column rank): the null space is empty, so kNullSpace leaves nothing of
// q2; kErrorNorm (the large projection operator) keeps 5 of 6 directions and leaves d|e|/dt =
// e^T L v / |e| unchanged; at the goal (e = 0) it falls back to the null-space projector.
TEST(Ibvs, ErrorNormProjectionKeepsTheErrorNormRate) {
  const Goal g = goal();
  c::IbvsConfig<double> cfg;
  auto classic = *Task::create(cfg);
  cfg.secondary = c::SecondaryProjection::kErrorNorm;
  auto large = *Task::create(cfg);
  ASSERT_TRUE(classic.set_desired(g.s_star));
  ASSERT_TRUE(large.set_desired(g.s_star));
  std::mt19937 rng(41);
  std::normal_distribution<double> n(0.0, 1.0);
  for (int trial = 0; trial < 50; ++trial) {
    PointScene sc;
    sc.T_world_cam = camera_at(Vec3<double>(0.05 * n(rng), 0.05 * n(rng), 0.35 + 0.05 * n(rng)),
                               Vec3<double>(0.1 * n(rng), 0.1 * n(rng), 0.5 * n(rng)));
    F8 s;
    L86 L;
    sc.features(s, L);
    Task::Velocity q2;
    for (int k = 0; k < 6; ++k) q2(k) = n(rng);
    const auto v0 = classic.compute(s, L, 0.0);
    const auto v1 = classic.compute(s, L, 0.0, &q2);
    const auto w0 = large.compute(s, L, 0.0);
    trocar::test::AllocationCounter counter;
    const auto w1 = large.compute(s, L, 0.0, &q2);
    EXPECT_EQ(counter.count(), 0u);
    ASSERT_TRUE(v0 && v1 && w0 && w1);
    EXPECT_LT((*v1 - *v0).norm(), 1e-12 * q2.norm());  // full rank: nothing left
    const F8 e = s - g.s_star;
    const Task::Velocity grad = L.transpose() * e;
    const Task::Velocity dv = *w1 - *w0;
    EXPECT_LT(std::abs(grad.dot(dv)), 1e-12 * grad.norm() * q2.norm());
    // dv is the orthogonal projection of q2 off grad: |dv|^2 + (grad.q2 / |grad|)^2 = |q2|^2.
    EXPECT_NEAR(dv.squaredNorm() + std::pow(grad.dot(q2) / grad.norm(), 2), q2.squaredNorm(),
                1e-12 * q2.squaredNorm());
  }
  const auto at_goal = large.compute(g.s_star, g.L_star, 0.0, nullptr);
  ASSERT_TRUE(at_goal);
  const Task::Velocity q2 = Task::Velocity::Ones();
  const auto at_goal_q2 = large.compute(g.s_star, g.L_star, 0.0, &q2);
  ASSERT_TRUE(at_goal_q2);
  EXPECT_LT(at_goal_q2->norm(), 1e-12);  // e = 0: the null-space projector, empty here
}

TEST(Ibvs, RankDeficiencyIsAnErrorUnlessDamped) {
  using T46 = c::IbvsTask<double, 4, 6>;
  // Two coincident points: 4 rows of rank 2.
  const double x = 0.1, y = -0.05, iz = 2.0;
  T46::Interaction L;
  L.row(0) << -iz, 0, x * iz, x * y, -(1 + x * x), y;
  L.row(1) << 0, -iz, y * iz, 1 + y * y, -x * y, -x;
  L.row(2) = L.row(0);
  L.row(3) = L.row(1);
  c::IbvsConfig<double> cfg;
  auto task = *T46::create(cfg);
  ASSERT_TRUE(task.set_desired(T46::Features::Zero()));
  const T46::Features s(x, y, x, y);
  EXPECT_EQ(task.compute(s, L, 0.0).code(), Errc::kSingular);
  cfg.damping = 0.05;
  auto damped = *T46::create(cfg);
  ASSERT_TRUE(damped.set_desired(T46::Features::Zero()));
  const auto v = damped.compute(s, L, 0.0);
  ASSERT_TRUE(v);
  EXPECT_EQ(damped.diagnostics().rank, 2);
  EXPECT_LT(damped.diagnostics().singular_values(3), 1e-6 * damped.diagnostics().singular_values(0));
  // The damped step still reduces the error: e_dot = -lambda L L^+ e points against e.
  EXPECT_LT((L * *v).dot(s), 0.0);
  cfg.damping = 0.0;
  cfg.required_rank = 2;
  auto rank2 = *T46::create(cfg);
  ASSERT_TRUE(rank2.set_desired(T46::Features::Zero()));
  EXPECT_TRUE(rank2.compute(s, L, 0.0));
  // kDesired with a singular L* fails at set_desired.
  cfg.required_rank = -1;
  cfg.interaction = c::InteractionChoice::kDesired;
  auto desired = *T46::create(cfg);
  EXPECT_EQ(desired.set_desired(T46::Features::Zero(), L).code(), Errc::kSingular);
}

TEST(Ibvs, BadInputAndSettings) {
  c::IbvsConfig<double> cfg;
  auto task = *Task::create(cfg);
  F8 s = F8::Zero();
  L86 L = goal().L_star;
  EXPECT_EQ(task.compute(s, L, 0.0).code(), Errc::kInvalidArgument);  // no set point
  ASSERT_TRUE(task.set_desired(goal().s_star));
  s(3) = std::nan("");
  EXPECT_EQ(task.compute(s, L, 0.0).code(), Errc::kNotFinite);
  s(3) = 0;
  L(2, 2) = INFINITY;
  EXPECT_EQ(task.compute(s, L, 0.0).code(), Errc::kNotFinite);
  L = goal().L_star;
  EXPECT_EQ(task.compute(s, L, std::nan("")).code(), Errc::kNotFinite);
  EXPECT_EQ(task.compute(s, L86::Zero(), 0.0).code(), Errc::kSingular);
  cfg.rank_tolerance = 0;
  EXPECT_EQ(Task::create(cfg).code(), Errc::kInvalidArgument);
  cfg = {};
  cfg.damping = -1;
  EXPECT_EQ(Task::create(cfg).code(), Errc::kInvalidArgument);
  cfg = {};
  cfg.required_rank = 7;
  EXPECT_EQ(Task::create(cfg).code(), Errc::kInvalidArgument);
  // The law-level bound scales v uniformly.
  cfg = {};
  cfg.max_speed = 0.01;
  auto bounded = *Task::create(cfg);
  ASSERT_TRUE(bounded.set_desired(goal().s_star));
  PointScene sc;
  sc.T_world_cam = camera_at(Vec3<double>(0.03, -0.02, 0.4), Vec3<double>(0.1, -0.1, 0.4));
  sc.features(s, L);
  const auto vb = bounded.compute(s, L, 0.0);
  const auto vf = task.compute(s, L, 0.0);
  ASSERT_TRUE(vb && vf);
  EXPECT_NEAR(vb->norm(), 0.01, 1e-12);
  EXPECT_TRUE(bounded.diagnostics().bounded);
  EXPECT_NEAR(vb->normalized().dot(vf->normalized()), 1.0, 1e-12);
}

TEST(Ibvs, OneCycleAllocatesNothing) {
  const Goal g = goal();
  c::IbvsConfig<double> cfg;
  cfg.smooth_start = 1.0;
  auto task = *Task::create(cfg);
  ASSERT_TRUE(task.set_desired(g.s_star, g.L_star));
  PointScene sc;
  sc.T_world_cam = camera_at(Vec3<double>(0.03, -0.02, 0.4), Vec3<double>(0.1, -0.1, 0.4));
  F8 s;
  L86 L;
  sc.features(s, L);
  const Task::Velocity q2 = Task::Velocity::Ones();
  trocar::test::AllocationCounter counter;
  double acc = 0;
  for (int k = 0; k < 100; ++k) acc += task.compute(s, L, 0.01 * k, &q2)->norm();
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_GT(acc, 0.0);
  // Float instantiates and agrees with double, on the same (float-rounded) input, to K R cond(L)
  // eps_float (see the float test below).
  c::IbvsConfig<float> cf;
  auto tf = *c::IbvsTask<float, 8, 6>::create(cf);
  ASSERT_TRUE(tf.set_desired(g.s_star.cast<float>()));
  auto td = *Task::create(c::IbvsConfig<double>{});
  ASSERT_TRUE(td.set_desired(g.s_star.cast<float>().cast<double>()));
  const auto vf = tf.compute(s.cast<float>(), L.cast<float>(), 0.0f);
  const auto vd = td.compute(s.cast<float>().cast<double>(), L.cast<float>().cast<double>(), 0.0);
  ASSERT_TRUE(vf && vd);
  const double cond = td.diagnostics().condition;
  // |v_f - v_d| <= lambda |L^+_f - L^+| |e|, and |L^+_f - L^+| <= K R cond eps_f |L^+|.
  const double e_norm = (s.cast<float>() - g.s_star.cast<float>()).cast<double>().norm();
  const double pinv_norm = 1.0 / td.diagnostics().singular_values(5);
  EXPECT_LT((vf->cast<double>() - *vd).norm(), 0.5 * 48 * cond * 1.19e-7 * pinv_norm * e_norm);
}

// ---- The pseudo-inverse against a reference SVD (Eigen::JacobiSVD, two-sided, on the whole L). ----

using MatX = Eigen::MatrixXd;

struct Reference {
  Eigen::VectorXd sigma;
  int rank{0};
  MatX pinv, projector;  // L^+ (truncated to the rank, or damped) and I - L^+ L on the rank
};

// The same rank rule as IbvsTask: sigma_i > tol sigma_max; damping delta on every singular value.
Reference reference(const MatX& L, double tol, double delta) {
  Eigen::JacobiSVD<MatX> svd(L, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Reference r;
  r.sigma = svd.singularValues();
  const int k = int(r.sigma.size());
  for (int i = 0; i < k; ++i)
    if (r.sigma(i) > tol * r.sigma(0)) ++r.rank;
  r.pinv = MatX::Zero(L.cols(), L.rows());
  r.projector = MatX::Identity(L.cols(), L.cols());
  for (int i = 0; i < k; ++i) {
    const double s = r.sigma(i);
    const double d = delta > 0 ? s / (s * s + delta * delta) : (i < r.rank ? 1 / s : 0.0);
    r.pinv += d * svd.matrixV().col(i) * svd.matrixU().col(i).transpose();
    if (i < r.rank) r.projector -= svd.matrixV().col(i) * svd.matrixV().col(i).transpose();
  }
  return r;
}

MatX random_orthogonal(int n, std::mt19937& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  MatX A(n, n);
  for (int i = 0; i < n * n; ++i) A.data()[i] = g(rng);
  return Eigen::HouseholderQR<MatX>(A).householderQ();
}

// U diag(sigma) V^T with random orthogonal U (m x m) and V (n x n).
MatX with_singular_values(int m, int n, const Eigen::VectorXd& sigma, std::mt19937& rng) {
  MatX S = MatX::Zero(m, n);
  for (int i = 0; i < int(sigma.size()); ++i) S(i, i) = sigma(i);
  return random_orthogonal(m, rng) * S * random_orthogonal(n, rng).transpose();
}

double rel(const MatX& a, const MatX& b) {
  return (a - b).norm() / b.norm();
}

// Compares one task's decomposition of L with the reference: L^+ and the projector to 1e-9
// relative, singular values to 1e-12 sigma_max, the same rank.
template <int M, int N>
void expect_matches_reference(c::IbvsTask<double, M, N>& task, const Eigen::Matrix<double, M, N>& L,
                              const char* what) {
  using T = c::IbvsTask<double, M, N>;
  const auto v = task.compute_from_error(T::Features::Ones(), L, 0.0);
  ASSERT_TRUE(v) << what << ": " << v.error().message;
  const Reference r = reference(L, task.config().rank_tolerance, task.config().damping);
  const auto& d = task.diagnostics();
  EXPECT_EQ(d.rank, r.rank) << what;
  EXPECT_LT(rel(task.pseudo_inverse(), r.pinv), 1e-9) << what << " cond " << r.sigma(0) / r.sigma(r.rank - 1);
  EXPECT_LT((task.null_space_projector() - r.projector).norm(), 1e-9) << what;
  for (int i = 0; i < int(r.sigma.size()); ++i)
    EXPECT_NEAR(d.singular_values(i), r.sigma(i), 1e-12 * r.sigma(0)) << what;
  EXPECT_GE(d.sweeps, 1) << what;
}

template <int M, int N>
void random_family(int seed) {
  using T = c::IbvsTask<double, M, N>;
  constexpr int k = M < N ? M : N;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  c::IbvsConfig<double> cfg;
  cfg.required_rank = 0;        // rank-deficient matrices too: compare the truncated pseudo-inverse
  auto warm = *T::create(cfg);  // one task through all of them: each matrix is a sudden change
  ASSERT_TRUE(warm.set_desired(T::Features::Zero()));
  for (int trial = 0; trial < 40; ++trial) {
    Eigen::VectorXd sigma(k);
    const int kind = trial % 4;
    for (int i = 0; i < k; ++i) {
      if (kind == 0) sigma(i) = 0.1 + std::abs(u(rng));                           // random, well conditioned
      if (kind == 1) sigma(i) = std::pow(10.0, -5.0 * i / std::max(1, k - 1));    // cond 1e5
      if (kind == 2) sigma(i) = i < k / 2 ? 1 + u(rng) * 0.5 : 0.0;               // rank k / 2
      if (kind == 3) sigma(i) = i < k - 1 ? std::pow(10.0, -2.0 * i / k) : 1e-9;  // rank k - 1
    }
    const double scale = std::pow(10.0, 2 * u(rng));
    const Eigen::Matrix<double, M, N> L = scale * with_singular_values(M, N, sigma, rng);
    // Damping on the scale of L: the rounding of a null direction (eps sigma_max) is amplified by
    // 1 / delta^2 in the damped L^+, in any SVD.
    cfg.damping = 0.03 * scale;
    auto damped = *T::create(cfg);
    ASSERT_TRUE(damped.set_desired(T::Features::Zero()));
    c::IbvsConfig<double> plain;
    plain.required_rank = 0;
    auto fresh = *T::create(plain);
    ASSERT_TRUE(fresh.set_desired(T::Features::Zero()));
    expect_matches_reference(fresh, L, "cold");
    expect_matches_reference(warm, L, "warm start from an unrelated matrix");
    expect_matches_reference(damped, L, "damped");
    const int true_rank = kind == 2 ? k / 2 : kind == 3 ? k - 1 : k;
    EXPECT_EQ(fresh.diagnostics().rank, true_rank) << kind;
    EXPECT_LE(fresh.diagnostics().sweeps, 12);
  }
}

TEST(IbvsJacobi, PseudoInverseMatchesAReferenceSvd) {
  random_family<8, 6>(11);
  random_family<6, 6>(12);
  random_family<12, 6>(13);
  random_family<4, 6>(14);  // fewer features than DoF: the Jacobi runs on L^T
  random_family<2, 6>(15);
}

// A rank-deficient L is still an error without damping (the rank check sees the true rank).
TEST(IbvsJacobi, RankDeficientInteractionIsDetected) {
  std::mt19937 rng(21);
  for (int r = 1; r < 6; ++r) {
    Eigen::VectorXd sigma = Eigen::VectorXd::Zero(6);
    for (int i = 0; i < r; ++i) sigma(i) = 1.0 / (1 + i);
    const L86 L = with_singular_values(8, 6, sigma, rng);
    auto task = *Task::create(c::IbvsConfig<double>{});
    ASSERT_TRUE(task.set_desired(F8::Zero()));
    EXPECT_EQ(task.compute(F8::Ones(), L, 0.0).code(), Errc::kSingular) << r;
    c::IbvsConfig<double> cfg;
    cfg.required_rank = r;
    auto enough = *Task::create(cfg);
    ASSERT_TRUE(enough.set_desired(F8::Zero()));
    ASSERT_TRUE(enough.compute(F8::Ones(), L, 0.0)) << r;
    EXPECT_EQ(enough.diagnostics().rank, r);
    EXPECT_LT(enough.diagnostics().singular_values(r), 1e-14);
  }
}

// A camera moving as a servo moves it (2 mrad and up to 0.3 mm per cycle, depth 0.1 to 0.5 m): the
// warm start saves sweeps over a cold start on the same matrices, the result matches the reference
// (also after 20000 cycles of accumulated rotations, and after a sudden change of L), and no cycle
// allocates.
TEST(IbvsJacobi, WarmStartAcrossASlowlyChangingSequence) {
  auto warm = *Task::create(c::IbvsConfig<double>{});
  ASSERT_TRUE(warm.set_desired(goal().s_star));
  PointScene sc;
  sc.T_world_cam = camera_at(Vec3<double>(0.03, -0.02, 0.4), Vec3<double>(0.1, -0.1, 0.4));
  Vec6<double> twist;
  twist << 0.01, -0.005, 0.01, 0.1, -0.05, 0.08;  // m/s, rad/s at 50 Hz
  F8 s;
  L86 L;
  int warm_max = 0;
  double warm_sum = 0, cold_sum = 0;
  int cold_n = 0;
  trocar::test::AllocationCounter counter;
  std::size_t allocations = 0;
  for (int k = 0; k < 20000; ++k) {
    sc.move((k / 500) % 2 == 0 ? twist : Vec6<double>(-twist), 0.02);  // back and forth
    sc.features(s, L);
    counter.reset();
    const auto v = warm.compute(s, L, 0.0);
    allocations += counter.count();
    ASSERT_TRUE(v) << k;
    if (k > 0) warm_max = std::max(warm_max, warm.diagnostics().sweeps);
    warm_sum += warm.diagnostics().sweeps;
    if (k % 97 == 0 || k == 19999) {
      expect_matches_reference(warm, L, "warm");
      auto cold = *Task::create(c::IbvsConfig<double>{});
      ASSERT_TRUE(cold.set_desired(goal().s_star));
      ASSERT_TRUE(cold.compute(s, L, 0.0));
      cold_sum += cold.diagnostics().sweeps;
      ++cold_n;
      // Both are backward stable to R eps |L|: they agree to 2 K R eps cond(L).
      EXPECT_LT(rel(warm.pseudo_inverse(), cold.pseudo_inverse()),
                96 * 2.2e-16 * cold.diagnostics().condition);
    }
  }
  EXPECT_EQ(allocations, 0u);
  // Measured: warm 3 or 4 sweeps (max 5), cold 4 to 7 (mean 5.4).
  EXPECT_LE(warm_max, 5);
  EXPECT_LT(warm_sum / 20000 + 1.5, cold_sum / cold_n);
  // A sudden change (another pose, turned by 2 rad): more sweeps, the same accuracy, then the
  // warm start settles again on the new sequence.
  sc.T_world_cam = camera_at(Vec3<double>(-0.05, 0.04, 0.25), Vec3<double>(0.3, 0.2, 2.0));
  sc.features(s, L);
  expect_matches_reference(warm, L, "sudden change");
  EXPECT_GE(warm.diagnostics().sweeps, 4);
  for (int k = 0; k < 5; ++k) {
    sc.move(twist, 0.02);
    sc.features(s, L);
    expect_matches_reference(warm, L, "after the change");
    EXPECT_LE(warm.diagnostics().sweeps, 5);
  }
}

// Float: the one-sided Jacobi works on L itself, so L^+ in float is within a small multiple of
// cond(L) eps_float of the double reference (not cond^2, as from a Gram matrix).
TEST(IbvsJacobi, FloatAccuracyScalesWithTheConditionNumber) {
  std::mt19937 rng(31);
  double worst = 0;
  for (const double cond : {10.0, 1e2, 1e3, 1e4}) {
    for (int trial = 0; trial < 20; ++trial) {
      Eigen::VectorXd sigma(6);
      for (int i = 0; i < 6; ++i) sigma(i) = std::pow(cond, -i / 5.0);
      const L86 L = with_singular_values(8, 6, sigma, rng);
      c::IbvsConfig<float> cf;
      auto tf = *c::IbvsTask<float, 8, 6>::create(cf);
      ASSERT_TRUE(tf.set_desired(Eigen::Matrix<float, 8, 1>::Zero()));
      ASSERT_TRUE(tf.compute(Eigen::Matrix<float, 8, 1>::Ones(), L.cast<float>(), 0.0f));
      const Reference r = reference(L, 1e-6, 0.0);
      const double err = rel(tf.pseudo_inverse().cast<double>(), r.pinv) / (cond * 1.19e-7);
      worst = std::max(worst, err);
      EXPECT_LT(err, 48.0) << cond;  // K R: the backward error R eps |L| over K columns (measured 9)
      EXPECT_EQ(tf.diagnostics().rank, 6);
    }
  }
  RecordProperty("worst_float_error_over_cond_eps", std::to_string(worst));
}

}  // namespace

// The endoscope holder of Agustinos 2014 §III.B-D: the 3-DoF holder's geometric model, the IBVS
// law on an image point (the instrument tip, or the intersection of two instruments' axes), the
// command modes of §III.C (direct, degraded with hysteresis, instrument by insertion point,
// intersection) and the loop over hw concepts, with the insertion points carried by eq. (1).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "trocar/calib/insertion_point.hpp"
#include "trocar/core/command.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/hw/concepts.hpp"
#include "trocar/vision/instrument_tracker.hpp"

namespace trocar::control {

/// Geometric model of a 3-DoF endoscope holder (the ViKY of Agustinos 2014 §II.B.2): the base
/// frame sits at the trocar point with z into the body; joints q = (pan about base z, tilt about
/// the panned x, insertion along the scope) in (rad, rad, m); the flange frame is the scope turned
/// by Rz(pan) Rx(tilt), at the insertion depth along its z; X = T_flange_cam is the hand-eye.
template <Scalar S = double>
struct BasicHolderModel {
  Pose3<S> X{Pose3<S>::Identity()};  ///< T_flange_cam (hand-eye, §II.B.3)

  [[nodiscard]] static Pose3<S> T_base_flange(const Vec3<S>& q) noexcept {
    const Mat3<S> R =
        (Eigen::AngleAxis<S>(q(0), Vec3<S>::UnitZ()) * Eigen::AngleAxis<S>(q(1), Vec3<S>::UnitX()))
            .toRotationMatrix();
    return se3::make_pose<S>(R, R * Vec3<S>(S(0), S(0), q(2)));
  }
  [[nodiscard]] Pose3<S> T_base_cam(const Vec3<S>& q) const noexcept { return T_base_flange(q) * X; }

  /// Camera twist (v, w) in the camera frame per unit joint rate: 6 x 3, by central differences.
  [[nodiscard]] Eigen::Matrix<S, 6, 3> camera_jacobian(const Vec3<S>& q) const noexcept {
    Eigen::Matrix<S, 6, 3> J;
    const S h = S(1e-6);
    for (int j = 0; j < 3; ++j) {
      Vec3<S> qp = q, qm = q;
      qp(j) += h;
      qm(j) -= h;
      const Pose3<S> D = T_base_cam(qm).inverse() * T_base_cam(qp);  // motion in the camera frame
      const Mat3<S> R = D.linear();
      J.template block<3, 1>(0, j) = D.translation() / (S(2) * h);
      J.template block<3, 1>(3, j) =
          Vec3<S>(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1)) / (S(4) * h);
    }
    return J;
  }
};

/// The holder model in double, as the loop uses it.
using HolderModel = BasicHolderModel<double>;

/// Interaction matrix of an image point (pixels) for the camera twist (v, w) in the camera frame,
/// at depth z (m): the classical point feature of the IBVS of Agustinos 2014 §III.B.
template <Scalar S>
[[nodiscard]] Result<Eigen::Matrix<S, 2, 6>> point_interaction(const vision::PinholeModel<S>& cam,
                                                               const Vec2<S>& uv, S z) noexcept {
  if (!uv.allFinite() || !std::isfinite(z))
    return fail(Errc::kNotFinite, "point_interaction: non-finite input");
  if (!(z > S(1e-4))) return fail(Errc::kOutOfRange, "point_interaction: depth must be positive");
  const S y = (uv.y() - cam.cy) / cam.fy;
  const S x = (uv.x() - cam.cx - cam.skew * y) / cam.fx;
  Eigen::Matrix<S, 2, 6> L;
  L << -S(1) / z, S(0), x / z, x * y, -(S(1) + x * x), y, S(0), -S(1) / z, y / z, S(1) + y * y, -x * y, -x;
  L.row(0) *= cam.fx;
  L.row(1) *= cam.fy;
  return L;
}

/// The IBVS law on holder joints: qdot = -(lambda / T) (L J)^+ (s - s*), so that a holder that
/// follows exactly shrinks the error by (1 - lambda) per cycle. With use_insertion the pseudo-
/// inverse spans the three joints (minimum norm); otherwise the two rotations only (insertion 0).
/// kSingular when L J is rank deficient.
template <Scalar S>
[[nodiscard]] Result<Vec3<S>> holder_ibvs(const Eigen::Matrix<S, 2, 6>& L, const Eigen::Matrix<S, 6, 3>& J,
                                          const Vec2<S>& error, S lambda, S period_s,
                                          bool use_insertion) noexcept {
  if (!error.allFinite() || !L.allFinite() || !J.allFinite())
    return fail(Errc::kNotFinite, "holder_ibvs: non-finite input");
  if (!(lambda > S(0) && lambda <= S(1)) || !(period_s > S(0)))
    return fail(Errc::kInvalidArgument, "holder_ibvs: lambda in (0, 1], period > 0");
  Eigen::Matrix<S, 2, 3> M = L * J;
  if (!use_insertion) M.col(2).setZero();
  const Eigen::Matrix<S, 2, 2> MMt = M * M.transpose();
  const S det = MMt.determinant();
  if (!(std::abs(det) > S(1e-12) * MMt.squaredNorm()) || !std::isfinite(det))
    return fail(Errc::kSingular, "holder_ibvs: the point's interaction with the joints is singular");
  const Vec2<S> y = MMt.inverse() * error;
  return Vec3<S>(-(lambda / period_s) * (M.transpose() * y));
}

/// The command modes of Agustinos 2014 §III.C.
enum class HolderMode : std::uint8_t {
  kDirect,        ///< follow the selected instrument's tip continuously
  kDegraded,      ///< follow it only once it leaves the central zone, until recentred
  kIntersection,  ///< follow the intersection of the first two instruments' 2-D axes
};

/// Settings of an EndoscopeHolderLoop.
struct HolderLoopConfig {
  HolderMode mode{HolderMode::kDirect};
  std::size_t selected{0};           ///< instrument (by its insertion point) followed in kDirect/kDegraded
  double lambda{0.25};               ///< gain per cycle, (0, 1] (§IV.B: 0.25)
  bool use_insertion{false};         ///< let the insertion joint take part in the law
  double zone_fraction{0.5};         ///< kDegraded: the central zone's size over the image's, (0, 1)
  double recentre_px{3.0};           ///< kDegraded: servo until |s - s*| per coordinate is below this
  double max_frame_age_s{0.25};      ///< an older frame (by the clock) stops the holder
  double min_depth_m{0.02};          ///< the feature's depth in the interaction matrix is clamped
  double max_depth_m{0.25};          ///< to this range (the monocular depth is the weak estimate)
  Vec2<double> desired{-1.0, -1.0};  ///< s*, px; negative: the image centre
};

/// Why a cycle stopped the holder (or kNone).
enum class HolderStop : std::uint8_t {
  kNone,
  kCameraFault,
  kRobotFault,
  kStaleFrame,
  kLost,
  kSingular,
  kSendFailed
};

/// What one cycle did.
struct HolderCycle {
  HolderStop stop{HolderStop::kNone};
  bool holding{false};                         ///< kDegraded: inside the zone, not servoing
  Vec2<double> feature{Vec2<double>::Zero()};  ///< s, px (when measured)
  Vec2<double> error{Vec2<double>::Zero()};    ///< s - s*, px
  Vec3<double> raw{Vec3<double>::Zero()};      ///< law output, joint rates
  Vec3<double> sent{Vec3<double>::Zero()};     ///< what the gate let through
  bool saturated{false};
  std::uint64_t frame{0};
};

/// The holder's closed loop: one cycle() per frame. The camera is a mono ProgressiveCamera on the
/// holder, the robot a 3-joint JointVelocityRobot, the clock an hw::Clock. Every command passes a
/// CommandGate made from the robot's limits. Trackers and buffers are made by create(); cycle()
/// is noexcept and allocation-free.
template <hw::ProgressiveCamera Camera, hw::JointVelocityRobot Robot, hw::Clock Clock>
requires(Robot::kJoints == 3 &&
         std::is_same_v<typename Camera::pixel_type, std::uint8_t>) class EndoscopeHolderLoop {
 public:
  using Tracker = vision::InstrumentTracker<double>;

  /// p_cam_ref: the insertion point of each instrument (1 to 4) in the camera frame at the robot's
  /// current joints (the reference pose of eq. (1)).
  [[nodiscard]] static Result<EndoscopeHolderLoop> create(Camera& camera, Robot& robot, const Clock& clock,
                                                          const HolderModel& model,
                                                          const std::vector<Vec3<double>>& p_cam_ref,
                                                          const vision::InstrumentTrackerConfig& tracker,
                                                          const HolderLoopConfig& config,
                                                          std::uint64_t seed = 1) {
    if (p_cam_ref.empty() || p_cam_ref.size() > 4)
      return fail(Errc::kInvalidArgument, "EndoscopeHolderLoop: 1 to 4 insertion points");
    for (const auto& p : p_cam_ref)
      if (!p.allFinite()) return fail(Errc::kNotFinite, "EndoscopeHolderLoop: non-finite insertion point");
    if (!model.X.matrix().allFinite())
      return fail(Errc::kNotFinite, "EndoscopeHolderLoop: non-finite hand-eye");
    if (!(config.lambda > 0.0 && config.lambda <= 1.0) ||
        !(config.zone_fraction > 0.0 && config.zone_fraction < 1.0) || !(config.recentre_px > 0.0) ||
        !(config.max_frame_age_s > 0.0) || !config.desired.allFinite() || !(config.min_depth_m > 0.0) ||
        !(config.max_depth_m > config.min_depth_m))
      return fail(Errc::kInvalidArgument, "EndoscopeHolderLoop: settings out of range");
    if (config.mode == HolderMode::kIntersection ? p_cam_ref.size() < 2 : config.selected >= p_cam_ref.size())
      return fail(Errc::kInvalidArgument,
                  "EndoscopeHolderLoop: the mode needs an instrument that is not there");
    auto gate = CommandGate<3>::create(hw::command_limits(robot.joint_limits()), robot.period_s());
    if (!gate) return gate.error();
    auto cam = vision::PinholeModel<double>::create(camera.intrinsics());
    if (!cam) return cam.error();
    EndoscopeHolderLoop loop(camera, robot, clock, model, *gate, *cam, config);
    loop.trackers_.reserve(p_cam_ref.size());
    for (std::size_t i = 0; i < p_cam_ref.size(); ++i) {
      auto t = Tracker::create(tracker, camera.intrinsics(), seed + 7919 * i);
      if (!t) return t.error();
      loop.trackers_.push_back(std::move(*t));
      (void)loop.trackers_.back().set_insertion_point(p_cam_ref[i]);
    }
    loop.p_ref_ = p_cam_ref;
    loop.q_ref_ = robot.state().position;
    loop.q_prev_ = loop.q_ref_;
    return loop;
  }

  /// One control cycle: read the robot, carry the insertion points (eq. (1)), grab, track, law,
  /// gate, send. Any fault sends a stop.
  HolderCycle cycle() noexcept {
    HolderCycle r;
    const hw::JointState<3> st = robot_->state();
    if (st.fault != hw::Fault::kNone) return send_stop(r, HolderStop::kRobotFault, StopReason::kDeviceFault);
    const Vec3<double> q = st.position;
    if (!q.allFinite()) return send_stop(r, HolderStop::kRobotFault, StopReason::kNotFinite);
    carry_insertion_points(q);
    auto frame = camera_->grab();
    if (!frame) return send_stop(r, HolderStop::kCameraFault, StopReason::kDeviceFault);
    r.frame = frame->sequence;
    if (!(clock_->now() - frame->timestamp_s <= config_.max_frame_age_s))
      return send_stop(r, HolderStop::kStaleFrame, StopReason::kTimeout);
    Vec2<double> s;
    double z = 0.0;
    if (!measure(frame->image, s, z)) return send_stop(r, HolderStop::kLost, StopReason::kFeaturesLost);
    z = std::clamp(z, config_.min_depth_m, config_.max_depth_m);
    r.feature = s;
    r.error = s - desired();
    if (config_.mode == HolderMode::kDegraded) {
      const double hx = 0.5 * config_.zone_fraction * cam_.width,
                   hy = 0.5 * config_.zone_fraction * cam_.height;
      const bool outside = std::abs(r.error.x()) > hx || std::abs(r.error.y()) > hy;
      const bool centred = r.error.cwiseAbs().maxCoeff() < config_.recentre_px;
      if (holding_ && outside) holding_ = false;
      if (!holding_ && centred) holding_ = true;
      r.holding = holding_;
    }
    Vec3<double> raw = Vec3<double>::Zero();
    if (!r.holding) {
      auto L = point_interaction<double>(cam_, s, z);
      if (!L) return send_stop(r, HolderStop::kSingular, StopReason::kSafetyCheck);
      auto v = holder_ibvs<double>(*L, model_.camera_jacobian(q), r.error, config_.lambda, robot_->period_s(),
                                   config_.use_insertion);
      if (!v) return send_stop(r, HolderStop::kSingular, StopReason::kSafetyCheck);
      raw = *v;
    }
    r.raw = raw;
    const CheckedCommand<3> c = gate_.check(raw);
    r.sent = c.velocity();
    r.saturated = c.saturated();
    if (c.is_stop()) r.stop = HolderStop::kSingular;
    if (!robot_->send(c)) r.stop = HolderStop::kSendFailed;
    return r;
  }

  [[nodiscard]] Vec2<double> desired() const noexcept {
    return config_.desired.x() < 0.0 || config_.desired.y() < 0.0
               ? Vec2<double>(0.5 * (cam_.width - 1), 0.5 * (cam_.height - 1))
               : config_.desired;
  }
  [[nodiscard]] const Tracker& tracker(std::size_t i) const noexcept { return trackers_[i]; }
  [[nodiscard]] std::size_t instruments() const noexcept { return trackers_.size(); }
  [[nodiscard]] bool found(std::size_t i) const noexcept { return found_[i]; }
  [[nodiscard]] const HolderLoopConfig& config() const noexcept { return config_; }
  /// Change the mode or the followed instrument between cycles; kInvalidArgument when impossible.
  Status set_mode(HolderMode mode, std::size_t selected) noexcept {
    if (mode == HolderMode::kIntersection ? trackers_.size() < 2 : selected >= trackers_.size())
      return fail(Errc::kInvalidArgument,
                  "EndoscopeHolderLoop: the mode needs an instrument that is not there");
    config_.mode = mode;
    config_.selected = selected;
    holding_ = true;
    return ok();
  }

 private:
  EndoscopeHolderLoop(Camera& camera, Robot& robot, const Clock& clock, const HolderModel& model,
                      const CommandGate<3>& gate, const vision::PinholeModel<double>& cam,
                      const HolderLoopConfig& config)
      : camera_(&camera),
        robot_(&robot),
        clock_(&clock),
        model_(model),
        gate_(gate),
        cam_(cam),
        config_(config) {}

  HolderCycle& send_stop(HolderCycle& r, HolderStop why, StopReason reason) noexcept {
    r.stop = why;
    const CheckedCommand<3> c = gate_.stop(reason, nullptr);
    (void)robot_->send(c);
    return r;
  }

  /// Agustinos 2014 eq. (1) for every insertion point, and the particles turned with the camera.
  void carry_insertion_points(const Vec3<double>& q) noexcept {
    const Pose3d T_new_old = model_.T_base_cam(q).inverse() * model_.T_base_cam(q_prev_);
    const Pose3d F_ref = HolderModel::T_base_flange(q_ref_), F_now = HolderModel::T_base_flange(q);
    for (std::size_t i = 0; i < trackers_.size(); ++i) {
      (void)trackers_[i].apply_camera_motion(T_new_old);
      auto p = calib::update_insertion_point<double>(model_.X, F_ref, F_now, p_ref_[i]);
      if (p) (void)trackers_[i].set_insertion_point(*p);
    }
    q_prev_ = q;
  }

  /// The feature s (px) and its depth z (m) for the mode; false when an instrument is lost or
  /// the two axes do not meet in the image.
  bool measure(ImageView<const std::uint8_t> img, Vec2<double>& s, double& z) noexcept {
    found_.fill(false);
    if (config_.mode != HolderMode::kIntersection) {
      const std::size_t i = config_.selected;
      auto e = trackers_[i].update(img);
      if (!e) return false;
      found_[i] = true;
      s = e->tip_px;
      z = e->tip.z();
      return s.allFinite() && std::isfinite(z);
    }
    auto a = trackers_[0].update(img);
    auto b = trackers_[1].update(img);
    found_[0] = a.has_value();
    found_[1] = b.has_value();
    if (!a || !b) return false;
    const Vec3<double> x = a->image.axis.l.cross(b->image.axis.l);
    if (!(std::abs(x.z()) > 1e-9 * x.norm())) return false;
    s = x.template head<2>() / x.z();
    if (!s.allFinite() || s.x() < 0.0 || s.y() < 0.0 || s.x() > cam_.width - 1.0 || s.y() > cam_.height - 1.0)
      return false;
    // Depth: the midpoint of the common perpendicular of the two 3-D axes.
    const Vec3<double>& p1 = a->insertion_point;
    const Vec3<double>& d1 = a->direction;
    const Vec3<double>& p2 = b->insertion_point;
    const Vec3<double>& d2 = b->direction;
    const double c = d1.dot(d2), den = 1.0 - c * c;
    if (!(den > 1e-9)) return false;
    const Vec3<double> w = p1 - p2;
    const double t1 = (c * d2.dot(w) - d1.dot(w)) / den, t2 = (d2.dot(w) - c * d1.dot(w)) / den;
    z = 0.5 * ((p1 + t1 * d1).z() + (p2 + t2 * d2).z());
    return std::isfinite(z);
  }

  Camera* camera_;
  Robot* robot_;
  const Clock* clock_;
  HolderModel model_;
  CommandGate<3> gate_;
  vision::PinholeModel<double> cam_;
  HolderLoopConfig config_;
  std::vector<Tracker> trackers_;
  std::vector<Vec3<double>> p_ref_;
  std::array<bool, 4> found_{};
  Vec3<double> q_ref_{Vec3<double>::Zero()};
  Vec3<double> q_prev_{Vec3<double>::Zero()};
  bool holding_{true};
};

}  // namespace trocar::control

// Simulated organ surfaces with ray casting and breathing: a plane, an ellipsoid (the abdominal
// cavity model of Krupa 2003 §IV.C) and a plane with 5 mm hills (Tamadazte 2014 §V.A phantom);
// breathing is a rigid displacement d(t) = A sin(2 pi t / T + phase) along a direction.
#pragma once

#include <cmath>
#include <numbers>
#include <optional>

#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::sim {

/// Periodic displacement of the organ: amplitude A (m, peak), period T (s), unit direction.
template <Scalar S>
struct Breathing {
  S amplitude{S(0.003)};
  S period{S(4)};
  S phase{S(0)};
  Vec3<S> direction{S(0), S(0), S(1)};

  /// Displacement of the organ at time t (s).
  [[nodiscard]] Vec3<S> displacement(S t) const noexcept {
    if (amplitude == S(0)) return Vec3<S>::Zero();
    return direction * (amplitude * std::sin(S(2) * std::numbers::pi_v<S> * t / period + phase));
  }
  /// Velocity of the displacement at time t (m/s).
  [[nodiscard]] Vec3<S> velocity(S t) const noexcept {
    if (amplitude == S(0)) return Vec3<S>::Zero();
    const S w = S(2) * std::numbers::pi_v<S> / period;
    return direction * (amplitude * w * std::cos(w * t + phase));
  }
};

/// A ray's first hit on a surface: distance along the (unit) direction, point and unit normal
/// (pointing towards the side the ray came from).
template <Scalar S>
struct RayHit {
  S t{0};
  Vec3<S> point{Vec3<S>::Zero()};
  Vec3<S> normal{Vec3<S>::UnitZ()};
};

enum class OrganShape { Plane, Ellipsoid, Hills };

/// An organ surface in the world frame, displaced over time by breathing.
template <Scalar S>
class Organ {
 public:
  /// The plane through `point` with normal `normal`.
  [[nodiscard]] static Result<Organ> plane(const Vec3<S>& point, const Vec3<S>& normal,
                                           const Breathing<S>& breathing = no_breathing()) {
    if (!(normal.norm() > S(1e-12)) || !point.allFinite() || !normal.allFinite())
      return fail(Errc::kInvalidArgument, "Organ::plane: the normal must be finite and non-zero");
    TROCAR_TRY(check(breathing));
    Organ o(OrganShape::Plane, breathing);
    o.T_world_organ_ = frame_from_normal(point, normal.normalized());
    return o;
  }

  /// An ellipsoid with centre, semi-axes (along the axes of `R_world_organ`) and orientation.
  [[nodiscard]] static Result<Organ> ellipsoid(const Vec3<S>& centre, const Vec3<S>& semi_axes,
                                               const Mat3<S>& R_world_organ = Mat3<S>::Identity(),
                                               const Breathing<S>& breathing = no_breathing()) {
    if (!(semi_axes.minCoeff() > S(0)) || !semi_axes.allFinite() || !centre.allFinite())
      return fail(Errc::kInvalidArgument, "Organ::ellipsoid: semi-axes must be positive and finite");
    TROCAR_TRY(check(breathing));
    Organ o(OrganShape::Ellipsoid, breathing);
    o.T_world_organ_ = se3::make_pose<S>(R_world_organ, centre);
    o.semi_axes_ = semi_axes;
    return o;
  }

  /// A plane with hills: height h(x, y) = H/2 (1 + sin(2 pi x / L) sin(2 pi y / L)) above the
  /// plane along its normal, so hills of height H (default 5 mm) and period L (default 20 mm).
  [[nodiscard]] static Result<Organ> hills(const Vec3<S>& point, const Vec3<S>& normal, S height = S(0.005),
                                           S wavelength = S(0.02),
                                           const Breathing<S>& breathing = no_breathing()) {
    if (!(normal.norm() > S(1e-12)) || !point.allFinite() || !normal.allFinite() || !(height > S(0)) ||
        !(wavelength > S(0)) || !std::isfinite(height) || !std::isfinite(wavelength))
      return fail(Errc::kInvalidArgument,
                  "Organ::hills: need a finite non-zero normal, height > 0 (use plane()), wavelength > 0");
    TROCAR_TRY(check(breathing));
    Organ o(OrganShape::Hills, breathing);
    o.T_world_organ_ = frame_from_normal(point, normal.normalized());
    o.hill_height_ = height;
    o.wavelength_ = wavelength;
    return o;
  }

  [[nodiscard]] OrganShape shape() const noexcept { return shape_; }
  [[nodiscard]] const Breathing<S>& breathing() const noexcept { return breathing_; }
  /// Replace the breathing motion (validated and its direction normalised, as at construction).
  Status set_breathing(const Breathing<S>& b) noexcept {
    TROCAR_TRY(check(b));
    breathing_ = normalised(b);
    return ok();
  }
  /// Organ frame at rest (no breathing): for planes and hills z is the normal.
  [[nodiscard]] const Pose3<S>& T_world_organ() const noexcept { return T_world_organ_; }
  [[nodiscard]] const Vec3<S>& semi_axes() const noexcept { return semi_axes_; }

  /// The organ frame at time t (breathing applied).
  [[nodiscard]] Pose3<S> T_world_organ(S t) const noexcept {
    Pose3<S> T = T_world_organ_;
    T.translation() += breathing_.displacement(t);
    return T;
  }

  /// First intersection (t > t_min) of the ray origin + t dir with the surface at time `time`.
  [[nodiscard]] std::optional<RayHit<S>> intersect(const Vec3<S>& origin, const Vec3<S>& dir, S time = S(0),
                                                   S t_min = S(1e-9)) const noexcept {
    const S n = dir.norm();
    if (!(n > S(0)) || !origin.allFinite() || !dir.allFinite()) return std::nullopt;
    const Pose3<S> T = T_world_organ(time);
    const Mat3<S> R = T.linear();
    const Vec3<S> o = R.transpose() * (origin - T.translation());
    const Vec3<S> d = R.transpose() * (dir / n);
    std::optional<RayHit<S>> hit;
    switch (shape_) {
      case OrganShape::Plane:
        hit = intersect_plane(o, d, t_min);
        break;
      case OrganShape::Ellipsoid:
        hit = intersect_ellipsoid(o, d, t_min);
        break;
      case OrganShape::Hills:
        hit = intersect_hills(o, d, t_min);
        break;
    }
    if (!hit) return std::nullopt;
    hit->point = T * hit->point;
    hit->normal = R * hit->normal;
    if (hit->normal.dot(dir) > S(0)) hit->normal = -hit->normal;
    return hit;
  }

  /// Height of the hills at organ-frame (x, y) (zero for a plane).
  [[nodiscard]] S height(S x, S y) const noexcept {
    if (shape_ != OrganShape::Hills) return S(0);
    const S k = S(2) * std::numbers::pi_v<S> / wavelength_;
    return S(0.5) * hill_height_ * (S(1) + std::sin(k * x) * std::sin(k * y));
  }

 private:
  Organ(OrganShape s, const Breathing<S>& b) : shape_(s), breathing_(normalised(b)) {}

  static Breathing<S> no_breathing() {
    Breathing<S> b;
    b.amplitude = S(0);
    return b;
  }
  static Breathing<S> normalised(Breathing<S> b) noexcept {
    if (b.amplitude > S(0)) b.direction.normalize();
    return b;
  }

  static Status check(const Breathing<S>& b) noexcept {
    if (!(b.period > S(0)) || !std::isfinite(b.period))
      return fail(Errc::kInvalidArgument, "Organ: breathing period must be positive and finite");
    if (!std::isfinite(b.phase) || !b.direction.allFinite())
      return fail(Errc::kInvalidArgument, "Organ: breathing phase and direction must be finite");
    if (!(b.amplitude >= S(0)) || !std::isfinite(b.amplitude))
      return fail(Errc::kInvalidArgument, "Organ: breathing amplitude must be finite and >= 0");
    if (b.amplitude > S(0) && !(b.direction.norm() > S(0)))
      return fail(Errc::kInvalidArgument, "Organ: breathing direction must be non-zero");
    return ok();
  }

  static Pose3<S> frame_from_normal(const Vec3<S>& p, const Vec3<S>& z) {
    Vec3<S> x = std::abs(z.x()) < S(0.9) ? Vec3<S>::UnitX() : Vec3<S>::UnitY();
    x = (x - z * z.dot(x)).normalized();
    Mat3<S> R;
    R.col(0) = x;
    R.col(1) = z.cross(x);
    R.col(2) = z;
    return se3::make_pose<S>(R, p);
  }

  static std::optional<RayHit<S>> intersect_plane(const Vec3<S>& o, const Vec3<S>& d, S t_min) noexcept {
    if (std::abs(d.z()) < S(1e-12)) return std::nullopt;
    const S t = -o.z() / d.z();
    if (!(t > t_min)) return std::nullopt;
    return RayHit<S>{t, o + t * d, Vec3<S>::UnitZ()};
  }

  std::optional<RayHit<S>> intersect_ellipsoid(const Vec3<S>& o, const Vec3<S>& d, S t_min) const noexcept {
    // Scale to the unit sphere: |D (o + t d)|^2 = 1 with D = diag(1 / semi-axes).
    const Vec3<S> os = o.cwiseQuotient(semi_axes_), ds = d.cwiseQuotient(semi_axes_);
    const S a = ds.squaredNorm(), b = S(2) * os.dot(ds), c = os.squaredNorm() - S(1);
    const S disc = b * b - S(4) * a * c;
    if (disc < S(0)) return std::nullopt;
    const S sq = std::sqrt(disc);
    // Numerically stable roots.
    const S q = b >= S(0) ? S(-0.5) * (b + sq) : S(-0.5) * (b - sq);
    S t0 = q / a, t1 = q != S(0) ? c / q : t0;
    if (t0 > t1) std::swap(t0, t1);
    const S t = t0 > t_min ? t0 : t1;
    if (!(t > t_min)) return std::nullopt;
    const Vec3<S> p = o + t * d;
    const Vec3<S> n = p.cwiseQuotient(semi_axes_.cwiseProduct(semi_axes_)).normalized();
    return RayHit<S>{t, p, n};
  }

  std::optional<RayHit<S>> intersect_hills(const Vec3<S>& o, const Vec3<S>& d, S t_min) const noexcept {
    // The surface lies in the slab 0 <= z <= H; march through it, then bisect the sign change.
    const S H = hill_height_;
    auto f = [&](S t) {
      const Vec3<S> p = o + t * d;
      return p.z() - height(p.x(), p.y());
    };
    S t_enter = t_min, t_exit;
    if (std::abs(d.z()) < S(1e-12)) {
      if (o.z() < S(0) || o.z() > H) return std::nullopt;
      t_exit = t_min + S(10) * wavelength_;
    } else {
      const S ta = (H - o.z()) / d.z(), tb = -o.z() / d.z();
      t_enter = std::max(t_min, std::min(ta, tb));
      t_exit = std::max(ta, tb);
      if (t_exit <= t_enter) return std::nullopt;
    }
    // At most kMaxSteps samples: a grazing ray crosses a long stretch of the slab.
    constexpr int kMaxSteps = 4096;
    const S step = std::max(wavelength_ / S(64), (t_exit - t_enter) / S(kMaxSteps));
    S t_prev = t_enter, f_prev = f(t_prev);
    if (f_prev == S(0)) return make_hills_hit(o, d, t_prev);
    for (S t = t_enter + step;; t += step) {
      const bool last = t >= t_exit;
      if (last) t = t_exit;
      const S ft = f(t);
      if ((ft <= S(0)) != (f_prev <= S(0))) {
        S lo = t_prev, hi = t;
        for (int i = 0; i < 40; ++i) {
          const S mid = S(0.5) * (lo + hi);
          if ((f(mid) <= S(0)) == (f_prev <= S(0)))
            lo = mid;
          else
            hi = mid;
        }
        return make_hills_hit(o, d, S(0.5) * (lo + hi));
      }
      if (last) break;
      t_prev = t;
      f_prev = ft;
    }
    return std::nullopt;
  }

  RayHit<S> make_hills_hit(const Vec3<S>& o, const Vec3<S>& d, S t) const noexcept {
    const Vec3<S> p = o + t * d;
    const S k = S(2) * std::numbers::pi_v<S> / wavelength_;
    const S hx = S(0.5) * hill_height_ * k * std::cos(k * p.x()) * std::sin(k * p.y());
    const S hy = S(0.5) * hill_height_ * k * std::sin(k * p.x()) * std::cos(k * p.y());
    return RayHit<S>{t, p, Vec3<S>(-hx, -hy, S(1)).normalized()};
  }

  OrganShape shape_{OrganShape::Plane};
  Breathing<S> breathing_{};
  Pose3<S> T_world_organ_{Pose3<S>::Identity()};
  Vec3<S> semi_axes_{Vec3<S>::Ones()};
  S hill_height_{S(0.005)};
  S wavelength_{S(0.02)};
};

}  // namespace trocar::sim

// RANSAC variant of the rigid (or similarity) registration of two point sets, for T_error of
// Gras 2016 §III when some pairs are wrong (misidentified grid points, a laser dot on the wrong
// circle): minimal samples of three pairs fitted by Kabsch/Umeyama, refit on all inliers.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <span>
#include <vector>

#include "trocar/core/random.hpp"
#include "trocar/core/ransac.hpp"
#include "trocar/core/result.hpp"
#include "trocar/geometry/registration.hpp"

namespace trocar::geometry {

/// The RansacProblem of p_a ≈ s R p_b + t. A datum is the index of a pair; the problem views
/// both sets and owns a weight buffer (sized at construction) that the refit uses, so that
/// ransac() allocates nothing. The residual is |p_a − (s R p_b + t)| in the sets' unit.
template <Scalar S>
class RegistrationRansacProblem {
 public:
  using Datum = std::size_t;
  using Model = Registration<S>;
  static constexpr std::size_t kSampleSize = 3;

  RegistrationRansacProblem(std::span<const Vec3<S>> p_a, std::span<const Vec3<S>> p_b, bool with_scale)
      : a_(p_a), b_(p_b), with_scale_(with_scale), weights_(p_a.size(), S(0)) {}

  /// Three pairs whose points coincide or are collinear in either set define no transform.
  [[nodiscard]] bool degenerate(std::span<const Datum> s) const noexcept {
    return flat(a_[s[0]], a_[s[1]], a_[s[2]]) || flat(b_[s[0]], b_[s[1]], b_[s[2]]);
  }
  [[nodiscard]] Result<Model> fit(std::span<const Datum> s) const noexcept {
    const std::array<Vec3<S>, 3> pa{a_[s[0]], a_[s[1]], a_[s[2]]}, pb{b_[s[0]], b_[s[1]], b_[s[2]]};
    return register_points<S>(std::span<const Vec3<S>>(pa), std::span<const Vec3<S>>(pb), with_scale_);
  }
  [[nodiscard]] double residual(const Model& m, const Datum& i) const noexcept {
    return static_cast<double>(
        (a_[i] - (m.scale * (m.T_a_b.linear() * b_[i]) + m.T_a_b.translation())).norm());
  }
  [[nodiscard]] Result<Model> refit(std::span<const Datum>, std::span<const std::size_t> inliers,
                                    const Model&) const noexcept {
    std::fill(weights_.begin(), weights_.end(), S(0));
    for (const std::size_t i : inliers) weights_[i] = S(1);
    return register_points<S>(a_, b_, with_scale_, std::span<const S>(weights_));
  }

 private:
  static bool flat(const Vec3<S>& p, const Vec3<S>& q, const Vec3<S>& r) noexcept {
    const Vec3<S> u = q - p, v = r - p;
    return !(u.cross(v).norm() > S(1e-9) * (u.squaredNorm() + v.squaredNorm()));
  }

  std::span<const Vec3<S>> a_, b_;
  bool with_scale_;
  mutable std::vector<S> weights_;
};

/// A registration fitted to the inliers of a RANSAC search, and the search's quality.
template <Scalar S>
struct RobustRegistration {
  Registration<S> registration;        ///< least squares over the inliers (rms over the inliers)
  std::vector<std::size_t> inliers;    ///< indices of the inlying pairs, increasing
  std::size_t iterations{0};           ///< samples drawn
  std::size_t required_iterations{0};  ///< the adaptive count at the end
};

/// RANSAC fit of p_a ≈ s R p_b + t (s = 1 unless with_scale): opt.threshold is the inlier distance
/// in the points' unit (m). The result is register_points over the final inliers. Errors: those of
/// ransac() and register_points(); kInvalidArgument for sets of different sizes, kNotFinite for a
/// non-finite point.
template <Scalar S>
[[nodiscard]] Result<RobustRegistration<S>> register_points_ransac(std::span<const Vec3<S>> p_a,
                                                                   std::span<const Vec3<S>> p_b,
                                                                   const RansacOptions& opt, Rng& rng,
                                                                   bool with_scale = false) {
  if (p_a.size() != p_b.size())
    return fail(Errc::kInvalidArgument, "register_points_ransac: sets of different sizes");
  for (std::size_t i = 0; i < p_a.size(); ++i)
    if (!p_a[i].allFinite() || !p_b[i].allFinite())
      return fail(Errc::kNotFinite, "register_points_ransac: non-finite point");
  const RegistrationRansacProblem<S> problem(p_a, p_b, with_scale);
  std::vector<std::size_t> index(p_a.size());
  for (std::size_t i = 0; i < index.size(); ++i) index[i] = i;
  RansacWorkspace ws;
  ws.reserve(p_a.size());
  auto r = ransac(problem, std::span<const std::size_t>(index), opt, rng, ws);
  if (!r) return r.error();
  RobustRegistration<S> out;
  out.inliers.assign(r->inliers.begin(), r->inliers.end());
  out.iterations = r->iterations;
  out.required_iterations = r->required_iterations;
  auto fit = problem.refit(index, out.inliers, r->model);
  if (!fit) return fit.error();
  out.registration = *fit;
  return out;
}

}  // namespace trocar::geometry

// Generic RANSAC (Fischler-Bolles) over a model concept: minimal samples, adaptive iteration count
// from the inlier ratio and a confidence, degenerate samples skipped and counted, optional refit on
// all inliers, quality (inliers, RMS) returned; no allocation after the workspace is sized. No paper.
#pragma once

#include <array>
#include <cmath>
#include <concepts>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <type_traits>
#include <vector>

#include "trocar/core/random.hpp"
#include "trocar/core/result.hpp"

namespace trocar {

/// What RANSAC needs of a problem P: the types `P::Datum` and `P::Model`, the minimal sample size
/// `P::kSampleSize`, `p.fit(sample)` returning something optional-like (`Result<Model>` or
/// `std::optional<Model>`) from exactly kSampleSize data, and `p.residual(model, datum)`, a
/// non-negative distance in the units of RansacOptions::threshold.
template <class P>
concept RansacProblem = requires(const P& p, std::span<const typename P::Datum> sample,
                                 const typename P::Model& m, const typename P::Datum& d) {
  typename P::Datum;
  typename P::Model;
  requires std::convertible_to<decltype(P::kSampleSize), std::size_t>;
  requires(P::kSampleSize >= 1);
  {static_cast<bool>(p.fit(sample))};
  { *p.fit(sample) } -> std::convertible_to<typename P::Model>;
  { p.residual(m, d) } -> std::convertible_to<double>;
};

/// Optional: `p.refit(data, inlier_indices, model)` fits on all inliers (optional-like result);
/// a refit is kept while it lowers the truncated quadratic cost, else the previous model stays.
template <class P>
concept RansacRefit = RansacProblem<P> &&
    requires(const P& p, std::span<const typename P::Datum> data, std::span<const std::size_t> inliers,
             const typename P::Model& m) {
  {static_cast<bool>(p.refit(data, inliers, m))};
  { *p.refit(data, inliers, m) } -> std::convertible_to<typename P::Model>;
};

/// Optional: `p.degenerate(sample)` is true for a sample that cannot define a model (coincident
/// points, collinear triples); such samples are skipped without a fit and counted.
template <class P>
concept RansacDegeneracy = RansacProblem<P> && requires(const P& p, std::span<const typename P::Datum> s) {
  { p.degenerate(s) } -> std::convertible_to<bool>;
};

/// RANSAC settings.
struct RansacOptions {
  double threshold{1.0};             ///< inlier if residual <= threshold (residual units), > 0
  double confidence{0.99};           ///< probability of drawing one all-inlier sample, in (0, 1)
  std::size_t max_iterations{1000};  ///< samples drawn at most (degenerate ones included), >= 1
  std::size_t min_iterations{1};     ///< hypotheses tested at least, <= max_iterations
  bool refit{true};                  ///< refit on all inliers when the problem can (RansacRefit)
};

/// Buffers RANSAC writes its inlier set into. Size it once with reserve(n) and reuse it: then
/// ransac() allocates nothing.
struct RansacWorkspace {
  std::vector<std::size_t> inliers;
  std::vector<std::uint8_t> mask;

  void reserve(std::size_t n) {
    inliers.reserve(n);
    mask.reserve(n);
  }
};

/// A RANSAC estimate with its quality. `inliers` and `mask` point into the workspace and stay
/// valid until it is used again.
template <class Model>
struct RansacResult {
  Model model;
  std::span<const std::size_t> inliers;  ///< indices of the inliers, increasing
  std::span<const std::uint8_t> mask;    ///< 1 for an inlier, one entry per datum
  std::size_t inlier_count{0};
  double rms{0.0};                     ///< RMS of the inliers' residuals under `model`
  std::size_t iterations{0};           ///< samples drawn (degenerate and failed ones included)
  std::size_t hypotheses{0};           ///< samples that produced a model
  std::size_t degenerate{0};           ///< samples skipped by the degeneracy test
  std::size_t failed_fits{0};          ///< samples whose fit returned no model
  std::size_t required_iterations{0};  ///< the adaptive count at the end, log(1-p)/log(1-w^s)
  bool refined{false};                 ///< the model came from the refit on all inliers
};

/// Hypotheses needed to draw one all-inlier sample of size s with probability `confidence` when
/// a fraction w of the data are inliers: ceil(log(1 - confidence) / log(1 - w^s)), capped at cap.
[[nodiscard]] inline std::size_t ransac_required_iterations(double inlier_ratio, std::size_t sample_size,
                                                            double confidence, std::size_t cap) noexcept {
  if (!(inlier_ratio > 0.0)) return cap;
  if (inlier_ratio >= 1.0) return 1;
  const double good = std::pow(inlier_ratio, static_cast<double>(sample_size));
  const double miss = std::log1p(-good);  // log(1 - w^s) < 0
  if (!(miss < 0.0)) return cap;          // w^s below double resolution
  const double n = std::ceil(std::log1p(-confidence) / miss);
  if (!(n < static_cast<double>(cap))) return cap;
  return n < 1.0 ? 1 : static_cast<std::size_t>(n);
}

namespace detail {

// Inlier count and sum of squared inlier residuals of model m.
template <class P>
std::size_t ransac_score(const P& p, const typename P::Model& m, std::span<const typename P::Datum> data,
                         double threshold, double& sum_sq) noexcept {
  std::size_t count = 0;
  double s = 0.0;
  for (const auto& d : data) {
    const double r = static_cast<double>(p.residual(m, d));
    if (r <= threshold) {  // false for NaN: a non-finite residual is never an inlier
      ++count;
      s += r * r;
    }
  }
  sum_sq = s;
  return count;
}

// The truncated quadratic (MSAC) cost: each outlier costs threshold^2.
inline double ransac_msac(std::size_t count, double sum_sq, std::size_t n, double threshold) noexcept {
  return sum_sq + static_cast<double>(n - count) * threshold * threshold;
}

template <class P>
std::size_t ransac_collect(const P& p, const typename P::Model& m, std::span<const typename P::Datum> data,
                           double threshold, RansacWorkspace& ws, double& sum_sq) noexcept {
  ws.inliers.clear();
  ws.mask.assign(data.size(), 0);
  double s = 0.0;
  for (std::size_t i = 0; i < data.size(); ++i) {
    const double r = static_cast<double>(p.residual(m, data[i]));
    if (r <= threshold) {
      ws.inliers.push_back(i);
      ws.mask[i] = 1;
      s += r * r;
    }
  }
  sum_sq = s;
  return ws.inliers.size();
}

}  // namespace detail

/// Robust fit of problem P to `data`. Each iteration draws kSampleSize distinct data, skips the
/// sample if P's degeneracy test says so, fits, and counts the data within opt.threshold; the best
/// hypothesis has the most inliers (ties: smaller sum of squared inlier residuals). The loop stops
/// once the hypotheses reach the adaptive count for the best inlier ratio so far (and
/// min_iterations), or after max_iterations samples. Then, if P has refit and opt.refit, the model
/// is refit on its inliers (up to three passes) while the MSAC cost sum min(r^2, threshold^2)
/// falls. Errors: kInvalidArgument for bad
/// options, kInsufficientData for fewer data than a sample, kNotConverged when no hypothesis had
/// kSampleSize inliers. Allocates only to grow `ws` past its capacity. Datum and Model must be
/// default-constructible and copyable without allocation, and P's functions must not throw.
template <RansacProblem P>
[[nodiscard]] Result<RansacResult<typename P::Model>> ransac(const P& problem,
                                                             std::span<const typename P::Datum> data,
                                                             const RansacOptions& opt, Rng& rng,
                                                             RansacWorkspace& ws) noexcept {
  using Model = typename P::Model;
  using Datum = typename P::Datum;
  constexpr std::size_t s = static_cast<std::size_t>(P::kSampleSize);
  static_assert(std::is_copy_constructible_v<Model>, "RANSAC keeps the best model by copy");

  if (!(opt.threshold > 0.0) || !std::isfinite(opt.threshold))
    return fail(Errc::kInvalidArgument, "ransac: threshold must be finite and > 0");
  if (!(opt.confidence > 0.0 && opt.confidence < 1.0))
    return fail(Errc::kInvalidArgument, "ransac: confidence must be in (0, 1)");
  if (opt.max_iterations == 0 || opt.min_iterations > opt.max_iterations)
    return fail(Errc::kInvalidArgument, "ransac: need 1 <= min_iterations <= max_iterations");
  if (data.size() < s) return fail(Errc::kInsufficientData, "ransac: fewer data than a minimal sample");

  std::array<std::size_t, s> idx{};
  std::array<Datum, s> sample{};
  RansacResult<Model> out{};
  bool have = false;
  std::size_t best_count = 0;
  double best_sq = std::numeric_limits<double>::infinity();
  std::size_t required = opt.max_iterations;

  while (out.iterations < opt.max_iterations &&
         (out.hypotheses < required || out.hypotheses < opt.min_iterations)) {
    ++out.iterations;
    (void)rng.sample_without_replacement(data.size(), idx);  // s <= data.size() checked above
    for (std::size_t i = 0; i < s; ++i) sample[i] = data[idx[i]];
    const std::span<const Datum> sample_view(sample);
    if constexpr (RansacDegeneracy<P>) {
      if (problem.degenerate(sample_view)) {
        ++out.degenerate;
        continue;
      }
    }
    auto fitted = problem.fit(sample_view);
    if (!fitted) {
      ++out.failed_fits;
      continue;
    }
    ++out.hypotheses;
    const Model& m = *fitted;
    double sq = 0.0;
    const std::size_t count = detail::ransac_score(problem, m, data, opt.threshold, sq);
    if (!have || count > best_count || (count == best_count && sq < best_sq)) {
      out.model = m;
      have = true;
      best_count = count;
      best_sq = sq;
      required = ransac_required_iterations(static_cast<double>(count) / static_cast<double>(data.size()), s,
                                            opt.confidence, opt.max_iterations);
    }
  }
  out.required_iterations = required;
  if (!have || best_count < s)
    return fail(Errc::kNotConverged, "ransac: no model with a minimal sample of inliers");

  double sq = 0.0;
  std::size_t count = detail::ransac_collect(problem, out.model, data, opt.threshold, ws, sq);
  if constexpr (RansacRefit<P>) {
    // Local optimisation: refit on the inliers, recollect, and repeat while the truncated
    // quadratic cost falls (the inlier count alone would reject a least-squares fit that drops
    // a datum sitting on the gate).
    for (int pass = 0; opt.refit && pass < 3; ++pass) {
      auto refit = problem.refit(data, std::span<const std::size_t>(ws.inliers), out.model);
      if (!refit) break;
      const Model candidate = *refit;
      double sq_new = 0.0;
      const std::size_t count_new = detail::ransac_score(problem, candidate, data, opt.threshold, sq_new);
      if (count_new < s || !(detail::ransac_msac(count_new, sq_new, data.size(), opt.threshold) <
                             detail::ransac_msac(count, sq, data.size(), opt.threshold)))
        break;
      out.model = candidate;
      out.refined = true;
      count = detail::ransac_collect(problem, out.model, data, opt.threshold, ws, sq);
    }
  }
  out.inlier_count = count;
  out.rms = count > 0 ? std::sqrt(sq / static_cast<double>(count)) : 0.0;
  out.inliers = std::span<const std::size_t>(ws.inliers);
  out.mask = std::span<const std::uint8_t>(ws.mask);
  return out;
}

}  // namespace trocar

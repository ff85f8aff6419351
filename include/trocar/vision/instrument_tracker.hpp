// Marker-less instrument tracking of Agustinos 2014 §III.A: CondenSation over the directions of a
// cylinder through its insertion point (particles on a geode, the insertion point jittered each
// iteration as §III.D says), scored by the gradients along its two projected borders; then the tip
// (end of the shaft) along the 2-D axis by a second, 1-D CondenSation. noexcept per frame.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "trocar/core/image.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/random.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/types.hpp"
#include "trocar/vision/geode.hpp"
#include "trocar/vision/instrument_model.hpp"

namespace trocar::vision {

namespace detail {
/// Systematic resampling (one uniform draw, then equal steps over the cumulative weights): out[i]
/// is a copy of the particle of `in` whose weight interval holds the i-th step. `cumulative` and
/// `out` are preallocated to in.size(); the weights need not be normalised.
template <class P, class S>
void systematic_resample(const std::vector<P>& in, std::vector<S>& cumulative, std::vector<P>& out,
                         Rng& rng) noexcept {
  const std::size_t n = in.size();
  S c = S(0);
  for (std::size_t i = 0; i < n; ++i) cumulative[i] = (c += in[i].weight);
  const S step = c / S(n);
  S u = S(rng.uniform()) * step;
  std::size_t j = 0;
  for (std::size_t i = 0; i < n; ++i, u += step) {
    while (j + 1 < n && cumulative[j] < u) ++j;
    out[i] = in[j];
  }
}
}  // namespace detail

/// Settings of an InstrumentTracker (SI units; pixels where named).
struct InstrumentTrackerConfig {
  double radius_m{0.0025};          ///< shaft radius (a 5 mm instrument), > 0
  double length_m{0.40};            ///< longest length of shaft past the insertion point, > 0
  int particles{1000};              ///< particles of the orientation filter, [16, 100000]
  int geode_level{3};               ///< subdivisions of the icosahedron, [0, 6] (3: 640 cells)
  int init_iterations{10};          ///< CondenSation iterations on a frame after (re)initialisation
  int iterations{2};                ///< iterations on a frame while tracking, >= 1
  double insertion_sigma_m{0.005};  ///< jitter of the insertion point per axis (§III.D: 5 mm)
  double insertion_rho{0.8};        ///< AR(1) memory of the jitter, [0, 1)
  double init_sigma_rad{0.035};     ///< diffusion of the directions on the first iteration
  double track_sigma_rad{0.015};    ///< diffusion on the first iteration of a tracked frame
  double min_sigma_rad{0.001};      ///< diffusion floor; the diffusion decays by sigma_decay
  double sigma_decay{0.7};          ///< per iteration, (0, 1]
  double ridge_ratio{5.0};          ///< diffusion within the plane of the axis and the optical
                                    ///< centre over the one across it, >= 1 (the image pins
                                    ///< that plane; the angle within it is the weak cue)
  double reseed_fraction{0.05};     ///< particles redrawn on the whole geode each iteration, [0, 1)
  double gradient_scale{10.0};      ///< grey levels per pixel at which a border's evidence is 1/2
  double background_evidence{0.2};  ///< evidence per sample a border must beat, (0, 1)
  double edge_offset_px{2.0};       ///< a border is a peak of the gradient: compared at -+ this, [1, 8]
  double temperature{0.08};         ///< likelihood temperature, as a fraction of the best score
  double sample_step_px{4.0};       ///< spacing of the samples along the borders, [0.5, 16]
  double view_depth_m{0.10};        ///< the geode's pole points from the insertion point to the
                                    ///< optical axis at this depth
  double min_shaft_px{40.0};        ///< visible shaft shorter than this: not found
  double min_confidence{0.2};       ///< mean border evidence below this: not found
  double min_score_px{8.0};         ///< best prefix score (px of perfect border) below this: not found
  int tip_particles{200};           ///< particles of the 1-D tip filter, [8, 10000]
  int tip_iterations{6};            ///< its iterations per frame, >= 1
  double tip_sigma_px{3.0};         ///< its diffusion, px
};

/// What the tracker found on one frame (camera frame, metres; pixels).
template <Scalar S>
struct InstrumentEstimate {
  Vec3<S> insertion_point{Vec3<S>::Zero()};  ///< the insertion point as jittered by the best particles
  Vec3<S> direction{Vec3<S>::UnitZ()};       ///< unit axis direction, into the body
  CylinderImage<S> image{};                  ///< 2-D axis (entry to exit) and the two borders
  Vec2<S> tip_px{Vec2<S>::Zero()};           ///< end of the shaft on the 2-D axis
  Vec3<S> tip{Vec3<S>::Zero()};              ///< the same point on the 3-D axis
  S tip_depth_m{0};                          ///< insertion point to tip along the axis
  bool tip_in_view{true};                    ///< false when the shaft runs out of the image
  S confidence{0};                           ///< mean border evidence over the visible shaft, [0, 1)
  S shaft_px{0};                             ///< visible shaft length, px
  S spread_rad{0};                           ///< weighted RMS angle of the particles to the estimate
  std::size_t cell{0};                       ///< geode cell of the estimate
};

/// CondenSation instrument tracker for one instrument. create() allocates every buffer; update()
/// is noexcept and allocation-free. Not thread-safe.
template <Scalar S = double>
class InstrumentTracker {
 public:
  using Estimate = InstrumentEstimate<S>;

  /// Checked construction: every setting in its range, undistorted intrinsics.
  [[nodiscard]] static Result<InstrumentTracker> create(const InstrumentTrackerConfig& c,
                                                        const hw::Intrinsics<double>& k,
                                                        std::uint64_t seed = 1) {
    if (!(c.radius_m > 0.0) || !(c.length_m > 0.0) || !std::isfinite(c.radius_m) ||
        !std::isfinite(c.length_m))
      return fail(Errc::kInvalidArgument, "InstrumentTracker: radius and length must be positive");
    if (c.particles < 16 || c.particles > 100000 || c.tip_particles < 8 || c.tip_particles > 10000)
      return fail(Errc::kInvalidArgument, "InstrumentTracker: particle counts out of range");
    if (c.iterations < 1 || c.init_iterations < 1 || c.tip_iterations < 1)
      return fail(Errc::kInvalidArgument, "InstrumentTracker: iterations must be >= 1");
    if (!(c.insertion_sigma_m >= 0.0) || !(c.insertion_rho >= 0.0 && c.insertion_rho < 1.0) ||
        !(c.init_sigma_rad > 0.0) || !(c.track_sigma_rad > 0.0) || !(c.min_sigma_rad > 0.0) ||
        !(c.sigma_decay > 0.0 && c.sigma_decay <= 1.0) || !(c.ridge_ratio >= 1.0) ||
        !(c.reseed_fraction >= 0.0 && c.reseed_fraction < 1.0))
      return fail(Errc::kInvalidArgument, "InstrumentTracker: diffusion settings out of range");
    if (!(c.gradient_scale > 0.0) || !(c.background_evidence > 0.0 && c.background_evidence < 1.0) ||
        !(c.temperature > 0.0) || !(c.edge_offset_px >= 1.0 && c.edge_offset_px <= 8.0) ||
        !(c.sample_step_px >= 0.5 && c.sample_step_px <= 16.0) || !(c.view_depth_m > 0.0) ||
        !(c.tip_sigma_px > 0.0) || !std::isfinite(c.min_shaft_px) || !std::isfinite(c.min_confidence) ||
        !std::isfinite(c.min_score_px))
      return fail(Errc::kInvalidArgument, "InstrumentTracker: scoring settings out of range");
    auto cam = PinholeModel<S>::create(k);
    if (!cam) return cam.error();
    auto geode = Geode<S>::create(c.geode_level);
    if (!geode) return geode.error();
    InstrumentTracker t(c, *cam, std::move(*geode), seed);
    return t;
  }

  /// The insertion point in the camera frame (m); resets the filter when it moves by more than
  /// 3 jitter sigmas without a camera motion having been applied. kNotFinite for NaN.
  Status set_insertion_point(const Vec3<S>& p_cam) noexcept {
    if (!p_cam.allFinite()) return fail(Errc::kNotFinite, "InstrumentTracker: non-finite insertion point");
    insertion_ = p_cam;
    has_insertion_ = true;
    return ok();
  }
  [[nodiscard]] const Vec3<S>& insertion_point() const noexcept { return insertion_; }

  /// The camera moved: T_new_old maps old camera coordinates into the new ones. Moves the
  /// insertion point (Agustinos 2014 eq. (1) in the camera frame) and turns every particle with it.
  Status apply_camera_motion(const Pose3<S>& T_new_old) noexcept {
    if (!T_new_old.matrix().allFinite())
      return fail(Errc::kNotFinite, "InstrumentTracker: non-finite motion");
    const Mat3<S> R = T_new_old.linear();
    insertion_ = T_new_old * insertion_;
    for (Particle& p : particles_) {
      p.d = (R * p.d).normalized();
      p.offset = R * p.offset;
    }
    estimate_.direction = (R * estimate_.direction).normalized();
    return ok();
  }

  /// Start afresh on the next frame (particles drawn over the whole geode).
  void reset() noexcept { tracking_ = tip_tracking_ = false; }
  [[nodiscard]] bool tracking() const noexcept { return tracking_; }

  /// Process one grey frame (the camera's size). kNotVisible ("not found") when no instrument
  /// through the insertion point is seen; kInvalidArgument for a wrong size or no insertion point.
  Result<Estimate> update(ImageView<const std::uint8_t> img) noexcept {
    if (!has_insertion_) return fail(Errc::kInvalidArgument, "InstrumentTracker: no insertion point set");
    if (img.width() != cam_.width || img.height() != cam_.height)
      return fail(Errc::kInvalidArgument, "InstrumentTracker: the frame is not the camera's size");
    img_ = img;
    compute_gradients();
    orient_geode();
    const bool fresh = !tracking_;
    const int iterations = fresh ? config_.init_iterations : config_.iterations;
    S sigma = S(fresh ? config_.init_sigma_rad : config_.track_sigma_rad);
    if (fresh) {
      for (Particle& p : particles_) draw(p);
    }
    for (int it = 0; it < iterations; ++it) {
      if (!(fresh && it == 0)) {
        resample();
        diffuse(sigma);
        sigma = std::max(S(config_.min_sigma_rad), sigma * S(config_.sigma_decay));
      }
      measure();
    }
    const bool found = estimate();
    last_confidence_ = estimate_.confidence;
    if (!found) {
      tracking_ = false;
      tip_tracking_ = false;
      return fail(Errc::kNotVisible, "InstrumentTracker: instrument not found");
    }
    find_tip(fresh);
    tracking_ = true;
    return estimate_;
  }

  /// The last estimate (valid after an update() that found the instrument).
  [[nodiscard]] const Estimate& last() const noexcept { return estimate_; }
  /// Confidence of the last frame's best hypothesis, found or not.
  [[nodiscard]] S last_confidence() const noexcept { return last_confidence_; }
  [[nodiscard]] const InstrumentTrackerConfig& config() const noexcept { return config_; }
  [[nodiscard]] const PinholeModel<S>& camera() const noexcept { return cam_; }
  [[nodiscard]] const Geode<S>& geode() const noexcept { return geode_; }

  /// Likelihood of the shaft ending s px from the 2-D axis' entry point, on the last frame's axis
  /// (exposed for tests and studies).
  [[nodiscard]] S tip_score(S s) const noexcept { return tip_likelihood(s); }
  /// The grey profile along the last axis (1 px steps from the entry point).
  [[nodiscard]] const std::vector<S>& tip_profile() const noexcept { return profile_; }

  /// Score of one hypothesis (insertion point p, unit direction d) on the frame of the last
  /// update(): the best prefix sum of the border evidence minus background_evidence, px. Exposed
  /// for tests and studies; fills the visible shaft length and mean evidence when asked.
  [[nodiscard]] S score(const Vec3<S>& p, const Vec3<S>& d, S* shaft_px = nullptr, S* evidence = nullptr,
                        CylinderImage<S>* ci_out = nullptr) const noexcept {
    auto ci = project_cylinder<S>(cam_, p, d, S(config_.radius_m), S(config_.length_m), true);
    if (!ci) return S(0);
    if (ci_out != nullptr) *ci_out = *ci;
    const S h = S(config_.sample_step_px);
    const int n = std::min(max_samples_, static_cast<int>(ci->length() / h));
    const S c0 = S(config_.background_evidence);
    S sum = S(0), best = S(0), ev_sum = S(0), best_ev = S(0);
    int best_k = 0;
    for (int i = 0; i < n; ++i) {
      const Vec2<S> q = ci->entry + (S(i) * h) * ci->direction;
      const S e0 = border_evidence(ci->border[0], q);
      const S e1 = border_evidence(ci->border[1], q);
      const S e = std::sqrt(e0 * e1);
      sum += e - c0;
      ev_sum += e;
      if (sum > best) {
        best = sum;
        best_k = i + 1;
        best_ev = ev_sum;
      }
    }
    if (shaft_px != nullptr) *shaft_px = S(best_k) * h;
    if (evidence != nullptr) *evidence = best_k > 0 ? best_ev / S(best_k) : S(0);
    return best * h;
  }

 private:
  struct Particle {
    Vec3<S> d{Vec3<S>::UnitZ()};
    Vec3<S> offset{Vec3<S>::Zero()};
    S score{0};
    S weight{0};
  };
  struct TipParticle {
    S s{0};
    S weight{0};
  };

  InstrumentTracker(const InstrumentTrackerConfig& c, const PinholeModel<S>& cam, Geode<S> geode,
                    std::uint64_t seed)
      : config_(c), cam_(cam), geode_(std::move(geode)), rng_(seed) {
    const auto n = static_cast<std::size_t>(c.particles);
    particles_.resize(n);
    next_.resize(n);
    cumulative_.resize(n);
    tips_.resize(static_cast<std::size_t>(c.tip_particles));
    tips_next_.resize(tips_.size());
    tip_cumulative_.resize(tips_.size());
    gx_.resize(cam.width, cam.height, 0.0f);
    gy_.resize(cam.width, cam.height, 0.0f);
    max_samples_ = 2 * (cam.width + cam.height);
    profile_.resize(static_cast<std::size_t>(max_samples_) + 1);
    prefix_.resize(profile_.size() + 1);
    prefix2_.resize(profile_.size() + 1);
  }

  // ---- image evidence --------------------------------------------------------------------------

  void compute_gradients() noexcept {
    const int w = img_.width(), h = img_.height();
    for (int y = 0; y < h; ++y) {
      float* ox = gx_.view().row(y);
      float* oy = gy_.view().row(y);
      if (y == 0 || y == h - 1) {
        for (int x = 0; x < w; ++x) ox[x] = oy[x] = 0.0f;
        continue;
      }
      const std::uint8_t* a = img_.row(y - 1);
      const std::uint8_t* b = img_.row(y);
      const std::uint8_t* c = img_.row(y + 1);
      ox[0] = oy[0] = ox[w - 1] = oy[w - 1] = 0.0f;
      for (int x = 1; x < w - 1; ++x) {
        const int sx = (a[x + 1] + 2 * b[x + 1] + c[x + 1]) - (a[x - 1] + 2 * b[x - 1] + c[x - 1]);
        const int sy = (c[x - 1] + 2 * c[x] + c[x + 1]) - (a[x - 1] + 2 * a[x] + a[x + 1]);
        ox[x] = 0.125f * static_cast<float>(sx);
        oy[x] = 0.125f * static_cast<float>(sy);
      }
    }
  }

  /// Bilinear gradient at (x, y); false outside the image.
  bool gradient(S x, S y, S& gx, S& gy) const noexcept {
    if (!(x >= S(0) && y >= S(0) && x < S(cam_.width - 1) && y < S(cam_.height - 1))) return false;
    const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
    const S fx = x - S(x0), fy = y - S(y0);
    const float* ax = gx_.view().row(y0) + x0;
    const float* bx = gx_.view().row(y0 + 1) + x0;
    const float* ay = gy_.view().row(y0) + x0;
    const float* by = gy_.view().row(y0 + 1) + x0;
    const S w00 = (S(1) - fx) * (S(1) - fy), w10 = fx * (S(1) - fy), w01 = (S(1) - fx) * fy, w11 = fx * fy;
    gx = w00 * S(ax[0]) + w10 * S(ax[1]) + w01 * S(bx[0]) + w11 * S(bx[1]);
    gy = w00 * S(ay[0]) + w10 * S(ay[1]) + w01 * S(by[0]) + w11 * S(by[1]);
    return true;
  }

  /// Gradient of the nearest pixel; false outside the image.
  bool nearest_gradient(S x, S y, S& gx, S& gy) const noexcept {
    const int xi = static_cast<int>(std::lround(x)), yi = static_cast<int>(std::lround(y));
    if (xi < 0 || yi < 0 || xi >= cam_.width || yi >= cam_.height) return false;
    gx = S(gx_.view().row(yi)[xi]);
    gy = S(gy_.view().row(yi)[xi]);
    return true;
  }

  /// Bilinear grey level at (x, y) (clamped to the image).
  [[nodiscard]] S grey(S x, S y) const noexcept {
    x = std::clamp(x, S(0), S(cam_.width - 1) - S(1e-3));
    y = std::clamp(y, S(0), S(cam_.height - 1) - S(1e-3));
    const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
    const S fx = x - S(x0), fy = y - S(y0);
    const std::uint8_t* a = img_.row(y0) + x0;
    const std::uint8_t* b = img_.row(y0 + 1) + x0;
    return (S(1) - fy) * ((S(1) - fx) * S(a[0]) + fx * S(a[1])) + fy * ((S(1) - fx) * S(b[0]) + fx * S(b[1]));
  }

  /// Evidence in [0, 1) that `line` is an edge at the foot f of q: the gradient across the line at
  /// f less the mean of the same-signed part of it at f -+ edge_offset_px along the normal (a
  /// smooth shading ramp scores nothing, a step does), saturated at gradient_scale, times the square of the
  /// gradient's alignment with the normal.
  [[nodiscard]] S border_evidence(const ImageLine<S>& line, const Vec2<S>& q) const noexcept {
    const Vec2<S> f = line.foot(q);
    const Vec2<S> n = line.normal() * S(config_.edge_offset_px);
    S gx, gy, ax, ay, bx, by;
    if (!gradient(f.x(), f.y(), gx, gy) || !nearest_gradient(f.x() - n.x(), f.y() - n.y(), ax, ay) ||
        !nearest_gradient(f.x() + n.x(), f.y() + n.y(), bx, by))
      return S(0);
    const S g0 = gx * line.l.x() + gy * line.l.y();
    const S sign = g0 < S(0) ? S(-1) : S(1);
    const S across = sign * g0;
    // Only gradients of the same sign count against the peak (the dark rim of a shaded shaft
    // turns the gradient's sign just inside the border).
    const S side = S(0.5) * (std::max(S(0), sign * (ax * line.l.x() + ay * line.l.y())) +
                             std::max(S(0), sign * (bx * line.l.x() + by * line.l.y())));
    const S peak = std::max(S(0), across - side);
    const S mag = std::sqrt(gx * gx + gy * gy) + S(1e-6);
    const S align = across / mag;
    return peak / (peak + S(config_.gradient_scale)) * align * align;
  }

  // ---- orientation CondenSation ----------------------------------------------------------------

  void orient_geode() noexcept {
    Vec3<S> target(S(0), S(0), std::max(S(config_.view_depth_m), insertion_.z() + S(0.02)));
    Vec3<S> a = target - insertion_;
    if (!(a.norm() > S(1e-6))) a = Vec3<S>::UnitZ();
    a.normalize();
    Vec3<S> x = std::abs(a.x()) < S(0.9) ? Vec3<S>::UnitX() : Vec3<S>::UnitY();
    x = (x - x.dot(a) * a).normalized();
    R_cam_geode_.col(0) = x;
    R_cam_geode_.col(1) = a.cross(x);
    R_cam_geode_.col(2) = a;
  }

  void draw(Particle& p) noexcept {
    p.d = R_cam_geode_ * geode_.sample(rng_);
    const S s = S(config_.insertion_sigma_m);
    p.offset = Vec3<S>(s * S(rng_.normal()), s * S(rng_.normal()), s * S(rng_.normal()));
  }

  void measure() noexcept {
    S best = S(0);
    for (Particle& p : particles_) {
      p.score = score(insertion_ + p.offset, p.d);
      best = std::max(best, p.score);
    }
    best_score_ = best;
    const S T = std::max(S(config_.temperature) * best, S(1e-3));
    S total = S(0);
    for (Particle& p : particles_) {
      p.weight = std::exp((p.score - best) / T);
      total += p.weight;
    }
    for (Particle& p : particles_) p.weight /= total;
  }

  void resample() noexcept {
    detail::systematic_resample(particles_, cumulative_, next_, rng_);
    particles_.swap(next_);
  }

  void diffuse(S sigma) noexcept {
    const S rho = S(config_.insertion_rho);
    const S walk = S(config_.insertion_sigma_m) * std::sqrt(S(1) - rho * rho);
    const Vec3<S> pole = R_cam_geode_.col(2);
    const S ridge = sigma * S(config_.ridge_ratio);
    const auto reseed =
        static_cast<std::size_t>(config_.reseed_fraction * static_cast<double>(particles_.size()));
    for (std::size_t i = 0; i < particles_.size(); ++i) {
      Particle& p = particles_[i];
      if (i < reseed) {  // after systematic resampling the order is random enough for this
        draw(p);
        continue;
      }
      // Along the ridge: a turn within the plane through the optical centre and the axis.
      Vec3<S> n = (insertion_ + p.offset).cross(p.d);
      Vec3<S> dr = p.d;
      if (n.norm() > S(1e-9)) {
        n.normalize();
        const S th = ridge * S(rng_.normal());
        dr = std::cos(th) * p.d + std::sin(th) * n.cross(p.d);
      }
      Vec3<S> e1 = dr.unitOrthogonal();
      const Vec3<S> e2 = dr.cross(e1);
      const Vec3<S> d = (dr + sigma * (S(rng_.normal()) * e1 + S(rng_.normal()) * e2)).normalized();
      if (d.dot(pole) > S(0)) p.d = d;
      p.offset =
          rho * p.offset + Vec3<S>(walk * S(rng_.normal()), walk * S(rng_.normal()), walk * S(rng_.normal()));
    }
  }

  /// Weighted mean of the particles near the best one; false when not found.
  bool estimate() noexcept {
    std::size_t b = 0;
    for (std::size_t i = 1; i < particles_.size(); ++i)
      if (particles_[i].score > particles_[b].score) b = i;
    const Vec3<S> db = particles_[b].d;
    const S cos_cluster = std::cos(S(3) * geode_.cell_angle());
    Vec3<S> d = Vec3<S>::Zero(), off = Vec3<S>::Zero();
    S wsum = S(0);
    for (const Particle& p : particles_) {
      if (p.d.dot(db) < cos_cluster) continue;
      d += p.weight * p.d;
      off += p.weight * p.offset;
      wsum += p.weight;
    }
    if (!(wsum > S(0))) return false;
    d.normalize();
    off /= wsum;
    S spread = S(0);
    for (const Particle& p : particles_) {
      if (p.d.dot(db) < cos_cluster) continue;
      const S a = std::acos(std::clamp(p.d.dot(d), S(-1), S(1)));
      spread += p.weight * a * a;
    }
    Estimate e;
    e.direction = d;
    e.insertion_point = insertion_ + off;
    S shaft = S(0), ev = S(0);
    (void)score(e.insertion_point, d, &shaft, &ev, &e.image);
    if (!(shaft > S(0))) {  // the mean fell off the image: take the best particle itself
      e.direction = db;
      e.insertion_point = insertion_ + particles_[b].offset;
      (void)score(e.insertion_point, db, &shaft, &ev, &e.image);
    }
    e.confidence = ev;
    e.shaft_px = shaft;
    e.spread_rad = std::sqrt(spread / wsum);
    e.cell = geode_.cell_of(R_cam_geode_.transpose() * e.direction);
    e.tip_px = estimate_.tip_px;
    e.tip = estimate_.tip;
    e.tip_depth_m = estimate_.tip_depth_m;
    estimate_ = e;
    const S sc = shaft * (ev - S(config_.background_evidence));
    return std::isfinite(shaft) && shaft >= S(config_.min_shaft_px) && ev >= S(config_.min_confidence) &&
           sc >= S(config_.min_score_px);
  }

  // ---- tip: 1-D CondenSation along the 2-D axis ------------------------------------------------

  void find_tip(bool fresh) noexcept {
    const CylinderImage<S>& ci = estimate_.image;
    const int len = std::min(max_samples_, static_cast<int>(ci.length()));
    const S hw = std::max(S(1), ci.half_width_px);
    const Vec2<S> nrm(-ci.direction.y(), ci.direction.x());
    prefix_[0] = prefix2_[0] = S(0);
    for (int i = 0; i <= len; ++i) {
      const Vec2<S> q = ci.entry + S(i) * ci.direction;
      S g = S(0);
      for (int k = -1; k <= 1; ++k)
        g += grey(q.x() + S(0.45) * S(k) * hw * nrm.x(), q.y() + S(0.45) * S(k) * hw * nrm.y());
      profile_[static_cast<std::size_t>(i)] = g / S(3);
      prefix_[static_cast<std::size_t>(i) + 1] =
          prefix_[static_cast<std::size_t>(i)] + profile_[static_cast<std::size_t>(i)];
      prefix2_[static_cast<std::size_t>(i) + 1] =
          prefix2_[static_cast<std::size_t>(i)] +
          profile_[static_cast<std::size_t>(i)] * profile_[static_cast<std::size_t>(i)];
    }
    tip_len_ = len + 1;
    tip_window_ = std::clamp(S(2) * hw, S(5), S(30));
    // The shaft may end past the border evidence (a low-contrast stretch stops the prefix early):
    // the tip is searched over the whole visible axis; the shaft-likeness keeps it off the tissue.
    const S shaft_end = S(len);
    tip_lo_ = tip_window_;
    tip_hi_ = std::max(tip_lo_ + S(1), shaft_end);
    // The shaft's own grey: the first half of the visible shaft.
    const int half = std::max(2, static_cast<int>(S(0.5) * estimate_.shaft_px));
    shaft_mean_ = window_mean(0, half, &shaft_sd_);
    const bool restart = fresh || !tip_tracking_;
    S sigma = S(config_.tip_sigma_px);
    if (restart) {
      for (TipParticle& t : tips_) t.s = tip_lo_ + S(rng_.uniform()) * (tip_hi_ - tip_lo_);
    } else {
      // The axis changed between frames: carry the tip particles by their image position.
      const Vec2<S> delta = prev_entry_ - ci.entry;
      const S shift = delta.dot(ci.direction);
      for (TipParticle& t : tips_) t.s = std::clamp(t.s + shift, tip_lo_, tip_hi_);
    }
    for (int it = 0; it < config_.tip_iterations; ++it) {
      if (!(restart && it == 0)) {
        tip_resample();
        const auto reseed = tips_.size() / 10;  // a tenth redrawn over the whole range
        for (std::size_t j = 0; j < tips_.size(); ++j) {
          TipParticle& t = tips_[j];
          t.s = j < reseed ? tip_lo_ + S(rng_.uniform()) * (tip_hi_ - tip_lo_)
                           : std::clamp(t.s + sigma * S(rng_.normal()), tip_lo_, tip_hi_);
        }
        sigma = std::max(S(0.3), sigma * S(0.7));
      }
      tip_measure();
    }
    // Estimate: weighted mean near the best particle.
    std::size_t b = 0;
    for (std::size_t i = 1; i < tips_.size(); ++i)
      if (tips_[i].weight > tips_[b].weight) b = i;
    S s = S(0), w = S(0);
    for (const TipParticle& t : tips_)
      if (std::abs(t.s - tips_[b].s) < S(0.5) * tip_window_) {
        s += t.weight * t.s;
        w += t.weight;
      }
    s = w > S(0) ? s / w : tips_[b].s;
    tip_tracking_ = true;
    prev_entry_ = ci.entry;
    estimate_.tip_px = ci.entry + s * ci.direction;
    estimate_.tip_in_view = s < S(len) - tip_window_;
    // The 3-D tip: the point of the 3-D axis nearest the ray through tip_px.
    const Vec3<S> r = cam_.ray(estimate_.tip_px).normalized();
    const Vec3<S>& p = estimate_.insertion_point;
    const Vec3<S>& d = estimate_.direction;
    const S rd = r.dot(d);
    const S den = S(1) - rd * rd;
    S lambda = den > S(1e-9) ? (rd * r.dot(p) - d.dot(p)) / den : S(0);
    lambda = std::clamp(lambda, S(0), S(config_.length_m));
    estimate_.tip_depth_m = lambda;
    estimate_.tip = p + lambda * d;
  }

  [[nodiscard]] S window_mean(int a, int b, S* sd) const noexcept {
    a = std::clamp(a, 0, tip_len_);
    b = std::clamp(b, 0, tip_len_);
    if (b <= a) {
      if (sd != nullptr) *sd = S(0);
      return S(0);
    }
    const S n = S(b - a);
    const S m = (prefix_[static_cast<std::size_t>(b)] - prefix_[static_cast<std::size_t>(a)]) / n;
    if (sd != nullptr) {
      const S m2 = (prefix2_[static_cast<std::size_t>(b)] - prefix2_[static_cast<std::size_t>(a)]) / n;
      *sd = std::sqrt(std::max(S(0), m2 - m * m));
    }
    return m;
  }

  /// Likelihood of the shaft ending at s px from the entry: the grey step across s (in pooled
  /// standard deviations) times how much the part before s looks like the shaft (within a quarter
  /// of its grey: light falls off along the shaft).
  [[nodiscard]] S tip_likelihood(S s) const noexcept {
    const int i = static_cast<int>(std::lround(s));
    const int w = static_cast<int>(tip_window_);
    S sb = S(0), sa = S(0);
    const S mb = window_mean(i - w, i, &sb);
    const S ma = window_mean(i, i + w, &sa);
    if (i + 3 > tip_len_) return S(0);
    const S sd = std::sqrt(S(0.5) * (sb * sb + sa * sa)) + S(2);
    const S contrast = std::abs(mb - ma) / sd;
    const S z = (mb - shaft_mean_) / (shaft_sd_ + S(0.25) * std::abs(shaft_mean_) + S(5));
    return contrast * std::exp(S(-0.5) * z * z);
  }

  void tip_measure() noexcept {
    S best = S(0);
    for (TipParticle& t : tips_) best = std::max(best, t.weight = tip_likelihood(t.s));
    const S T = std::max(S(0.1) * best, S(1e-3));
    S total = S(0);
    for (TipParticle& t : tips_) total += (t.weight = std::exp((t.weight - best) / T));
    for (TipParticle& t : tips_) t.weight /= total;
  }

  void tip_resample() noexcept {
    detail::systematic_resample(tips_, tip_cumulative_, tips_next_, rng_);
    tips_.swap(tips_next_);
  }

  InstrumentTrackerConfig config_{};
  PinholeModel<S> cam_{};
  Geode<S> geode_;
  Rng rng_;
  Vec3<S> insertion_{Vec3<S>::Zero()};
  bool has_insertion_{false};
  bool tracking_{false};
  bool tip_tracking_{false};
  Mat3<S> R_cam_geode_{Mat3<S>::Identity()};
  ImageView<const std::uint8_t> img_{};
  Image<float> gx_, gy_;
  std::vector<Particle> particles_, next_;
  std::vector<S> cumulative_;
  std::vector<TipParticle> tips_, tips_next_;
  std::vector<S> tip_cumulative_;
  std::vector<S> profile_, prefix_, prefix2_;
  int max_samples_{0};
  int tip_len_{0};
  S tip_window_{5}, tip_lo_{0}, tip_hi_{1}, shaft_mean_{0}, shaft_sd_{0};
  Vec2<S> prev_entry_{Vec2<S>::Zero()};
  S best_score_{0};
  S last_confidence_{0};
  Estimate estimate_{};
};

}  // namespace trocar::vision

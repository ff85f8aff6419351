// Prediction of a quasi-periodic disturbance (the organ's breathing) for feed-forward: the period
// found by autocorrelation over 2-8 s, a few harmonics fitted by recursive least squares with
// forgetting, the rate predicted ahead by the loop's latency, and a quality that switches the
// prediction off when it is poor. Physiological motion compensation in the manner of Ginhoux,
// Gangloff, de Mathelin et al. (predictive/repetitive control of breathing): the disturbance is
// predicted from its own past, so the feedback's bandwidth need not rise to reject it.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <numbers>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::control {

/// Settings of BreathingPredictor (times in s).
struct BreathingPredictorConfig {
  double sample_s{0.1};          ///< the samples are averaged over bins of this length
  double min_period_s{2.0};      ///< period search range
  double max_period_s{8.0};      ///< (history: 256 bins, so max_period_s <= 12.8 sample_s / 0.1)
  double min_span_periods{1.5};  ///< history needed before a period is accepted, in periods
  double min_correlation{0.6};   ///< normalised autocorrelation at the period needed to switch on
  double search_every_s{0.5};    ///< period search cadence
  /// Once a period T is known, the search uses the last search_window_periods T of history only
  /// (a drifting period is then followed, not averaged over the whole history).
  double search_window_periods{2.5};
  double forgetting_s{4.0};      ///< memory of the harmonic fit (RLS forgetting time constant)
  double check_horizon_s{0.5};   ///< horizon of the prediction check
  double max_error_ratio{0.6};   ///< rms check error / rms breathing above this: off
  double quality_memory_s{3.0};  ///< memory of the check's averages
  double min_checked_s{1.0};     ///< checked predictions needed before on
  double lead_s{0.03};           ///< the rate is predicted this far ahead (loop latency)
  double fade_s{0.5};            ///< the feed-forward fades in and out over this
};

/// What the predictor knows and how well (quality()).
struct BreathingQuality {
  double period_s{0.0};     ///< 0 while no period was found
  double correlation{0.0};  ///< normalised autocorrelation at the period (period confidence)
  double error_ratio{1.0};  ///< rms error of the check_horizon_s-ahead prediction / rms of the signal
  bool locked{false};       ///< a period is known and the harmonics are being fitted
  bool on{false};           ///< the prediction is good enough to be fed forward
  double weight{0.0};       ///< the feed-forward's current weight in [0, 1] (fades with on)
};

/// C channels of one quasi-periodic disturbance sharing its period (e.g. the spot's u and v), each
/// modelled as c0 + sum_k a_k cos(k phi) + b_k sin(k phi), k = 1..H, phi advancing at 2 pi / T.
/// update() and rate() are noexcept, allocation-free and bounded in time (the period search, every
/// search_every_s, is a fixed loop over the 256-bin history). Never outputs a non-finite value.
template <int C, int H = 3>
class BreathingPredictor {
 public:
  static_assert(C >= 1 && H >= 1);
  static constexpr int kParams = 2 * H + 1;
  static constexpr int kHistory = 256;
  using Vec = Eigen::Matrix<double, C, 1>;
  using Mask = std::array<bool, C>;

  /// kInvalidArgument for non-positive or non-finite times, a period range that the history cannot
  /// hold (max_period_s min_span_periods > 256 sample_s) or ratios outside (0, 1].
  [[nodiscard]] static Result<BreathingPredictor> create(const BreathingPredictorConfig& c) noexcept {
    const auto pos = [](double x) { return std::isfinite(x) && x > 0.0; };
    if (!pos(c.sample_s) || !pos(c.min_period_s) || !pos(c.max_period_s) || !pos(c.min_span_periods) ||
        !pos(c.search_every_s) || !pos(c.forgetting_s) || !std::isfinite(c.search_window_periods) ||
        c.search_window_periods < c.min_span_periods + 0.5 || !pos(c.check_horizon_s) ||
        !pos(c.quality_memory_s) || !pos(c.fade_s) || !std::isfinite(c.lead_s) || c.lead_s < 0.0 ||
        !std::isfinite(c.min_checked_s) || c.min_checked_s < 0.0)
      return fail(Errc::kInvalidArgument, "BreathingPredictor: times must be positive and finite");
    if (!(c.min_period_s < c.max_period_s) || c.min_span_periods < 1.0 ||
        c.max_period_s * c.min_span_periods > (kHistory - 2) * c.sample_s ||
        c.min_period_s < 4.0 * c.sample_s)
      return fail(Errc::kInvalidArgument, "BreathingPredictor: period range does not fit the history");
    if (!(c.min_correlation > 0.0 && c.min_correlation <= 1.0) ||
        !(c.max_error_ratio > 0.0 && c.max_error_ratio <= 1.0))
      return fail(Errc::kInvalidArgument, "BreathingPredictor: ratios must be in (0, 1]");
    BreathingPredictor p;
    p.cfg_ = c;
    p.reset();
    return p;
  }

  /// Forget everything (a new scene, a jump of the signal's reference).
  void reset() noexcept {
    count_ = 0;
    head_ = 0;
    bin_open_ = false;
    bins_seen_ = 0;
    period_ = 0.0;
    correlation_ = 0.0;
    locked_ = false;
    own_period_ = false;
    fade_ = 0.0;
    last_t_ = 0.0;
    have_t_ = false;
    next_search_ = 0.0;
    err2_ = 0.0;
    sig2_ = 0.0;
    checked_s_ = 0.0;
    for (auto& p : pending_) p.valid = false;
  }

  /// Use this period (from another signal of the same breathing) while no period of this signal's
  /// own is known; correlation is its confidence. Ignored when not finite or outside the range.
  void adopt_period(double period_s, double correlation) noexcept {
    if (own_period_ || !std::isfinite(correlation)) return;
    if (!std::isfinite(period_s) || period_s < cfg_.min_period_s || period_s > cfg_.max_period_s ||
        !(correlation >= cfg_.min_correlation)) {
      if (locked_) correlation_ = std::max(0.0, correlation);  // the source lost its confidence
      return;
    }
    set_period(period_s, correlation);
  }

  /// One sample at time t (s, non-decreasing); valid[c] false: channel c was not measured.
  void update(double t, const Vec& y, const Mask& valid) noexcept {
    if (!std::isfinite(t) || (have_t_ && t < last_t_)) return;
    const double dt = have_t_ ? t - last_t_ : 0.0;
    last_t_ = t;
    have_t_ = true;
    if (!bin_open_) open_bin(t);
    // Close the bins that ended before t (a gap leaves empty ones, at most the whole history).
    for (int guard = 0; t >= bin_start_ + cfg_.sample_s && guard <= kHistory; ++guard) {
      close_bin();
      open_bin(bin_start_ + cfg_.sample_s);
    }
    if (t >= bin_start_ + cfg_.sample_s) open_bin(t);  // a very long gap: start afresh from t
    bool any = false;
    for (int c = 0; c < C; ++c) {
      if (!valid[static_cast<std::size_t>(c)] || !std::isfinite(y(c))) continue;
      acc_(c) += y(c);
      ++acc_n_[static_cast<std::size_t>(c)];
      any = true;
    }
    if (any) {
      acc_t_ += t;
      ++acc_tn_;
    }
    const bool on = is_on();
    fade_ = std::clamp(fade_ + (on ? 1.0 : -1.0) * dt / cfg_.fade_s, 0.0, 1.0);
  }

  /// The feed-forward: the predicted rate of each channel lead_s after the last sample, times the
  /// fade weight (zero when off), units of y per second.
  [[nodiscard]] Vec rate() const noexcept { return rate_at(last_t_ + cfg_.lead_s); }

  /// The same at any time (weighted; zero when off).
  [[nodiscard]] Vec rate_at(double t) const noexcept {
    if (!locked_ || !(fade_ > 0.0)) return Vec::Zero();
    const double phi = phase(t), w = 2.0 * std::numbers::pi / period_;
    Vec r = Vec::Zero();
    for (int c = 0; c < C; ++c)
      for (int k = 1; k <= H; ++k) {
        const double a = theta_[static_cast<std::size_t>(c)](2 * k - 1);
        const double b = theta_[static_cast<std::size_t>(c)](2 * k);
        r(c) += k * w * (-a * std::sin(k * phi) + b * std::cos(k * phi));
      }
    r *= fade_;
    return r.allFinite() ? r : Vec::Zero();
  }

  /// The model's value of the disturbance at t, unweighted (the last one seen when not locked).
  [[nodiscard]] Vec predict(double t) const noexcept {
    if (!locked_) return Vec::Zero();
    const auto x = regressor(phase(t));
    Vec v;
    for (int c = 0; c < C; ++c) v(c) = theta_[static_cast<std::size_t>(c)].dot(x);
    return v.allFinite() ? v : Vec::Zero();
  }

  [[nodiscard]] BreathingQuality quality() const noexcept {
    BreathingQuality q;
    q.period_s = period_;
    q.correlation = correlation_;
    q.error_ratio = error_ratio();
    q.locked = locked_;
    q.on = is_on();
    q.weight = fade_;
    return q;
  }
  [[nodiscard]] const BreathingPredictorConfig& config() const noexcept { return cfg_; }

 private:
  using Param = Eigen::Matrix<double, kParams, 1>;
  using Cov = Eigen::Matrix<double, kParams, kParams>;
  struct Bin {
    double t{0.0};
    Vec y{Vec::Zero()};
    Mask valid{};
  };
  struct Pending {  // a prediction made check_horizon_s ahead, compared when its bin closes
    long long bin{0};
    Vec y{Vec::Zero()};
    bool valid{false};
  };
  static constexpr int kPending = 64;

  BreathingPredictor() = default;

  [[nodiscard]] double error_ratio() const noexcept { return sig2_ > 0.0 ? std::sqrt(err2_ / sig2_) : 1.0; }
  [[nodiscard]] bool is_on() const noexcept {
    return locked_ && correlation_ >= cfg_.min_correlation && checked_s_ >= cfg_.min_checked_s &&
           error_ratio() <= cfg_.max_error_ratio;
  }

  [[nodiscard]] double phase(double t) const noexcept {
    return phi0_ + 2.0 * std::numbers::pi * (t - t0_) / period_;
  }
  [[nodiscard]] static Param regressor(double phi) noexcept {
    Param x;
    x(0) = 1.0;
    for (int k = 1; k <= H; ++k) {
      x(2 * k - 1) = std::cos(k * phi);
      x(2 * k) = std::sin(k * phi);
    }
    return x;
  }

  void open_bin(double t) noexcept {
    bin_open_ = true;
    bin_start_ = t;
    acc_.setZero();
    acc_n_.fill(0);
    acc_t_ = 0.0;
    acc_tn_ = 0;
  }

  void close_bin() noexcept {
    Bin b;
    b.t = acc_tn_ > 0 ? acc_t_ / acc_tn_ : bin_start_ + 0.5 * cfg_.sample_s;
    for (int c = 0; c < C; ++c) {
      const int n = acc_n_[static_cast<std::size_t>(c)];
      b.valid[static_cast<std::size_t>(c)] = n > 0;
      b.y(c) = n > 0 ? acc_(c) / n : 0.0;
    }
    hist_[static_cast<std::size_t>(head_)] = b;
    head_ = (head_ + 1) % kHistory;
    count_ = std::min(count_ + 1, kHistory);
    ++bins_seen_;
    if (locked_) absorb(b, bins_seen_ - 1);
    if (b.t >= next_search_) {
      next_search_ = b.t + cfg_.search_every_s;
      search();
    }
  }

  [[nodiscard]] const Bin& bin(int i) const noexcept {  // i = 0: the oldest of count_
    return hist_[static_cast<std::size_t>((head_ - count_ + i + 2 * kHistory) % kHistory)];
  }

  // The period: the lag of the largest interior peak of the normalised autocorrelation of the
  // detrended history in [min_period, max_period], with the signal decorrelating (a negative
  // value) at a shorter lag, and the history at least min_span_periods of that lag long.
  void search() noexcept {
    const int n = own_period_ ? std::min(count_, static_cast<int>(std::ceil(cfg_.search_window_periods *
                                                                            period_ / cfg_.sample_s)))
                              : count_;
    const int first = count_ - n;
    const auto bin = [&](int i) -> const Bin& { return this->bin(first + i); };
    // Detrend each channel: least-squares line over the valid bins.
    std::array<double, C> a{}, s{};
    std::array<int, C> nv{};
    for (int c = 0; c < C; ++c) {
      double s0 = 0, s1 = 0, s2 = 0, sy = 0, sxy = 0;
      for (int i = 0; i < n; ++i) {
        const Bin& b = bin(i);
        if (!b.valid[static_cast<std::size_t>(c)]) continue;
        s0 += 1;
        s1 += i;
        s2 += double(i) * i;
        sy += b.y(c);
        sxy += i * b.y(c);
      }
      const double den = s0 * s2 - s1 * s1;
      nv[static_cast<std::size_t>(c)] = static_cast<int>(s0);
      s[static_cast<std::size_t>(c)] = den > 0.0 ? (s0 * sxy - s1 * sy) / den : 0.0;
      a[static_cast<std::size_t>(c)] = s0 > 0 ? (sy - s[static_cast<std::size_t>(c)] * s1) / s0 : 0.0;
    }
    const auto x = [&](int i, int c) {
      return bin(i).y(c) - a[static_cast<std::size_t>(c)] - s[static_cast<std::size_t>(c)] * i;
    };
    const int lo = std::max(2, static_cast<int>(std::floor(cfg_.min_period_s / cfg_.sample_s)));
    const int hi = std::min(kHistory - 2, static_cast<int>(std::ceil(cfg_.max_period_s / cfg_.sample_s)) + 1);
    std::array<double, kHistory> r{};
    std::array<bool, kHistory> ok{};
    // Each channel's products weighted by 1 / its variance (channels count alike).
    std::array<double, C> wgt{};
    for (int c = 0; c < C; ++c) {
      double v = 0.0;
      for (int i = 0; i < n; ++i)
        if (bin(i).valid[static_cast<std::size_t>(c)]) v += x(i, c) * x(i, c);
      const int m = nv[static_cast<std::size_t>(c)];
      wgt[static_cast<std::size_t>(c)] = (m > 2 && v > 0.0) ? m / v : 0.0;
    }
    int active = 0;
    for (int c = 0; c < C; ++c) active += wgt[static_cast<std::size_t>(c)] > 0.0 ? 1 : 0;
    if (active == 0) return;
    for (int L = 1; L <= hi; ++L) {
      double sxy = 0.0, sxx = 0.0, syy = 0.0;
      int pairs = 0;
      for (int c = 0; c < C; ++c) {
        const double w = wgt[static_cast<std::size_t>(c)];
        if (!(w > 0.0)) continue;
        for (int i = 0; i + L < n; ++i) {
          if (!bin(i).valid[static_cast<std::size_t>(c)] || !bin(i + L).valid[static_cast<std::size_t>(c)])
            continue;
          const double p = x(i, c), q = x(i + L, c);
          sxy += w * p * q;
          sxx += w * p * p;
          syy += w * q * q;
          ++pairs;
        }
      }
      // Pairs enough: the history spans min_span_periods of this lag (per channel on average).
      const double need = (cfg_.min_span_periods - 1.0) * L * 0.8 * active;
      ok[static_cast<std::size_t>(L)] = pairs >= std::max(8.0 * active, need) && sxx > 0.0 && syy > 0.0;
      r[static_cast<std::size_t>(L)] = ok[static_cast<std::size_t>(L)] ? sxy / std::sqrt(sxx * syy) : 0.0;
    }
    int best = -1;
    double best_r = -2.0, min_r = 1.0;
    std::array<int, kHistory> peaks{};
    int npeaks = 0;
    for (int L = 1; L < hi; ++L) {
      const auto u = static_cast<std::size_t>(L);
      if (!ok[u]) break;
      min_r = std::min(min_r, r[u]);
      if (L < lo || !ok[u + 1] || !ok[u - 1]) continue;
      if (r[u] >= r[u - 1] && r[u] >= r[u + 1] && min_r < -0.1) {
        peaks[static_cast<std::size_t>(npeaks++)] = L;
        if (r[u] > best_r) {
          best_r = r[u];
          best = L;
        }
      }
    }
    if (best < 0 || !(best_r >= cfg_.min_correlation)) {
      correlation_ = own_period_ ? std::max(0.0, best_r) : correlation_;
      return;
    }
    // A multiple of the period correlates about as well: prefer the shortest lag that does.
    for (int k = 0; k < npeaks; ++k) {
      const int L = peaks[static_cast<std::size_t>(k)];
      if (L < best && std::abs(2 * L - best) <= 2 && r[static_cast<std::size_t>(L)] >= 0.85 * best_r) {
        best = L;
        best_r = r[static_cast<std::size_t>(L)];
        break;
      }
    }
    const double rm = r[static_cast<std::size_t>(best - 1)], r0 = r[static_cast<std::size_t>(best)],
                 rp = r[static_cast<std::size_t>(best + 1)];
    const double den = rm - 2.0 * r0 + rp;
    const double delta = den < 0.0 ? std::clamp(0.5 * (rm - rp) / den, -0.5, 0.5) : 0.0;
    own_period_ = true;
    set_period((best + delta) * cfg_.sample_s, best_r);
  }

  void set_period(double T, double corr) noexcept {
    correlation_ = corr;
    if (locked_) {
      // Keep the phase continuous: the harmonics stay valid while the period drifts.
      phi0_ = phase(last_t_);
      t0_ = last_t_;
      period_ = T;
      return;
    }
    period_ = T;
    phi0_ = 0.0;
    t0_ = last_t_;
    locked_ = true;
    for (auto& p : P_) p = Cov::Identity() * 1e4;
    for (auto& th : theta_) th.setZero();
    for (auto& p : pending_) p.valid = false;
    err2_ = sig2_ = checked_s_ = 0.0;
    absorbed_ = 0;
    // Learn from the history at once (the same updates as live, in time order).
    for (int i = 0; i < count_; ++i) absorb(bin(i), bins_seen_ - count_ + i);
  }

  // One bin into the fit: check the prediction made for it, update each channel's RLS, predict
  // check_horizon_s ahead.
  void absorb(const Bin& b, long long index) noexcept {
    const double lambda = std::exp(-cfg_.sample_s / cfg_.forgetting_s);
    const double mem = std::exp(-cfg_.sample_s / cfg_.quality_memory_s);
    Pending& p = pending_[static_cast<std::size_t>(index % kPending)];
    const Param x = regressor(phase(b.t));
    if (p.valid && p.bin == index) {
      double e2 = 0.0, s2 = 0.0;
      bool any = false;
      for (int c = 0; c < C; ++c) {
        if (!b.valid[static_cast<std::size_t>(c)]) continue;
        const double e = b.y(c) - p.y(c), d = b.y(c) - theta_[static_cast<std::size_t>(c)](0);
        e2 += e * e;
        s2 += d * d;
        any = true;
      }
      if (any) {
        err2_ = mem * err2_ + (1.0 - mem) * e2;
        sig2_ = mem * sig2_ + (1.0 - mem) * s2;
        checked_s_ += cfg_.sample_s;
      }
    }
    p.valid = false;
    for (int c = 0; c < C; ++c) {
      if (!b.valid[static_cast<std::size_t>(c)]) continue;
      Cov& P = P_[static_cast<std::size_t>(c)];
      Param& th = theta_[static_cast<std::size_t>(c)];
      const Param Px = P * x;
      const double den = lambda + x.dot(Px);
      const Param k = Px / den;
      th += k * (b.y(c) - th.dot(x));
      P = (P - k * Px.transpose()) / lambda;
      P = 0.5 * (P + P.transpose()).eval();
      // Anti-windup: channels unexcited for long must not let P grow without bound.
      const double tr = P.trace();
      if (!(tr <= 1e6)) P *= (std::isfinite(tr) && tr > 0.0) ? 1e6 / tr : 0.0;
      if (!th.allFinite() || !P.allFinite()) {
        th.setZero();
        P = Cov::Identity() * 1e4;
      }
    }
    const int h = std::max(1, static_cast<int>(std::lround(cfg_.check_horizon_s / cfg_.sample_s)));
    Pending& q = pending_[static_cast<std::size_t>((index + h) % kPending)];
    const Param xh = regressor(phase(b.t + h * cfg_.sample_s));
    for (int c = 0; c < C; ++c) q.y(c) = theta_[static_cast<std::size_t>(c)].dot(xh);
    q.bin = index + h;
    // Only a fit with data enough (3 bins per parameter, one period) is checked: the first fits after a lock
    // are wild and would dominate the averages for many memory times.
    ++absorbed_;
    q.valid = q.y.allFinite() && absorbed_ >= std::max(3.0 * kParams, period_ / cfg_.sample_s);
  }

  BreathingPredictorConfig cfg_{};
  std::array<Bin, kHistory> hist_{};
  int head_{0};
  int count_{0};
  long long bins_seen_{0};
  bool bin_open_{false};
  double bin_start_{0.0};
  Vec acc_{Vec::Zero()};
  std::array<int, C> acc_n_{};
  double acc_t_{0.0};
  int acc_tn_{0};
  bool have_t_{false};
  double last_t_{0.0};
  double next_search_{0.0};
  // The model.
  bool locked_{false};
  bool own_period_{false};
  double period_{0.0};
  double correlation_{0.0};
  double phi0_{0.0};
  double t0_{0.0};
  std::array<Param, C> theta_{};
  std::array<Cov, C> P_{};
  // Its check.
  std::array<Pending, kPending> pending_{};
  double err2_{0.0};
  double sig2_{0.0};
  double checked_s_{0.0};
  int absorbed_{0};
  double fade_{0.0};
};

}  // namespace trocar::control

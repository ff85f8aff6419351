// The breathing predictor (breathing_predictor.hpp) and its feed-forward in the recovery procedure:
// period and prediction on sinusoidal and non-sinusoidal, period-drifting breathing; "off" on white
// noise and aperiodic motion; the true ripple of d0 and of the spot at rest reduced by a factor the
// prediction's own error explains; no allocation per cycle.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <trocar/control/breathing_predictor.hpp>
#include <trocar/control/recovery.hpp>
#include <vector>

#include "alloc_counter.hpp"

namespace breathing_test {

using trocar::Mat2;
using trocar::Vec2;
namespace c = trocar::control;
constexpr double kPi = std::numbers::pi;

// A breathing waveform: the phase advances at 2 pi / T(t), T drifting by `drift` (relative) over
// 120 s; `shape` 0: sin(phi); 1: 1 - 2 cos^4(phi / 2), the asymmetric breathing of Lujan et al.
// (a long rest at exhale), zero-mean-free and far from a sinusoid.
struct Waveform {
  double period{4.0}, drift{0.0};
  int shape{0};
  double phi0{0.3};
  [[nodiscard]] double T(double t) const { return period * (1.0 + drift * std::sin(2.0 * kPi * t / 120.0)); }
  // phi(t) = phi0 + int 2 pi / T: integrated numerically by the caller's clock (see Signal).
  [[nodiscard]] double f(double phi) const {
    if (shape == 0) return std::sin(phi);
    const double cc = std::cos(0.5 * phi);
    return 1.0 - 2.0 * cc * cc * cc * cc;
  }
  [[nodiscard]] double df(double phi) const {  // d f / d phi
    if (shape == 0) return std::cos(phi);
    const double cc = std::cos(0.5 * phi), ss = std::sin(0.5 * phi);
    return 4.0 * cc * cc * cc * ss;
  }
};

// The waveform sampled on a fixed clock, with its phase integrated exactly enough (1 ms steps).
struct Signal {
  Waveform w;
  double t{0.0}, phi{0.0};
  explicit Signal(const Waveform& wf) : w(wf), phi(wf.phi0) {}
  void advance(double dt) {
    const int n = std::max(1, static_cast<int>(std::lround(dt / 0.001)));
    for (int i = 0; i < n; ++i) {
      phi += 2.0 * kPi * (dt / n) / w.T(t + (i + 0.5) * dt / n);
    }
    t += dt;
  }
  [[nodiscard]] double value() const { return w.f(phi); }
  [[nodiscard]] double value_at(double dt) const {  // dt ahead, at the current period
    return w.f(phi + 2.0 * kPi * dt / w.T(t));
  }
  [[nodiscard]] double rate_at(double dt) const {
    const double ph = phi + 2.0 * kPi * dt / w.T(t);
    return w.df(ph) * 2.0 * kPi / w.T(t + dt);
  }
};

using P1 = c::BreathingPredictor<1, 3>;

P1 make1(const c::BreathingPredictorConfig& cfg = {}) {
  auto p = P1::create(cfg);
  EXPECT_TRUE(p.has_value());
  return *p;
}

// Feeds `seconds` of a signal at 50 Hz; returns the rms of (fed-forward rate - true rate) over the
// last `score_s` divided by the true rate's rms there, and the fraction of that time the predictor
// was on.
struct FeedResult {
  double rate_error{1.0};
  double on_fraction{0.0};
  c::BreathingQuality q{};
};
FeedResult feed(P1& p, Signal& s, double amp, double noise, double seconds, double score_s, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0.0, 1.0);
  const double dt = 0.02;
  double e2 = 0.0, r2 = 0.0;
  int on = 0, scored = 0;
  for (int i = 0; i < static_cast<int>(seconds / dt); ++i) {
    p.update(s.t, P1::Vec(amp * s.value() + noise * n(rng)), {true});
    const double lead = p.config().lead_s;
    if (s.t > seconds - score_s) {
      const double truth = amp * s.rate_at(lead);
      const double ff = p.rate()(0);
      e2 += (ff - truth) * (ff - truth);
      r2 += truth * truth;
      on += p.quality().on ? 1 : 0;
      ++scored;
    }
    s.advance(dt);
  }
  FeedResult r;
  r.rate_error = r2 > 0 ? std::sqrt(e2 / r2) : 1.0;
  r.on_fraction = scored > 0 ? double(on) / scored : 0.0;
  r.q = p.quality();
  return r;
}

TEST(BreathingPredictor, RejectsBadConfig) {
  c::BreathingPredictorConfig cfg;
  cfg.sample_s = 0.0;
  EXPECT_FALSE(P1::create(cfg).has_value());
  cfg = {};
  cfg.max_period_s = 30.0;  // 1.5 periods do not fit 25.6 s of history
  EXPECT_FALSE(P1::create(cfg).has_value());
  cfg = {};
  cfg.min_correlation = 1.5;
  EXPECT_FALSE(P1::create(cfg).has_value());
  cfg = {};
  cfg.lead_s = std::nan("");
  EXPECT_FALSE(P1::create(cfg).has_value());
}

// A sinusoid with noise, periods over the search range: the period within 3 %, the rate predicted
// to within a fraction of itself that the noise explains.
TEST(BreathingPredictor, LearnsSinusoidPeriodAndRate) {
  for (double T : {2.5, 3.5, 4.0, 5.0, 7.0}) {
    P1 p = make1();
    Waveform w;
    w.period = T;
    Signal s(w);
    const double amp = 2.5, noise = 0.15;
    const FeedResult r = feed(p, s, amp, noise, 1.5 * T + 12.0, 8.0, 7);
    EXPECT_NEAR(r.q.period_s, T, 0.03 * T) << "T " << T;
    EXPECT_GT(r.q.correlation, 0.8);
    EXPECT_TRUE(r.q.on);
    EXPECT_GT(r.on_fraction, 0.95);
    // Noise 0.15 on amplitude 2.5 (SNR 17 in rms): the fit's rate error is a few %.
    EXPECT_LT(r.rate_error, 0.15) << "T " << T;
  }
}

// The asymmetric breathing with a period drifting by +-10 % over a minute: the harmonics (3) and
// the forgetting follow it; the rate error stays well under 1 (the ripple reduction below).
TEST(BreathingPredictor, FollowsNonSinusoidalDriftingBreathing) {
  P1 p = make1();
  Waveform w;
  w.period = 4.0;
  w.drift = 0.1;
  w.shape = 1;
  Signal s(w);
  const FeedResult r = feed(p, s, 2.0, 0.1, 60.0, 30.0, 11);
  EXPECT_TRUE(r.q.on);
  EXPECT_GT(r.on_fraction, 0.9);
  EXPECT_NEAR(r.q.period_s, w.T(s.t), 0.08 * w.T(s.t));
  EXPECT_LT(r.rate_error, 0.35);
  EXPECT_LT(r.q.error_ratio, 0.3);
}

// White noise and aperiodic motion (a random walk, a ramp with a step): never on, rate exactly 0.
TEST(BreathingPredictor, OffOnWhiteNoiseAndAperiodicMotion) {
  for (int kind = 0; kind < 3; ++kind) {
    for (unsigned seed = 1; seed <= 4; ++seed) {
      P1 p = make1();
      std::mt19937 rng(seed);
      std::normal_distribution<double> n(0.0, 1.0);
      double y = 0.0;
      int on = 0;
      for (int i = 0; i < 3000; ++i) {  // 60 s
        const double t = 0.02 * i;
        if (kind == 0) y = n(rng);
        if (kind == 1) y += 0.2 * n(rng);
        if (kind == 2) y = 0.05 * t + (t > 30.0 ? 2.0 : 0.0) + 0.05 * n(rng);
        p.update(t, P1::Vec(y), {true});
        if (p.quality().on) ++on;
        ASSERT_TRUE(p.rate().allFinite());
        if (!p.quality().on && p.quality().weight == 0.0) {
          ASSERT_EQ(p.rate()(0), 0.0);
        }
      }
      EXPECT_EQ(on, 0) << "kind " << kind << " seed " << seed;
    }
  }
}

// A breathing that stops: the prediction check fails and the feed-forward fades to 0.
TEST(BreathingPredictor, SwitchesOffWhenBreathingStops) {
  P1 p = make1();
  Waveform w;
  Signal s(w);
  (void)feed(p, s, 2.0, 0.05, 20.0, 1.0, 3);
  ASSERT_TRUE(p.quality().on);
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0.0, 0.05);
  for (int i = 0; i < 500; ++i) p.update(20.0 + 0.02 * i, P1::Vec(n(rng)), {true});
  EXPECT_FALSE(p.quality().on);
  EXPECT_EQ(p.quality().weight, 0.0);
  EXPECT_EQ(p.rate()(0), 0.0);
}

TEST(BreathingPredictor, NoAllocationPerCycleAndFiniteOnGarbage) {
  P1 p = make1();
  Waveform w;
  Signal s(w);
  (void)feed(p, s, 2.0, 0.05, 2.0, 1.0, 3);
  trocar::test::AllocationCounter count;
  double sink = 0.0;
  for (int i = 0; i < 1500; ++i) {
    const double y = i % 97 == 0 ? std::nan("") : (i % 89 == 0 ? 1e300 : 2.0 * s.value());
    p.update(s.t, P1::Vec(y), {i % 13 != 0});
    sink += p.rate()(0);
    s.advance(0.02);
  }
  EXPECT_EQ(count.count(), 0u);
  EXPECT_TRUE(std::isfinite(sink));
  EXPECT_TRUE(p.rate().allFinite());
  // A time going back or NaN is ignored.
  p.update(1.0, P1::Vec(0.0), {true});
  p.update(std::nan(""), P1::Vec(0.0), {true});
  EXPECT_TRUE(p.rate().allFinite());
}

// ---- The procedure on a synthetic plant with breathing ----------------------------------------

// The spot moves as uv0 + J q + dir px f(t), d0 = D - d2 + A f(t) (the organ breathing along the
// axis); the command acts over the next cycle (zero-order hold), the features carry noise.
struct Plant {
  Mat2<double> J{(Mat2<double>() << 300.0, 40.0, -30.0, 280.0).finished()};
  Vec2<double> uv0{150.0, 110.0};
  Vec2<double> q{0.0, 0.0};
  double d2{0.05}, D{0.085}, led_depth{0.04};
  double px{5.0}, A{0.0025};
  Vec2<double> dir{0.6, 0.8};
  double noise_px{0.2}, noise_d0{0.0001};
  Signal breath;
  std::mt19937 rng{17};
  explicit Plant(const Waveform& w) : breath(w) {}
  [[nodiscard]] Vec2<double> uv_true() const { return uv0 + J * q + dir * px * breath.value(); }
  [[nodiscard]] double d0_true() const { return D - d2 + A * breath.value(); }
  c::ProcedureInput observe() {
    std::normal_distribution<double> n(0.0, 1.0);
    c::ProcedureInput in;
    in.time_s = breath.t;
    in.spots = c::Seen::Passed;
    in.spot_uv = uv_true() + noise_px * Vec2<double>(n(rng), n(rng));
    if (d2 > led_depth) {
      in.leds = c::Seen::Passed;
      in.d0 = d0_true() + noise_d0 * n(rng);
    }
    return in;
  }
  void apply(const c::ProcedureOutput& o, double dt) {
    if (!o.stop) {
      q += Vec2<double>(o.velocity.wx, o.velocity.wy) * dt;
      d2 += o.velocity.vz * dt;
    }
    breath.advance(dt);
  }
};

struct Ripple {
  bool reached{false};
  double d0_pp{0.0};     // true d0: max - min over the scored window, m
  double uv_pp{0.0};     // true spot: largest distance from its mean, px
  double rate_err{1.0};  // rms(ff - true rate) / rms(true rate) of d0 over the window
  double img_rate_err{1.0};
  bool depth_on{false}, image_on{false};
  std::size_t allocations{0};
};

Ripple run_plant(const Waveform& w, bool ff, double settle_s, double score_s, double learn_s = 0.0) {
  c::ProcedureConfig cfg;
  cfg.image_width = 384;
  cfg.image_height = 288;
  cfg.spot_target = {191.5, 143.5};
  cfg.d0_target = 0.02;
  cfg.breathing_feedforward = ff;
  cfg.breathing_learn_s = learn_s;
  auto proc = c::RecoveryProcedure::create(cfg);
  EXPECT_TRUE(proc.has_value());
  Plant plant(w);
  Ripple r;
  const double dt = 0.02;
  double reached_at = -1.0;
  double d0_min = 1e9, d0_max = -1e9;
  std::vector<Vec2<double>> uvs;
  uvs.reserve(4000);
  double e2 = 0, t2 = 0, ie2 = 0, it2 = 0;
  trocar::test::AllocationCounter count;
  for (int i = 0; i < 6000; ++i) {
    const auto in = plant.observe();
    if (reached_at >= 0.0) count.reset();
    const auto out = proc->step(in);
    if (reached_at >= 0.0) r.allocations += count.count();
    EXPECT_TRUE(std::isfinite(out.velocity.wx) && std::isfinite(out.velocity.wy) &&
                std::isfinite(out.velocity.vz));
    if (reached_at < 0.0 && out.stage == c::Stage::Position) reached_at = in.time_s;
    if (reached_at >= 0.0 && in.time_s > reached_at + settle_s) {
      const double t = in.time_s;
      d0_min = std::min(d0_min, plant.d0_true());
      d0_max = std::max(d0_max, plant.d0_true());
      uvs.push_back(plant.uv_true());
      const double truth = plant.A * plant.breath.rate_at(0.5 * dt);
      e2 += (proc->depth_feedforward() - truth) * (proc->depth_feedforward() - truth);
      t2 += truth * truth;
      const Vec2<double> itruth = plant.dir * plant.px * plant.breath.rate_at(0.5 * dt);
      ie2 += (proc->image_feedforward() - itruth).squaredNorm();
      it2 += itruth.squaredNorm();
      if (t > reached_at + settle_s + score_s) break;
    }
    plant.apply(out, dt);
  }
  r.reached = reached_at >= 0.0;
  r.d0_pp = d0_max - d0_min;
  Vec2<double> mean = Vec2<double>::Zero();
  for (const auto& u : uvs) mean += u / static_cast<double>(uvs.size());
  for (const auto& u : uvs) r.uv_pp = std::max(r.uv_pp, (u - mean).norm());
  r.rate_err = t2 > 0 ? std::sqrt(e2 / t2) : 1.0;
  r.img_rate_err = it2 > 0 ? std::sqrt(ie2 / it2) : 1.0;
  r.depth_on = proc->depth_breathing().on;
  r.image_on = proc->image_breathing().on;
  return r;
}

// With the feed-forward the loop's residual is S(j w) (b - b_hat) instead of S(j w) b (S the
// sensitivity of the same feedback, K and k unchanged): the true ripple at rest shrinks by the
// relative error of the predicted rate. Bound: ripple_ff <= 1.5 eps ripple_raw + the noise's share
// (the feedback passes the measurement noise: 4 sigma peak-to-peak), eps measured on the run.
void check_reduction(const Waveform& w, double learn_s) {
  const double settle = 16.0, score = 3.0 * w.period;
  const Ripple raw = run_plant(w, false, settle, score);
  const Ripple ff = run_plant(w, true, settle, score, learn_s);
  ASSERT_TRUE(raw.reached);
  ASSERT_TRUE(ff.reached);
  EXPECT_TRUE(ff.depth_on);
  EXPECT_TRUE(ff.image_on);
  EXPECT_LT(ff.rate_err, 0.35);
  EXPECT_LT(ff.img_rate_err, 0.35);
  const double noise_d0 = 4.0 * 0.0001, noise_px = 4.0 * 0.2;
  EXPECT_LE(ff.d0_pp, 1.5 * ff.rate_err * raw.d0_pp + noise_d0)
      << "raw " << raw.d0_pp << " ff " << ff.d0_pp << " eps " << ff.rate_err;
  EXPECT_LE(ff.uv_pp, 1.5 * ff.img_rate_err * raw.uv_pp + noise_px)
      << "raw " << raw.uv_pp << " ff " << ff.uv_pp << " eps " << ff.img_rate_err;
  // The reduction is real: at least a factor 2 on the depth.
  EXPECT_LT(ff.d0_pp, 0.5 * raw.d0_pp);
  EXPECT_EQ(ff.allocations, 0u);
}

TEST(ProcedureBreathing, FeedForwardReducesRippleSinusoid) {
  Waveform w;
  w.period = 4.0;
  check_reduction(w, 8.0);
}

TEST(ProcedureBreathing, FeedForwardReducesRippleNonSinusoidalDrifting) {
  Waveform w;
  w.period = 3.6;
  w.drift = 0.1;
  w.shape = 1;
  check_reduction(w, 0.0);
}

// No breathing (the organ at rest): the predictor stays off, the commands are the feedback's alone.
TEST(ProcedureBreathing, NoBreathingNoFeedForward) {
  Waveform w;
  c::ProcedureConfig cfg;
  Plant plant(w);
  plant.px = 0.0;
  plant.A = 0.0;
  cfg.image_width = 384;
  cfg.image_height = 288;
  cfg.spot_target = {191.5, 143.5};
  cfg.breathing_feedforward = true;
  cfg.breathing_learn_s = 3.0;
  auto proc = c::RecoveryProcedure::create(cfg);
  ASSERT_TRUE(proc.has_value());
  bool reached = false;
  for (int i = 0; i < 2000; ++i) {
    const auto out = proc->step(plant.observe());
    EXPECT_FALSE(proc->image_breathing().on);
    EXPECT_FALSE(proc->depth_breathing().on);
    EXPECT_EQ(proc->depth_feedforward(), 0.0);
    reached = reached || out.stage == c::Stage::Position;
    plant.apply(out, 0.02);
  }
  EXPECT_TRUE(reached);
}

}  // namespace breathing_test

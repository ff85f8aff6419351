// Quality evaluation of the marker detector on the interlaced endoscope simulator: frames with
// breathing, camera motion, the centre highlight, speckles, marker-less instruments and noise;
// recall of visible markers, false markers and centroid errors per category.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <vector>

#include "trocar/sim/endoscope.hpp"
#include "trocar/vision/marker_detector.hpp"

namespace trocar::test {

/// Figures of one category (lasers or LEDs) over a run.
struct CategoryQuality {
  int visible{0};              ///< visible truth markers
  int found{0};                ///< of which a passing blob lies within the gate
  int false_markers{0};        ///< passing blobs near no drawn truth marker
  std::vector<double> errors;  ///< centroid errors of the found ones, px
  /// NaN when nothing was visible, so that a test cannot pass on an empty category.
  [[nodiscard]] double recall() const {
    return visible > 0 ? static_cast<double>(found) / visible : std::numeric_limits<double>::quiet_NaN();
  }
  /// +inf when nothing was found, so that an error bound cannot pass without detections.
  [[nodiscard]] double quantile(double q) const {
    if (errors.empty()) return std::numeric_limits<double>::infinity();
    std::vector<double> e = errors;
    const auto k = static_cast<std::size_t>(q * static_cast<double>(e.size() - 1));
    std::nth_element(e.begin(), e.begin() + static_cast<std::ptrdiff_t>(k), e.end());
    return e[k];
  }
};

struct SimQuality {
  std::array<CategoryQuality, 3> cat{};  ///< lasers, LEDs, lasers whose centre pixel is saturated
  int frames{0};
  int safety_stops{0};          ///< frames with all four spots visible and found whose laser_centre() stopped
  int stops_on_missed_spot{0};  ///< stops (the paper's rule) on frames where a visible spot was missed
  int frames_with_visible_laser{0};
  std::vector<double> centre_errors;  ///< |centre - truth mean of visible spots| when all 4 are visible
};

/// A scenario of the evaluation.
struct SimScenario {
  const char* name{""};
  double camera_wobble_rad{0.0};  ///< amplitude of a 0.7 Hz camera rotation
  bool instrument{false};         ///< a marker-less instrument sweeping across
  double noise{2.0};
  double laser_peak{130.0};
  double led_peak{140.0};
  /// Speed of the instrument across the view, m/s (at ~0.1 m from the camera, 0.05 m/s is ~8 px
  /// per field: a fast stress case; 0.02 m/s, ~3 px per field, is a brisk surgical motion).
  double instrument_speed{0.05};
};

/// The marker-less instrument of the simulator scenarios: a shaft from the left of the view,
/// moving with `velocity` (m/s; it sweeps across the view).
inline sim::Cylinder sweeping_instrument(const Vec3<double>& velocity) {
  sim::Cylinder c;
  c.tip = Vec3<double>(-0.045, 0.012, 0.1);
  c.axis = Vec3<double>(-0.3, -1.0, -1.2).normalized();
  c.velocity = velocity;
  return c;
}

/// The default PAL scene (breathing, the highlight, speckles, noise 2) with the marker-less
/// instrument sweeping at 0.05 m/s (~8 px per field: combing along its edges): the frames on
/// which the exactness tests compare two paths of the detector.
inline Result<sim::EndoscopeScene> fast_instrument_scene(std::uint64_t seed) {
  auto scene = sim::EndoscopeScene::make_default(seed);
  if (scene) scene->set_instruments({sweeping_instrument(Vec3<double>(0.05, -0.004, 0.0))});
  return scene;
}

/// Renders `frames` frames of the default PAL scene (seed) under `sc` and scores the detector.
inline SimQuality evaluate_on_sim(const SimScenario& sc, int frames, std::uint64_t seed,
                                  vision::MarkerDetectorConfig cfg = {}) {
  SimQuality q;
  sim::EndoscopeConfig ec;
  ec.noise_sigma = sc.noise;
  ec.lasers.peak = sc.laser_peak;
  ec.leds.peak = sc.led_peak;
  auto scene = sim::EndoscopeScene::make_default(seed, ec);
  if (!scene) {
    std::printf("scene failed: %s\n", scene.error().message);
    return q;
  }
  const Pose3<double> T0 = scene->camera().T_world_cam();
  if (sc.camera_wobble_rad > 0.0) {
    const double a = sc.camera_wobble_rad;
    scene->set_camera_trajectory([T0, a](double t) {
      Pose3<double> T = T0;
      T.linear() =
          T0.linear() *
          (Eigen::AngleAxisd(a * std::sin(2 * std::numbers::pi * 0.7 * t), Vec3<double>::UnitY()) *
           Eigen::AngleAxisd(0.6 * a * std::cos(2 * std::numbers::pi * 0.45 * t), Vec3<double>::UnitX()))
              .toRotationMatrix();
      return T;
    });
  }
  // The instrument sweeps 8 cm across the view (left to right, slightly upwards), then restarts.
  const double sweep_s = 0.08 / std::max(sc.instrument_speed, 1e-3);
  if (sc.instrument)
    scene->set_instruments({sweeping_instrument(sc.instrument_speed * Vec3<double>(1.0, -0.08, 0.0))});
  const auto& K = scene->camera().intrinsics();
  Image<std::uint8_t> img(K.width, K.height);
  auto det = vision::MarkerDetector<std::uint8_t>::create(cfg);
  if (!det) return q;
  for (int f = 0; f < frames; ++f) {
    // The tip is at start + v t: start - v (t - phase) puts it at start + v phase, so the
    // instrument restarts from the left every sweep_s seconds.
    const double t = 0.04 * f;
    if (sc.instrument) {
      auto ins = scene->instruments();
      const double phase = std::fmod(t, sweep_s);
      ins[0].tip = Vec3<double>(-0.045, 0.012, 0.1) - (t - phase) * ins[0].velocity;
      scene->set_instruments(ins);
    }
    sim::FrameTruth truth;
    if (auto st = scene->render(t, img.view(), &truth); !st) {
      std::printf("render failed: %s\n", st.error().message);
      continue;
    }
    auto d = det->detect(img.cview());
    if (!d) {
      std::printf("detect failed: %s\n", d.error().message);
      continue;
    }
    // With temporal confirmation the first frame passes nothing (documented latency): not scored.
    if (f == 0 && cfg.confirm_radius > 0.0) continue;
    ++q.frames;
    const auto saturated_at = [&](const Vec2<double>& uv, Field f) {
      int x = static_cast<int>(std::lround(uv.x())), y = static_cast<int>(std::lround(uv.y()));
      if ((y & 1) != first_row(f)) ++y;
      if (x < 0 || y < 0 || x >= img.width() || y >= img.height()) return false;
      return img(x, y) >= 255;
    };
    // `extent`: a marker's light reaches `extent` radii (2 for a laser's 1-sigma radius, 1 for an LED's
    // disc).
    const auto score = [&](std::span<const vision::Blob> blobs, const auto& markers, double extent,
                           CategoryQuality& cq_clear, CategoryQuality& cq_sat) {
      std::vector<bool> used(blobs.size(), false);
      for (const auto& m : markers) {
        if (!m.visible) continue;
        CategoryQuality& cq = saturated_at(m.uv, m.field) ? cq_sat : cq_clear;
        ++cq.visible;
        const double gate = std::max(3.0, 1.5 * m.radius_px);
        double best = gate;
        int bi = -1;
        for (std::size_t i = 0; i < blobs.size(); ++i) {
          if (!blobs[i].snr_passed || used[i]) continue;  // one blob explains one marker
          const double e = (blobs[i].centre - m.uv).norm();
          if (e < best) {
            best = e;
            bi = static_cast<int>(i);
          }
        }
        if (bi < 0 && std::getenv("TROCAR_EVAL_VERBOSE")) {
          double nb = 1e9;
          int nn = 0;
          for (const auto& b : blobs)
            if ((b.centre - m.uv).norm() < nb) {
              nb = (b.centre - m.uv).norm();
              nn = b.pixel_count;
            }
          std::printf("f%d missed%s (%.1f,%.1f) r %.1f nearest blob %.1f px away, %d px\n", f,
                      &cq == &cq_sat ? " (centre saturated)" : "", m.uv.x(), m.uv.y(), m.radius_px, nb, nn);
        }
        if (bi >= 0) {
          if (std::getenv("TROCAR_EVAL_VERBOSE"))
            std::printf("true  n=%d el=%.2f bbox %dx%d\n", blobs[static_cast<std::size_t>(bi)].pixel_count,
                        blobs[static_cast<std::size_t>(bi)].elongation,
                        blobs[static_cast<std::size_t>(bi)].bbox.width,
                        blobs[static_cast<std::size_t>(bi)].bbox.height);
          ++cq.found;
          used[static_cast<std::size_t>(bi)] = true;
          cq.errors.push_back(best);
        }
      }
      for (std::size_t i = 0; i < blobs.size(); ++i) {
        if (!blobs[i].snr_passed || used[i]) continue;
        // The category of a false blob: whether its own centre pixel is saturated.
        CategoryQuality& cq = saturated_at(blobs[i].centre, blobs[i].field) ? cq_sat : cq_clear;
        // A passing blob is false unless it lies on a drawn (perhaps partly covered) marker: its
        // centre inside the marker's light plus the filter's 2-px support.
        bool on_drawn = false;
        for (const auto& m : markers)
          if (m.drawn && (blobs[i].centre - m.uv).norm() < extent * m.radius_px + 2.0) on_drawn = true;
        if (!on_drawn) {
          ++cq.false_markers;
          if (std::getenv("TROCAR_EVAL_VERBOSE"))
            std::printf("false frame %d f%d (%.1f,%.1f) n=%d el=%.2f bbox %dx%d\n", f,
                        static_cast<int>(blobs[i].field), blobs[i].centre.x(), blobs[i].centre.y(),
                        blobs[i].pixel_count, blobs[i].elongation, blobs[i].bbox.width, blobs[i].bbox.height);
        }
      }
    };
    const int found_before = q.cat[0].found + q.cat[2].found;
    score(*d->passing_lasers(), truth.lasers, 2.0, q.cat[0], q.cat[2]);
    const int lasers_found = q.cat[0].found + q.cat[2].found - found_before;
    score(*d->passing_leds(), truth.leds, 1.0, q.cat[1], q.cat[2]);
    if (truth.visible_lasers > 0) ++q.frames_with_visible_laser;
    auto c = d->laser_centre();
    if (!c) {
      // The paper's rule stops whenever a spot is missed (counted in recall): an unjustified stop
      // is one where all four spots were visible and found.
      if (truth.visible_lasers == 4 && lasers_found == 4) ++q.safety_stops;
      if (truth.visible_lasers == 4 && lasers_found < 4) ++q.stops_on_missed_spot;
    } else if (truth.visible_lasers == 4) {
      q.centre_errors.push_back((c->uv - truth.laser_centre_uv).norm());
    }
  }
  return q;
}

inline void print_quality(const char* name, const SimQuality& q) {
  const char* names[3] = {"lasers", "LEDs", "markers centred in saturation"};
  for (int k = 0; k < 3; ++k) {
    const auto& c = q.cat[static_cast<std::size_t>(k)];
    std::printf("| %s | %s | %d | %.2f %% | %d | %.3f | %.3f |\n", name, names[k], c.visible,
                100.0 * c.recall(), c.false_markers, c.quantile(0.5), c.quantile(0.95));
  }
  std::printf("%s: %d of %d frames stopped by the S/N rule on a missed spot, %d unjustified stops\n", name,
              q.stops_on_missed_spot, q.frames, q.safety_stops);
}

}  // namespace trocar::test

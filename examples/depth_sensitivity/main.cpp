// Reproduces Fig. 8 of Krupa et al. 2003: the standard deviation sigma_d0 of the cross-ratio depth
// against the pixel noise sigma_p, for several angles between the optical axis and the tool, depths
// d0 and camera distances dC; first order (trocar::geometry::depth_sensitivity) and Monte Carlo.
// Writes depth_sensitivity_fig8.png, depth_sensitivity_trends.png and depth_sensitivity.txt.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <trocar/geometry/cross_ratio.hpp>
#include <trocar/opencv/plot.hpp>
#include <trocar/sim/camera.hpp>
#include <vector>

namespace {

namespace g = trocar::geometry;
constexpr double kDeg = 3.14159265358979323846 / 180.0;

struct Config {
  double angle_deg, d0_mm, dc_mm;
};

g::SensitivityConfig<double> to_si(const Config& c) {
  g::SensitivityConfig<double> s;
  s.angle = c.angle_deg * kDeg;
  s.d0 = c.d0_mm * 1e-3;
  s.camera_distance = c.dc_mm * 1e-3;
  return s;
}

std::string label(const Config& c) {
  char buf[96];
  std::snprintf(buf, sizeof(buf), "%g deg, d0 %g mm, dC %g mm", c.angle_deg, c.d0_mm, c.dc_mm);
  return buf;
}

// Monte Carlo standard deviation of d0 (mm) under isotropic noise sigma_p on the four points.
double monte_carlo_sigma_mm(const g::AxisImage<double>& im, const g::LedSpacing<double>& sp, double d0,
                            double sigma_p, std::mt19937& rng, int trials, int* refused) {
  std::normal_distribution<double> n(0.0, sigma_p);
  g::DepthOptions<double> opt;
  opt.max_line_distance = 50.0;  // measure the estimator, not the collinearity gate
  double s2 = 0.0;
  int used = 0;
  for (int t = 0; t < trials; ++t) {
    g::AxisImage<double> x = im;
    for (auto* p : {&x.spot, &x.led1, &x.led2, &x.led3}) *p += trocar::Vec2<double>(n(rng), n(rng));
    const auto m = g::measure_depth<double>(x, sp, opt);
    if (!m) {
      ++*refused;
      continue;
    }
    s2 += (m->d0 - d0) * (m->d0 - d0);
    ++used;
  }
  return used > 0 ? 1e3 * std::sqrt(s2 / used) : std::nan("");
}

}  // namespace

int main() {
  // Camera and tool: the paper gives neither the endoscope's focal length nor the LED spacing, so
  // the example assumes a PAL camera with a 57 degree horizontal field of view (fx = 703 px) and
  // LEDs 10 mm and 20 mm behind the first one.
  const auto K = trocar::sim::pal_intrinsics<double>(1.0);
  const trocar::Mat3<double> A = K.A();
  const auto sp = *g::LedSpacing<double>::create(0.010, 0.020);
  std::mt19937 rng(2003);

  const std::vector<Config> shown = {{60, 10, 50},  {60, 10, 100}, {60, 10, 150}, {60, 30, 100},
                                     {60, 50, 100}, {30, 30, 100}, {90, 30, 100}};
  const std::vector<double> sig = {0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0};
  trocar::plot::Figure fig(900, 620);
  fig.title("Fig. 8: sigma_d0 vs sigma_p (lines: first order, dots: Monte Carlo)")
      .xlabel("sigma_p (pixels)")
      .ylabel("sigma_d0 (mm)");
  std::ostringstream mc_table;
  int refused_total = 0, trials_total = 0;
  double worst_mc_ratio_dev = 0.0;
  for (std::size_t k = 0; k < shown.size(); ++k) {
    const auto c = to_si(shown[k]);
    const auto scene = g::make_sensitivity_scene<double>(A, c, sp);
    const auto slope = g::depth_sensitivity<double>(A, c, sp);
    if (!scene || !slope) {
      std::fprintf(stderr, "configuration %s: %s\n", label(shown[k]).c_str(),
                   scene ? slope.error().message : scene.error().message);
      return 1;
    }
    std::vector<double> first(sig.size()), mc_x, mc_y;
    if (!g::depth_sigma_curve<double>(A, c, sp, sig, first)) return 1;
    for (double& v : first) v *= 1e3;
    for (double s : {0.25, 0.5, 1.0, 1.5, 2.0}) {
      int refused = 0;
      const int trials = 4000;
      const double mc = monte_carlo_sigma_mm(scene->image, sp, c.d0, s, rng, trials, &refused);
      refused_total += refused;
      trials_total += trials;
      mc_x.push_back(s);
      mc_y.push_back(mc);
      const double ratio = mc / (1e3 * *slope * s);
      if (s <= 0.5) worst_mc_ratio_dev = std::max(worst_mc_ratio_dev, std::abs(ratio - 1.0));
      char buf[160];
      std::snprintf(
          buf, sizeof(buf), "  %-30s sigma_p %.2f px: first order %6.3f mm, Monte Carlo %6.3f mm (%.2fx)%s\n",
          label(shown[k]).c_str(), s, 1e3 * *slope * s, mc, ratio, refused ? " [some trials refused]" : "");
      mc_table << buf;
    }
    const cv::Scalar col = trocar::plot::palette(k);
    trocar::plot::Series line{sig, first, label(shown[k]), col, trocar::plot::Style::Line, 2};
    trocar::plot::Series dots{mc_x, mc_y, "", col, trocar::plot::Style::Scatter, 1};
    fig.add(line).add(dots);
  }
  const bool ok1 = static_cast<bool>(fig.save("depth_sensitivity_fig8.png"));

  // The sensitivity over a grid of "standard" configurations, and its trends.
  const std::vector<double> angles = {45, 60, 75, 90}, d0s = {10, 20, 30, 40, 50},
                            dcs = {50, 75, 100, 125, 150};
  std::ostringstream grid;
  double smin = 1e9, smax = 0.0;
  int in_range = 0, total = 0, sub_in = 0, sub_total = 0, dc_monotone = 0, d0_monotone = 0, dc_checks = 0,
      d0_checks = 0;
  std::string d0_exceptions;
  std::vector<std::vector<double>> vs_dc(d0s.size());  // at 60 degrees, for the trend plot
  for (double a : angles) {
    for (std::size_t i = 0; i < d0s.size(); ++i) {
      double prev = -1.0;
      for (double dc : dcs) {
        const auto s = g::depth_sensitivity<double>(A, to_si({a, d0s[i], dc}), sp);
        if (!s) continue;
        const double mm = 1e3 * *s;
        smin = std::min(smin, mm);
        smax = std::max(smax, mm);
        ++total;
        if (mm >= 0.4 && mm <= 3.0) ++in_range;
        if (dc <= 100 && d0s[i] <= 30) {
          ++sub_total;
          if (mm >= 0.4 && mm <= 3.0) ++sub_in;
        }
        if (prev >= 0.0) {
          ++dc_checks;
          if (mm > prev) ++dc_monotone;
        }
        prev = mm;
        if (a == 60) vs_dc[i].push_back(mm);
        char buf[96];
        std::snprintf(buf, sizeof(buf), "  %4.0f deg  d0 %3.0f mm  dC %4.0f mm : %6.3f mm/px\n", a, d0s[i],
                      dc, mm);
        grid << buf;
      }
    }
    for (double dc : dcs) {
      double prev = -1.0;
      for (double d0 : d0s) {
        const auto s = g::depth_sensitivity<double>(A, to_si({a, d0, dc}), sp);
        if (!s) continue;
        if (prev >= 0.0) {
          ++d0_checks;
          if (*s > prev) {
            ++d0_monotone;
          } else {
            char buf[96];
            std::snprintf(buf, sizeof(buf), " (%g deg, dC %g mm, d0 %g mm)", a, dc, d0);
            d0_exceptions += buf;
          }
        }
        prev = *s;
      }
    }
  }
  trocar::plot::Figure trend(900, 620);
  trend.title("Sensitivity s_sigma = d sigma_d0 / d sigma_p at 60 deg (paper: 0.4 to 3 mm/px)")
      .xlabel("dC, camera to laser spot (mm)")
      .ylabel("s_sigma (mm per pixel)");
  for (std::size_t i = 0; i < d0s.size(); ++i) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "d0 = %g mm", d0s[i]);
    if (vs_dc[i].size() == dcs.size()) trend.line_markers(dcs, vs_dc[i], buf);
  }
  const cv::Scalar grey(120, 120, 120);
  trend.add({dcs, std::vector<double>(dcs.size(), 0.4), "paper range 0.4 - 3 mm/px", grey,
             trocar::plot::Style::Line, 1});
  trend.add({dcs, std::vector<double>(dcs.size(), 3.0), "", grey, trocar::plot::Style::Line, 1});
  const bool ok2 = static_cast<bool>(trend.save("depth_sensitivity_trends.png"));

  // The paper's typical case: sigma_p = 0.5 px gives sigma_d0 = 1 mm.
  const double typical = 1e3 * *g::depth_sensitivity<double>(A, to_si({60, 30, 100}), sp) * 0.5;
  const bool trends = dc_monotone == dc_checks && d0_checks > 0 && d0_monotone >= (9 * d0_checks) / 10;
  const bool overlap = smin <= 3.0 && smax >= 0.4;

  std::ofstream txt("depth_sensitivity.txt");
  txt << "Cross-ratio depth sensitivity (Krupa et al. 2003, Fig. 8) reproduced with trocar\n"
      << "camera: PAL 768x572, fx = fy = " << K.fx
      << " px (57 deg horizontal FOV; the paper gives no focal length)\n"
      << "LEDs: P1P2 = 10 mm, P1P3 = 20 mm (assumed; not given in the paper); spot on the optical axis\n\n"
      << "First order vs Monte Carlo (4000 trials per point, equal noise on spot and LEDs):\n"
      << mc_table.str() << "worst |MC / first order - 1| for sigma_p <= 0.5 px: " << worst_mc_ratio_dev
      << "\n"
      << "trials refused by measure_depth (spot beyond the vanishing point etc.): " << refused_total << " of "
      << trials_total << "\n\n"
      << "Sensitivity s_sigma over 45-90 deg, d0 10-50 mm, dC 50-150 mm (mm of sigma_d0 per px of sigma_p):\n"
      << grid.str() << "\n"
      << "range: " << smin << " to " << smax << " mm/px; " << in_range << " of " << total
      << " configurations inside the paper's [0.4, 3] mm/px\n"
      << "grows with dC: " << dc_monotone << "/" << dc_checks << " steps; grows with d0: " << d0_monotone
      << "/" << d0_checks << " steps" << (d0_exceptions.empty() ? "" : "; smaller at") << d0_exceptions
      << (d0_exceptions.empty() ? "" : " where the LEDs come close to the camera") << "\n"
      << "typical case (60 deg, d0 30 mm, dC 100 mm) at sigma_p = 0.5 px: sigma_d0 = " << typical
      << " mm (paper: about 1 mm)\n\n"
      << "verdict: "
      << (overlap && trends ? "AGREES with the paper in kind: " : "DOES NOT AGREE with the paper: ")
      << "s_sigma grows with dC and d0 and spans " << smin << "-" << smax
      << " mm/px against the paper's 0.4-3 mm/px; with dC <= 100 mm and d0 <= 30 mm " << sub_in << " of "
      << sub_total
      << " configurations fall inside the paper's interval. Absolute values scale with the focal length and "
         "the LED spacing, which the paper does not give.\n";
  std::printf(
      "depth_sensitivity: s_sigma %.2f-%.2f mm/px (%d/%d in [0.4, 3]); typical sigma_d0 %.2f mm at 0.5 px; "
      "%s\n",
      smin, smax, in_range, total, typical,
      ok1 && ok2 ? "wrote depth_sensitivity_fig8.png, depth_sensitivity_trends.png, depth_sensitivity.txt"
                 : "PNG write FAILED");
  return ok1 && ok2 ? 0 : 1;
}

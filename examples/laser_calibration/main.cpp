// Gras 2016 §III in simulation: the whole laser calibration chain (stereoscope on robot 1, laser on
// robot 2; hand-eye from time-matched samples, base-to-base eq. (2)-(3), pivot, laser axis eq. (4),
// grid compensation eq. (5)) and the laser targeting error of stereo points. Writes
// laser_calibration.txt (summary) and laser_calibration.png (targeting errors, sorted).
#include <algorithm>
#include <cstdio>
#include <string>
#include <trocar/opencv/plot.hpp>
#include <vector>

#include "laser_chain.hpp"

namespace ex = trocar::example;

int main() {
  ex::ChainConfig cfg;
  const auto r = ex::run_chain(cfg);
  if (!r) {
    std::fprintf(stderr, "laser_calibration: %s\n", std::string(r.error().message).c_str());
    return 1;
  }
  const double mm = 1e3, deg = 1.0 / ex::kDeg;
  char buf[4096];
  std::snprintf(
      buf, sizeof(buf),
      "laser_calibration (Gras 2016 §III, simulated)\n"
      "noise: robot readback %.2f mm / %.3f deg per axis at %.0f Hz, timestamp jitter +-%.1f ms,\n"
      "       kinematic error field %.1f mm per m (sigma of each entry);\n"
      "       stereoscope f = %.0f px, baseline %.1f mm (calibrated %.1f %% long, disparity bias %.1f px), "
      "%.1f px,\n"
      "       %.0f Hz, clock offset %.1f ms; working distance %.0f mm; laser alignment %.2f mm across the "
      "beam\n"
      "1 hand-eye (Daniilidis, %zu stereo frames, %zu matched, %zu refused): %.3f deg, %.3f mm\n"
      "2 base-to-base (%d samples): %.4f deg, %.3f mm; per-sample translation RMS %.3f mm (paper: < 0.2 mm)\n"
      "3 pivot (%d poses): tip %.3f mm, pivot %.3f mm, RMSE %.3f mm\n"
      "4 laser axis (%d poses): direction %.3f deg (eq. (4) with the nominal tip: %.3f deg; flange z: %.3f "
      "deg),\n"
      "  beam at 10 cm off the true beam by %.3f mm\n"
      "5 grid (%dx%d, %.0f mm; %d shots per corner): corners %.3f mm RMS from truth, T_error fit RMS %.3f "
      "mm\n"
      "6 targeting (%d targets, heights +-10 mm):\n"
      "  full chain with T_error:      median %.2f mm, 95 %% %.2f mm, max %.2f mm (goal: < 2 mm)\n"
      "  without grid compensation:    median %.2f mm, 95 %% %.2f mm, max %.2f mm\n"
      "  laser along the flange z axis: median %.2f mm, 95 %% %.2f mm, max %.2f mm\n",
      cfg.robot_sigma_t * mm, cfg.robot_sigma_r * deg, cfg.robot_rate_hz, cfg.jitter_s * mm,
      cfg.robot_distortion * mm, cfg.focal_px, cfg.baseline_m * mm, cfg.baseline_bias * 100,
      cfg.disparity_bias_px, cfg.pixel_sigma, cfg.camera_rate_hz, cfg.camera_clock_offset_s * mm,
      cfg.working_distance_m * mm, cfg.align_sigma_m * mm, r->camera_frames, r->matched, r->refused,
      r->hand_eye_rot * deg, r->hand_eye_trans * mm, cfg.base_samples, r->b2b_rot * deg, r->b2b_trans * mm,
      r->b2b_rms * mm, cfg.pivot_poses, r->pivot_tip * mm, r->pivot_point * mm, r->pivot_rmse * mm,
      cfg.laser_poses, r->laser_dir * deg, r->eq4_dir * deg, r->nominal_dir * deg, r->laser_origin * mm,
      cfg.grid_rows, cfg.grid_cols, cfg.grid_spacing_m * mm, cfg.corner_shots, r->corner_err * mm,
      r->t_error_rms * mm, cfg.targets, ex::quantile(r->err_final, 0.5) * mm,
      ex::quantile(r->err_final, 0.95) * mm, ex::quantile(r->err_final, 1.0) * mm,
      ex::quantile(r->err_no_compensation, 0.5) * mm, ex::quantile(r->err_no_compensation, 0.95) * mm,
      ex::quantile(r->err_no_compensation, 1.0) * mm, ex::quantile(r->err_nominal_laser, 0.5) * mm,
      ex::quantile(r->err_nominal_laser, 0.95) * mm, ex::quantile(r->err_nominal_laser, 1.0) * mm);
  std::fputs(buf, stdout);
  if (std::FILE* f = std::fopen("laser_calibration.txt", "w")) {
    std::fputs(buf, f);
    std::fclose(f);
  }
  const auto sorted_mm = [&](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    for (double& x : v) x *= mm;
    return v;
  };
  std::vector<double> rank(r->err_final.size());
  for (std::size_t i = 0; i < rank.size(); ++i) rank[i] = 100.0 * static_cast<double>(i + 1) / rank.size();
  trocar::plot::Figure fig;
  fig.title("Laser targeting error, Gras 2016 chain (simulated)")
      .xlabel("targets below (%)")
      .ylabel("error (mm)")
      .line(rank, sorted_mm(r->err_final), "full chain with T_error")
      .line(rank, sorted_mm(r->err_no_compensation), "without grid compensation")
      .line(rank, sorted_mm(r->err_nominal_laser), "laser along flange z")
      .line({0.0, 100.0}, {2.0, 2.0}, "paper: 2 mm", 1);
  if (!fig.save("laser_calibration.png")) std::fprintf(stderr, "laser_calibration: cannot write the PNG\n");
  return 0;
}

// Krupa 2003 Fig. 12: damping ratio of the spot-centring loop over the organ surface for a
// Jacobian identified once at the image centre, on an ellipsoid cavity; the camera's field of view
// is the black rectangle. Writes stability_map.png (nominal camera) and stability_map_60deg.png
// (endoscope turned by 60 deg after identification), and prints a summary.
#include <cmath>
#include <cstdio>
#include <numbers>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <trocar/control/stability.hpp>
#include <vector>

namespace c = trocar::control;
using trocar::Mat3;
using trocar::Vec2;
using trocar::Vec3;

namespace {

constexpr int kW = 768, kH = 572;

c::PointingRig<double> make_rig() {
  c::PointingRig<double> rig;
  const double f = 0.5 * kW / std::tan(0.5);
  rig.A << f, 0.0, 0.5 * (kW - 1), 0.0, f, 0.5 * (kH - 1), 0.0, 0.0, 1.0;
  rig.trocar_cam = Vec3<double>(0.05, -0.04, 0.0);
  rig.cavity.centre = Vec3<double>(0.0, 0.0, 0.05);
  rig.cavity.semi_axes = Vec3<double>(0.15, 0.12, 0.10);
  return rig;
}

Mat3<double> aim(const c::PointingRig<double>& rig, const Vec2<double>& uv) {
  const Vec3<double> ray = (rig.A.inverse() * Vec3<double>(uv.x(), uv.y(), 1.0)).normalized();
  const auto p = c::cavity_hit<double>(rig.cavity, Vec3<double>::Zero(), ray);
  return c::tool_frame_towards<double>(Mat3<double>::Identity(), p->p_cam - rig.trocar_cam);
}

// Paints zeta for the tool aimed at each pixel of an extended view (scale x the image) and returns
// the smallest zeta inside the image.
double paint(const c::PointingRig<double>& rig, double turn, const std::string& path) {
  const double ext = 2.0;  // the map covers the image and one image width / height on each side
  const int cols = 240, rows = 180;
  const double u0 = -ext * kW * 0.5, u1 = kW * (1.0 + 0.5 * ext), v0 = -ext * kH * 0.5,
               v1 = kH * (1.0 + 0.5 * ext);
  const Mat3<double> R0 = aim(rig, Vec2<double>(0.5 * (kW - 1), 0.5 * (kH - 1)));
  const auto J_hat = c::organ_pointing_jacobian<double>(rig, R0);
  cv::Mat img(rows, cols, CV_8UC3, cv::Scalar(200, 200, 200));
  double min_in = 1.0;
  int unsafe = 0, valid = 0;
  const Mat3<double> A_inv = rig.A.inverse();
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < cols; ++i) {
      const Vec2<double> uv(u0 + (u1 - u0) * i / (cols - 1), v0 + (v1 - v0) * j / (rows - 1));
      const Vec3<double> ray = (A_inv * Vec3<double>(uv.x(), uv.y(), 1.0)).normalized();
      const auto p = c::cavity_hit<double>(rig.cavity, Vec3<double>::Zero(), ray);
      if (!p) continue;
      Mat3<double> R = c::tool_frame_towards<double>(R0, p->p_cam - rig.trocar_cam);
      const auto rig_t = c::rotate_camera<double>(rig, turn, &R);
      const auto J = c::organ_pointing_jacobian<double>(rig_t, R);
      if (!J) continue;
      const auto d = c::loop_damping<double>(*J, *J_hat);
      if (!d) continue;
      ++valid;
      const double z = d->zeta;
      if (z < 0.5) ++unsafe;
      if (uv.x() >= 0 && uv.x() < kW && uv.y() >= 0 && uv.y() < kH) min_in = std::min(min_in, z);
      // zeta >= 0.5: green shades (darker = less damped); below: red; unstable: dark red.
      cv::Vec3b col;
      if (!d->stable)
        col = cv::Vec3b(0, 0, 110);
      else if (z < 0.5)
        col = cv::Vec3b(60, 60, 230);
      else
        col = cv::Vec3b(static_cast<uchar>(80 + 150 * (1 - z)), static_cast<uchar>(120 + 270 * (z - 0.5)),
                        static_cast<uchar>(80 + 150 * (1 - z)));
      img.at<cv::Vec3b>(j, i) = col;
    }
  cv::Mat big;
  cv::resize(img, big, cv::Size(cols * 3, rows * 3), 0, 0, cv::INTER_NEAREST);
  const auto px = [&](double u, double v) {
    return cv::Point(static_cast<int>(3 * (u - u0) / (u1 - u0) * (cols - 1)),
                     static_cast<int>(3 * (v - v0) / (v1 - v0) * (rows - 1)));
  };
  cv::rectangle(big, px(0, 0), px(kW, kH), cv::Scalar(0, 0, 0), 2);
  cv::putText(big, "zeta of J_omega Jhat^-1 (green >= 0.5, red < 0.5); black: field of view",
              cv::Point(8, 20), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1);
  cv::imwrite(path, big);
  std::printf(
      "%-26s camera turned %5.1f deg: min zeta in the image %.3f; %d of %d map samples with zeta < 0.5\n",
      path.c_str(), turn * 180.0 / std::numbers::pi, min_in, unsafe, valid);
  return min_in;
}

}  // namespace

int main() {
  const auto rig = make_rig();
  paint(rig, 0.0, "stability_map.png");
  paint(rig, std::numbers::pi / 3.0, "stability_map_60deg.png");
  return 0;
}

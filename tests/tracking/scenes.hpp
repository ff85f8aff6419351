// Scenes of the tracking tests: the photographs of Debian's python3-skimage (the same set as the
// markers module's real scenes, tests/markers/real_scenes.hpp) as tissue, and random instrument
// poses through insertion points outside the view, seeded.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "trocar/core/image.hpp"
#include "trocar/core/random.hpp"
#include "trocar/sim/camera.hpp"
#include "trocar/sim/instrument_view.hpp"

namespace trocar::test::tracking {

inline std::string photo_dir() {
  const char* env = std::getenv("TROCAR_PHOTO_DIR");
  return env != nullptr ? std::string(env) : std::string("/usr/lib/python3/dist-packages/skimage/data");
}

/// The photographs as float textures (those that could be read).
inline const std::vector<Image<float>>& photo_textures() {
  static const std::vector<Image<float>> bank = [] {
    std::vector<Image<float>> out;
    for (const char* n :
         {"astronaut.png", "camera.png", "coffee.png", "chelsea.png", "brick.png", "grass.png", "gravel.png",
          "motorcycle_left.png", "rocket.jpg", "retina.jpg", "coins.png", "ihc.png", "moon.png"}) {
      cv::Mat m = cv::imread(photo_dir() + "/" + n, cv::IMREAD_GRAYSCALE);
      if (m.empty()) continue;
      cv::GaussianBlur(m, m, cv::Size(0, 0), 0.8);  // the optics
      Image<float> t(m.cols, m.rows);
      for (int y = 0; y < m.rows; ++y)
        for (int x = 0; x < m.cols; ++x) t(x, y) = static_cast<float>(m.at<std::uint8_t>(y, x));
      out.push_back(std::move(t));
    }
    return out;
  }();
  return bank;
}

/// The camera of the tests: 720 x 480 (the paper's digitiser), 70 degrees across.
inline sim::PinholeCamera<double> test_camera(const Pose3d& T_world_cam = Pose3d::Identity()) {
  return *sim::PinholeCamera<double>::create(sim::make_intrinsics<double>(720, 480, 70.0 * M_PI / 180.0),
                                             T_world_cam);
}

/// An instrument through an insertion point beside the view (camera frame = world frame here),
/// whose shaft ends at a random point of the central part of the image at 6-10 cm.
inline sim::SimInstrument random_instrument(Rng& rng, const sim::PinholeCamera<double>& cam,
                                            double tissue_z) {
  sim::SimInstrument ins;
  const double a = rng.uniform(0.0, 2.0 * M_PI);
  ins.insertion = Vec3<double>(0.09 * std::cos(a), 0.07 * std::sin(a), rng.uniform(-0.01, 0.03));
  const auto& k = cam.intrinsics();
  const Vec2<double> uv(rng.uniform(0.2, 0.8) * k.width, rng.uniform(0.2, 0.8) * k.height);
  const double z = std::min(rng.uniform(0.06, 0.09), tissue_z - 0.01);
  const Vec3<double> end = z * cam.ray_camera(uv) / cam.ray_camera(uv).z();
  ins.tip_length_m = rng.uniform(0.008, 0.016);
  ins.direction = (end - ins.insertion).normalized();
  ins.depth_m = (end - ins.insertion).norm() + ins.tip_length_m;
  ins.shaft_grey = rng.uniform(120.0, 200.0);
  ins.tip_grey = rng.uniform(30.0, 70.0);
  ins.specular = rng.uniform(40.0, 120.0);
  ins.stripe_offset = rng.uniform(-0.5, 0.5);
  return ins;
}

/// A scene on photograph `photo` (or a procedural texture when there is none), the tissue plane
/// facing the camera at 11-14 cm, tilted up to 20 degrees, with 3-6 speculars.
inline sim::InstrumentScene make_scene(Rng& rng, std::size_t photo, double* tissue_z = nullptr) {
  const auto& bank = photo_textures();
  static const Image<float> procedural = [] {
    Rng r(99);
    return sim::procedural_tissue(512, 512, r);
  }();
  const Image<float>& tex = bank.empty() ? procedural : bank[photo % bank.size()];
  const double z = rng.uniform(0.11, 0.14);
  const Vec3<double> tilt(rng.uniform(-0.35, 0.35), rng.uniform(-0.35, 0.35), rng.uniform(0, 6.28));
  const Pose3d T = se3::make_pose<double>(so3::exp<double>(tilt), Vec3<double>(0, 0, z));
  auto s = *sim::InstrumentScene::create(tex, rng.uniform(0.25, 0.45) / tex.width(), T);
  s.gain = rng.uniform(0.45, 0.8);
  s.offset = rng.uniform(25.0, 60.0);
  s.noise_sigma = rng.uniform(1.5, 3.0);
  const int n = 3 + static_cast<int>(rng.below(4));
  for (int i = 0; i < n; ++i)
    s.speculars.push_back(
        sim::TissueSpecular{Vec2<double>(rng.uniform(-0.06, 0.06), rng.uniform(-0.04, 0.04)),
                            rng.uniform(0.0008, 0.003), rng.uniform(120.0, 250.0)});
  if (tissue_z != nullptr) *tissue_z = z - 0.03;  // about the nearest the tilted plane comes in view
  return s;
}

/// Angle between two 2-D line directions, radians in [0, pi/2].
inline double line_angle(const Vec2<double>& a, const Vec2<double>& b) {
  const double c = std::abs(a.normalized().dot(b.normalized()));
  return std::acos(std::min(1.0, c));
}

}  // namespace trocar::test::tracking

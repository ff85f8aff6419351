// Agustinos 2014 §III-IV in simulation: the marker-less tracker on views over photographs (Table II:
// 2-D angular error and frame rate for 500-5000 particles), annotated frames as Figs. 2-4 (axis,
// borders, tip; the degraded mode's zone; two instruments), and the holder's closed loop on the tip
// (Fig. 7: image error and joint velocities). Writes PNGs and instrument_tracking.txt here.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <trocar/control/endoscope_holder.hpp>
#include <trocar/opencv/plot.hpp>
#include <trocar/sim/instrument_view.hpp>
#include <vector>

using namespace trocar;

namespace {

std::vector<Image<float>> load_photos() {
  const char* env = std::getenv("TROCAR_PHOTO_DIR");
  const std::string dir = env != nullptr ? env : "/usr/lib/python3/dist-packages/skimage/data";
  std::vector<Image<float>> out;
  for (const char* n : {"astronaut.png", "coffee.png", "chelsea.png", "brick.png", "grass.png", "gravel.png",
                        "motorcycle_left.png", "rocket.jpg", "retina.jpg", "ihc.png"}) {
    cv::Mat m = cv::imread(dir + "/" + n, cv::IMREAD_GRAYSCALE);
    if (m.empty()) continue;
    cv::GaussianBlur(m, m, cv::Size(0, 0), 0.8);
    Image<float> t(m.cols, m.rows);
    for (int y = 0; y < m.rows; ++y)
      for (int x = 0; x < m.cols; ++x) t(x, y) = m.at<std::uint8_t>(y, x);
    out.push_back(std::move(t));
  }
  if (out.empty()) {
    Rng r(3);
    out.push_back(sim::procedural_tissue(512, 512, r));
  }
  return out;
}

sim::SimInstrument instrument_to(const Vec3<double>& insertion, const Vec3<double>& end) {
  sim::SimInstrument ins;
  ins.insertion = insertion;
  ins.direction = (end - insertion).normalized();
  ins.depth_m = (end - insertion).norm() + ins.tip_length_m;
  return ins;
}

cv::Point pt(const Vec2<double>& p) {
  return cv::Point(static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y())));
}

/// Fig. 2 style: 2-D axis (pink), borders (blue), tip (green).
void annotate(cv::Mat& c, const vision::InstrumentEstimate<double>& e) {
  const Vec2<double> a = e.image.entry, b = e.image.exit;
  cv::line(c, pt(a), pt(b), cv::Scalar(255, 0, 255), 2, cv::LINE_AA);
  for (const auto& l : e.image.border)
    cv::line(c, pt(l.foot(a)), pt(l.foot(b)), cv::Scalar(255, 80, 0), 1, cv::LINE_AA);
  cv::circle(c, pt(e.tip_px), 6, cv::Scalar(0, 220, 0), 2, cv::LINE_AA);
}

cv::Mat to_bgr(const Image<std::uint8_t>& img) {
  cv::Mat m(img.height(), img.width(), CV_8U, const_cast<std::uint8_t*>(img.data()));
  cv::Mat c;
  cv::cvtColor(m, c, cv::COLOR_GRAY2BGR);
  return c;
}

}  // namespace

int main() {
  const auto photos = load_photos();
  const auto cam =
      *sim::PinholeCamera<double>::create(sim::make_intrinsics<double>(720, 480, 70.0 * M_PI / 180.0));
  std::FILE* txt = std::fopen("instrument_tracking.txt", "w");
  auto both = [&](const char* fmt, auto... a) {
    std::printf(fmt, a...);
    if (txt != nullptr) std::fprintf(txt, fmt, a...);
  };

  // ---- Table II: 2-D angular error and frame rate against the number of particles -------------
  both("Table II (simulated views over %zu photographs, 720 x 480, 12 scenes x 4 frames):\n", photos.size());
  both("%10s %14s %16s %14s %12s\n", "particles", "frame rate Hz", "2-D angle med.", "2-D angle p90",
       "tip med. px");
  for (int n : {500, 1000, 2000, 5000}) {
    std::vector<double> ang, tip;
    double seconds = 0.0;
    int frames = 0;
    for (int s = 0; s < 12; ++s) {
      Rng rng(500 + s);
      const Pose3d T = se3::make_pose<double>(
          so3::exp<double>(Vec3<double>(rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 0)),
          Vec3<double>(0, 0, rng.uniform(0.11, 0.14)));
      auto scene = *sim::InstrumentScene::create(photos[s % photos.size()],
                                                 0.35 / photos[s % photos.size()].width(), T);
      scene.speculars.push_back(sim::TissueSpecular{Vec2<double>(0.01, 0.0), 0.002, 200.0});
      const double a = rng.uniform(0.0, 2.0 * M_PI);
      const Vec2<double> uv(rng.uniform(0.25, 0.75) * 720, rng.uniform(0.25, 0.75) * 480);
      const Vec3<double> end = rng.uniform(0.06, 0.08) * cam.ray_camera(uv) / cam.ray_camera(uv).z();
      scene.instruments.push_back(
          instrument_to(Vec3<double>(0.09 * std::cos(a), 0.07 * std::sin(a), rng.uniform(-0.01, 0.03)), end));
      const auto truth = scene.truth(cam, 0);
      vision::InstrumentTrackerConfig cfg;
      cfg.particles = n;
      auto tr = *vision::InstrumentTracker<double>::create(cfg, cam.intrinsics(), 17 + s);
      (void)tr.set_insertion_point(truth.insertion_cam);
      Image<std::uint8_t> img(720, 480);
      for (int f = 0; f < 4; ++f) {
        (void)scene.render(cam, img.view(), rng);
        const auto t0 = std::chrono::steady_clock::now();
        auto e = tr.update(img.cview());
        const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        if (f > 0) {  // tracking frames (the first one initialises)
          seconds += dt;
          ++frames;
        }
        if (f == 3 && e) {
          ang.push_back(std::acos(std::min(1.0, std::abs(e->image.direction.dot(truth.image.direction)))) *
                        180.0 / M_PI);
          if (truth.tip_in_image) tip.push_back((e->tip_px - truth.tip_px).norm());
        }
      }
    }
    auto pct = [](std::vector<double> v, double q) -> double {
      if (v.empty()) return NAN;
      std::sort(v.begin(), v.end());
      return v[static_cast<std::size_t>(q * (v.size() - 1) + 0.5)];
    };
    both("%10d %14.1f %16.3f %14.3f %12.2f   (found %zu/12)\n", n, frames / seconds, pct(ang, 0.5),
         pct(ang, 0.9), pct(tip, 0.5), ang.size());
  }
  both(
      "paper (Table II): 500: 16.1 Hz 1.22 deg; 1000: 12.8 Hz 0.74; 2000: 10.6 Hz 0.72; 5000: 7.4 Hz "
      "0.56\n\n");

  // ---- Figs. 2-4: annotated frames ------------------------------------------------------------
  {
    Rng rng(9);
    auto scene = *sim::InstrumentScene::create(
        photos[0], 0.35 / photos[0].width(),
        se3::make_pose<double>(Mat3<double>::Identity(), Vec3<double>(0, 0, 0.13)));
    scene.instruments.push_back(
        instrument_to(Vec3<double>(0.09, 0.03, 0.01), Vec3<double>(0.005, 0.004, 0.07)));
    scene.instruments.push_back(
        instrument_to(Vec3<double>(-0.08, 0.05, 0.01), Vec3<double>(-0.012, 0.012, 0.075)));
    Image<std::uint8_t> img(720, 480);
    (void)scene.render(cam, img.view(), rng);
    cv::Mat c = to_bgr(img);
    cv::Mat zone = c.clone();
    for (std::size_t i = 0; i < 2; ++i) {
      auto tr = *vision::InstrumentTracker<double>::create(vision::InstrumentTrackerConfig{},
                                                           cam.intrinsics(), 3 + i);
      (void)tr.set_insertion_point(scene.truth(cam, i).insertion_cam);
      if (auto e = tr.update(img.cview())) {
        annotate(c, *e);
        if (i == 0) annotate(zone, *e);
      }
    }
    cv::rectangle(zone, cv::Rect(180, 120, 360, 240), cv::Scalar(255, 128, 0),
                  2);  // degraded mode zone (Fig. 3b)
    cv::imwrite("tracking_two_instruments.png", c);
    cv::imwrite("tracking_degraded_zone.png", zone);
  }

  // ---- Fig. 7: closed loop on the tip -----------------------------------------------------------
  {
    sim::SimClock clock;
    control::HolderModel model;
    model.X = se3::make_pose<double>(Mat3<double>::Identity(), Vec3<double>(0, 0, 0.01));
    sim::JointRobotConfig<3> rc;
    rc.period_s = 1.0 / 12.0;
    rc.limits.min_position = Vec3<double>(-0.8, -0.8, 0.0);
    rc.limits.max_position = Vec3<double>(0.8, 0.8, 0.1);
    rc.limits.max_velocity = Vec3<double>(0.6, 0.6, 0.02);
    rc.limits.max_acceleration = Vec3<double>(3.0, 3.0, 0.2);
    rc.q0 = Vec3<double>(0.0, 0.5, 0.04);
    auto robot = *sim::EndoscopeHolder::create(rc);
    const Pose3d T_world_cam0 = model.T_base_cam(rc.q0);
    const auto small =
        *sim::PinholeCamera<double>::create(sim::make_intrinsics<double>(720, 480, 70.0 * M_PI / 180.0));
    auto scene = *sim::InstrumentScene::create(
        photos[1 % photos.size()], 0.3 / photos[1 % photos.size()].width(),
        T_world_cam0 * se3::make_pose<double>(Mat3<double>::Identity(), Vec3<double>(0, 0, 0.12)));
    scene.instruments.push_back(instrument_to(T_world_cam0 * Vec3<double>(0.09, 0.02, 0.01),
                                              T_world_cam0 * Vec3<double>(0.025, 0.015, 0.07)));
    sim::HolderCamera camera(scene, robot, model, Pose3d::Identity(), small, &clock, 4);
    const std::vector<Vec3<double>> p_ref = {T_world_cam0.inverse() * scene.instruments[0].insertion};
    auto loop = control::EndoscopeHolderLoop<sim::HolderCamera, sim::EndoscopeHolder, sim::SimClock>::create(
        camera, robot, clock, model, p_ref, vision::InstrumentTrackerConfig{}, control::HolderLoopConfig{},
        5);
    if (!loop) {
      std::printf("loop: %s\n", loop.error().message);
      return 1;
    }
    std::vector<double> k, eu, ev, w0, w1;
    int reached = -1;
    for (int i = 0; i < 50; ++i) {
      const auto r = loop->cycle();
      (void)clock.advance(rc.period_s);
      if (r.stop != control::HolderStop::kNone) {
        std::printf("cycle %d: stop %d\n", i, static_cast<int>(r.stop));
        break;
      }
      k.push_back(i);
      eu.push_back(r.error.x());
      ev.push_back(r.error.y());
      w0.push_back(r.sent.x());
      w1.push_back(r.sent.y());
      if (reached < 0 && r.error.cwiseAbs().maxCoeff() < 0.5) reached = i;
      if (i == 0 || i == 49) {
        Image<std::uint8_t> img(720, 480);
        Rng rr(1);
        (void)scene.render(camera.camera_now(), img.view(), rr);
        cv::Mat c = to_bgr(img);
        annotate(c, loop->tracker(0).last());
        cv::circle(c, pt(loop->desired()), 9, cv::Scalar(0, 0, 255), 2, cv::LINE_AA);
        cv::imwrite(i == 0 ? "tracking_loop_first.png" : "tracking_loop_last.png", c);
      }
    }
    (void)plot::Figure()
        .title("Fig. 7(d): image error s - s* (px)")
        .xlabel("iteration")
        .ylabel("px")
        .line(k, eu, "u")
        .line(k, ev, "v")
        .save("tracking_error.png");
    (void)plot::Figure()
        .title("Fig. 7(c): holder joint rates (rad/s)")
        .xlabel("iteration")
        .ylabel("rad/s")
        .line(k, w0, "pan")
        .line(k, w1, "tilt")
        .save("tracking_velocity.png");
    both(
        "closed loop (direct mode, lambda 0.25, 12 Hz): |s - s*| < 0.5 px per coordinate from iteration %d "
        "(paper: about 45)\n",
        reached);
  }
  if (txt != nullptr) std::fclose(txt);
  return 0;
}

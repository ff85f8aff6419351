// Laser steering by the trifocal law (Tamadazte 2014 eq. (22)) on the simulated rig of §V.A with the
// coarse calibration of §V.B: point-to-point sequences on a plane (Fig. 6-8) and on 5 mm hills
// (Fig. 9-11). Writes both camera views with the performed and the ideal straight trajectories, the
// image error and joint velocity plots, and a text summary.
//   laser_steering [output directory, default .]
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <trocar/control/steering_loop.hpp>
#include <trocar/geometry/fundamental.hpp>
#include <trocar/opencv/plot.hpp>
#include <trocar/sim/camera.hpp>
#include <trocar/sim/clock.hpp>
#include <trocar/sim/mirror.hpp>
#include <vector>

namespace {

using namespace trocar;

constexpr int kIterations = 50;  // per target, at 25 frames per second

struct Segment {
  Vec2<double> start[2], goal[2];
  std::vector<Vec2<double>> path[2];
  std::vector<double> eu, ev, qa, qb;  // left image error (px) and joint rates (mrad/s)
  int converged_at{-1};                // first iteration with both errors < 0.5 px
  double deviation[2]{0.0, 0.0};       // max distance from the straight line (px)
};

double segment_distance(const Vec2<double>& p, const Vec2<double>& a, const Vec2<double>& b) {
  const Vec2<double> ab = b - a;
  const double t = ab.squaredNorm() > 0.0 ? std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0) : 0.0;
  return (a + t * ab - p).norm();
}

/// The calibration of a design drawing (Tamadazte 2014 §V.B: nothing measured): cameras at (+-20, -4, 1) mm,
/// (true: (+-19, -5, 0) mm) looking 50 mm ahead, the nominal focal length of a 0.2 rad field plus 5 %, the
/// principal point at the image centre; D identified in the images with those F.
struct Calibration {
  Mat3<double> F_0L, F_0R, F_LR;
};

Calibration design_calibration() {
  hw::Intrinsics<double> k = sim::make_intrinsics<double>(640, 480, 0.2);
  k.fx *= 1.05;
  k.fy *= 1.05;
  const Vec3<double> target(0, 0, 0.05);
  const Pose3d TL = sim::look_at<double>(Vec3<double>(-0.02, -0.004, 0.001), target);
  const Pose3d TR = sim::look_at<double>(Vec3<double>(0.02, -0.004, 0.001), target);
  return {*geometry::laser_fundamental<double>(k.A(), TL), *geometry::laser_fundamental<double>(k.A(), TR),
          *geometry::fundamental_from_pose<double>(k.A(), k.A(), Pose3d(TL.inverse() * TR))};
}

Result<Mat2<double>> identify_d(sim::MirrorRig& rig, const Calibration& c) {
  const double d = 0.004;
  control::StereoSpot<double> s[3];
  const Vec2<double> q0 = rig.mirror().joint_positions();
  const Vec2<double> qs[3] = {q0, q0 + Vec2<double>(d, 0), q0 + Vec2<double>(0, d)};
  for (int k = 0; k < 3; ++k) {
    const sim::MirrorObservation o = rig.truth_at(qs[k]);  // a small move and back, as on the bench
    s[k] = {o.view[0].uv, o.view[1].uv};
  }
  return control::identify_mirror_d<double>(c.F_0L, c.F_0R, s[0], s[1], d, s[2], d);
}

void draw_views(const std::vector<Segment>& segs, const std::string& path, const char* title) {
  cv::Mat img(480, 1290, CV_8UC3, cv::Scalar(40, 40, 40));
  for (int cam = 0; cam < 2; ++cam) {
    cv::Mat view = img(cv::Rect(cam * 650, 0, 640, 480));
    view.setTo(cv::Scalar(70, 60, 60));
    for (std::size_t s = 0; s < segs.size(); ++s) {
      const Segment& g = segs[s];
      auto pt = [](const Vec2<double>& p) {
        return cv::Point(static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y())));
      };
      cv::line(view, pt(g.start[cam]), pt(g.goal[cam]), cv::Scalar(80, 200, 80), 1, cv::LINE_AA);
      for (std::size_t i = 1; i < g.path[cam].size(); ++i)
        cv::line(view, pt(g.path[cam][i - 1]), pt(g.path[cam][i]), cv::Scalar(60, 60, 255), 2, cv::LINE_AA);
      cv::circle(view, pt(g.goal[cam]), 5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
      cv::putText(view, std::to_string(s + 1), pt(g.goal[cam]) + cv::Point(7, -7), cv::FONT_HERSHEY_SIMPLEX,
                  0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    }
    cv::putText(view, std::string(title) + (cam == 0 ? ", left camera" : ", right camera"), cv::Point(10, 22),
                cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    cv::putText(view, "red: performed, green: straight line", cv::Point(10, 468), cv::FONT_HERSHEY_SIMPLEX,
                0.45, cv::Scalar(220, 220, 220), 1, cv::LINE_AA);
  }
  cv::imwrite(path, img);
}

int run(sim::OrganShape shape, const char* name, const std::string& out, std::FILE* summary) {
  auto rig = sim::make_default_mirror_rig(shape, [] {
    sim::MirrorRigOptions o;
    o.pixel_noise = 0.0;  // the detector's own rounding is the measurement error
    return o;
  }());
  if (!rig) {
    std::fprintf(stderr, "rig: %s\n", rig.error().message);
    return 1;
  }
  const Calibration c = design_calibration();
  auto D = identify_d(*rig, c);
  if (!D) {
    std::fprintf(stderr, "D: %s\n", D.error().message);
    return 1;
  }
  control::SteeringLoopConfig cfg;
  cfg.law.lambda = 5.0;
  cfg.period_s = rig->frame_period_s();
  auto loop =
      control::TrifocalSteeringLoop::create({c.F_0L, c.F_0R, *D}, c.F_LR, rig->mirror().limits(), cfg);
  if (!loop) {
    std::fprintf(stderr, "loop: %s\n", loop.error().message);
    return 1;
  }
  sim::SimClock clock;
  auto camera = [&](int i) {
    sim::ProgressiveCamera<std::uint8_t> cam(rig->camera(i), &clock, rig->frame_period_s());
    cam.background = 10;
    cam.spot = 255;
    return cam;
  };
  sim::ProgressiveCamera<std::uint8_t> cams[2] = {camera(0), camera(1)};
  // Four targets around the image centre, as the mouse clicks of Fig. 6 (joint positions whose
  // spots the operator would pick in the left image).
  const Vec2<double> targets[4] = {{0.012, 0.012}, {-0.012, 0.010}, {-0.010, -0.012}, {0.013, -0.009}};
  std::vector<Segment> segs;
  for (const Vec2<double>& q_goal : targets) {
    Segment g;
    const sim::MirrorObservation goal = rig->truth_at(q_goal);
    const sim::MirrorObservation now = rig->truth();
    for (int k = 0; k < 2; ++k) {
      g.start[k] = now.view[k].uv;
      g.goal[k] = goal.view[k].uv;
    }
    control::SteeringTarget t;
    t.p_L_star = goal.view[0].uv;
    for (int i = 0; i < kIterations; ++i) {
      const sim::MirrorObservation o = rig->truth();
      for (int k = 0; k < 2; ++k) {
        g.path[k].push_back(o.view[k].uv);
        cams[k].set_points(&o.spot_world, o.view[k].visible ? 1u : 0u);
      }
      const Vec2<double> eL = o.view[0].uv - g.goal[0], eR = o.view[1].uv - g.goal[1];
      g.eu.push_back(eL.x());
      g.ev.push_back(eL.y());
      if (g.converged_at < 0 && eL.norm() < 0.5 && eR.norm() < 0.5) g.converged_at = i;
      auto s = loop->step(rig->mirror(), cams[0], cams[1], clock, t);
      if (!s) {
        std::fprintf(stderr, "step: %s\n", s.error().message);
        return 1;
      }
      g.qa.push_back(1e3 * s->qdot_sent.x());
      g.qb.push_back(1e3 * s->qdot_sent.y());
      (void)rig->advance_frame();
      (void)clock.advance(rig->frame_period_s());
    }
    for (int k = 0; k < 2; ++k)
      for (const Vec2<double>& p : g.path[k])
        g.deviation[k] = std::max(g.deviation[k], segment_distance(p, g.start[k], g.goal[k]));
    segs.push_back(g);
  }
  (void)loop->stop(rig->mirror());

  draw_views(segs, out + "/laser_steering_" + name + "_views.png", name);
  plot::Figure fe(900, 420), fv(900, 420);
  fe.title(std::string("Image error in the left image, ") + name + " (Fig. 8a / 11a)")
      .xlabel("iteration i")
      .ylabel("px");
  fv.title(std::string("Joint velocities, ") + name + " (Fig. 8b / 11b)")
      .xlabel("iteration i")
      .ylabel("mrad/s");
  std::vector<double> x, eu, ev, qa, qb;
  for (const Segment& g : segs)
    for (std::size_t i = 0; i < g.eu.size(); ++i) {
      x.push_back(static_cast<double>(x.size()));
      eu.push_back(g.eu[i]);
      ev.push_back(g.ev[i]);
      qa.push_back(g.qa[i]);
      qb.push_back(g.qb[i]);
    }
  fe.line(x, eu, "u - u*").line(x, ev, "v - v*");
  fv.line(x, qa, "alpha rate").line(x, qb, "beta rate");
  (void)fe.save(out + "/laser_steering_" + name + "_error.png");
  (void)fv.save(out + "/laser_steering_" + name + "_velocity.png");

  for (std::size_t s = 0; s < segs.size(); ++s) {
    const Segment& g = segs[s];
    const double len = (g.goal[0] - g.start[0]).norm();
    std::fprintf(summary,
                 "%s target %zu: move %.0f px, converged (< 0.5 px both images) at iteration %d, final error "
                 "%.2f / %.2f px, max deviation from the line %.2f px left, %.2f px right\n",
                 name, s + 1, len, g.converged_at, (g.path[0].back() - g.goal[0]).norm(),
                 (g.path[1].back() - g.goal[1]).norm(), g.deviation[0], g.deviation[1]);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  const std::string out = argc > 1 ? argv[1] : ".";
  const std::string path = out + "/laser_steering_summary.txt";
  std::FILE* summary = std::fopen(path.c_str(), "w");
  if (summary == nullptr) {
    std::fprintf(stderr, "cannot write %s\n", path.c_str());
    return 1;
  }
  std::fprintf(
      summary,
      "laser_steering (Tamadazte 2014 §V, simulated): lambda = 5 /s at 25 fps, design-drawing calibration, "
      "D identified in the images, spots by bright-spot centroid on 640x480 images\n");
  int rc = run(sim::OrganShape::Plane, "plane", out, summary);
  if (rc == 0) rc = run(sim::OrganShape::Hills, "hills", out, summary);
  std::fclose(summary);
  if (std::FILE* f = std::fopen(path.c_str(), "r")) {
    char line[512];
    while (std::fgets(line, sizeof line, f)) std::fputs(line, stdout);
    std::fclose(f);
  }
  return rc;
}

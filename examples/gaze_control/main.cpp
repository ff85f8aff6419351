// A simulated gaze-controlled stereoscope session (Gras 2016 §II): the user looks at the centre
// to activate, pans to four targets on the tissue, blinks, looks away and comes back. Writes the
// three panels of Gras 2016 Fig. 2 (eye visibility, gaze coordinates, states) and the camera's
// angular velocity and tissue distance as PNG, and prints a summary. The zoom's depth comes from
// trocar's stereo match at the gaze on rendered images of textured tissue.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <string>
#include <trocar/core/image.hpp>
#include <trocar/core/random.hpp>
#include <trocar/gaze/gaze_loop.hpp>
#include <trocar/gaze/gaze_stereo.hpp>
#include <trocar/opencv/plot.hpp>
#include <trocar/sim/cartesian_arm.hpp>
#include <trocar/sim/clock.hpp>
#include <vector>

namespace {

using namespace trocar;
using gaze::IntentionState;

constexpr double kPi = 3.141592653589793;
constexpr double kPlaneZ = 0.09;  // tissue 90 mm ahead of the camera at the start

/// Normalised screen coordinates to a ray of the optical frame (70 degrees wide, 4:3).
Vec3<double> gaze_ray(const Vec2<double>& g) {
  const double tx = std::tan(35.0 * kPi / 180.0), ty = 0.75 * tx;
  return Vec3<double>((g.x() - 0.5) * 2 * tx, (g.y() - 0.5) * 2 * ty, 1.0);
}
/// A point of the camera frame on the screen.
Vec2<double> project(const Vec3<double>& p) {
  const double tx = std::tan(35.0 * kPi / 180.0), ty = 0.75 * tx;
  return Vec2<double>(0.5 + p.x() / p.z() / (2 * tx), 0.5 + p.y() / p.z() / (2 * ty));
}
std::optional<Vec3<double>> tissue_point(const Pose3d& T_base_camera, const Vec2<double>& g) {
  const Vec3<double> o = T_base_camera.translation(), d = T_base_camera.linear() * gaze_ray(g);
  if (!(std::abs(d.z()) > 1e-9)) return std::nullopt;
  const double s = (kPlaneZ - o.z()) / d.z();
  if (!(s > 0)) return std::nullopt;
  return Vec3<double>(T_base_camera.inverse() * Vec3<double>(o + s * d));
}

/// The user: where the eyes are (screen coordinates, possibly off-screen) and whether they are
/// closed. The session logic below moves them.
struct User {
  Vec2<double> gaze{0.5, 0.5};
  bool blinking{false};
};

/// A 60 Hz binocular tracker watching the user (hw::EyeTracker): jitter, vergence offset, a
/// sample for every 1/60 s the clock has passed.
class UserTracker {
 public:
  UserTracker(const User* u, const sim::SimClock* c) : user_(u), clock_(c) {}
  std::optional<hw::GazeSample> poll() noexcept {
    const double t = static_cast<double>(next_) / 60.0;
    if (t > clock_->now() + 1e-12) return std::nullopt;
    ++next_;
    hw::GazeSample s;
    s.timestamp_s = t;
    if (!user_->blinking) {
      const Vec2<double> g = user_->gaze;
      s.left = {true, g.x() - 0.005 + 0.003 * rng_.normal(), g.y() + 0.003 * rng_.normal()};
      s.right = {true, g.x() + 0.005 + 0.003 * rng_.normal(), g.y() + 0.003 * rng_.normal()};
    }
    last_ = s;
    return s;
  }
  double rate_hz() const noexcept { return 60.0; }
  bool connected() const noexcept { return true; }
  const hw::GazeSample& last() const noexcept { return last_; }

 private:
  const User* user_;
  const sim::SimClock* clock_;
  std::uint64_t next_{0};
  Rng rng_{7};
  hw::GazeSample last_{};
};
static_assert(hw::EyeTracker<UserTracker>);

/// Reflect a coordinate into [0, n - 1) (the texture tiles by mirroring).
double reflect(double x, int n) {
  const double p = 2.0 * (n - 1.001);
  x = std::fmod(std::abs(x), p);
  return x > 0.5 * p ? p - x : x;
}

/// The stereoscope: a rectified pair (5 mm baseline, the 70 degree view of gaze_ray) on the arm,
/// looking at the textured tissue plane. Every 500 ms it renders both images and matches the
/// gaze pixel (gaze::match_at_gaze); the point is delivered 500 ms later, as the paper's
/// reconstruction took (hw-free: the rendering stands for the cameras).
struct StereoAtGaze {
  const sim::CartesianArm* arm{nullptr};
  cv::Mat texture;  // CV_32F grey
  gaze::RectifiedStereo cam{320.0 / std::tan(35.0 * kPi / 180.0), 319.5, 239.5, 0.005, 0.0};
  Image<std::uint8_t> left{640, 480}, right{640, 480};
  Rng rng{11};
  std::optional<gaze::GazePoint> pending{};
  double ready_at{0.0};
  int matches{0}, refusals{0};
  double abs_error_sum{0.0};

  void render(const Pose3d& T_base_camera, double bx, Image<std::uint8_t>& img) noexcept {
    const Mat3<double> R = T_base_camera.linear();
    const Vec3<double> o = T_base_camera * Vec3<double>(bx, 0, 0);
    const double k = 5000.0;  // texels per metre of tissue
    for (int v = 0; v < 480; ++v)
      for (int u = 0; u < 640; ++u) {
        const Vec3<double> d = R * Vec3<double>((u - cam.cx) / cam.f, (v - cam.cy) / cam.f, 1.0);
        const double s = (kPlaneZ - o.z()) / d.z();
        const double x = reflect(texture.cols / 2.0 + (o.x() + s * d.x()) * k, texture.cols);
        const double y = reflect(texture.rows / 2.0 + (o.y() + s * d.y()) * k, texture.rows);
        const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
        const double ax = x - x0, ay = y - y0;
        const double g =
            (1 - ay) * ((1 - ax) * texture.at<float>(y0, x0) + ax * texture.at<float>(y0, x0 + 1)) +
            ay * ((1 - ax) * texture.at<float>(y0 + 1, x0) + ax * texture.at<float>(y0 + 1, x0 + 1));
        img(u, v) = static_cast<std::uint8_t>(std::clamp(std::lround(g + rng.normal()), 0L, 255L));
      }
  }

  std::optional<gaze::GazePoint> depth_at(const Vec2<double>& g, double now) noexcept {
    if (pending && now >= ready_at) {
      auto out = pending;
      pending.reset();
      return out;
    }
    if (pending) return std::nullopt;
    const Pose3d T = arm->T_base_tool();
    render(T, 0.0, left);
    render(T, cam.baseline, right);
    const auto m =
        gaze::match_at_gaze<std::uint8_t>(left.cview(), right.cview(), gaze::gaze_to_pixel(g, 640, 480), cam);
    if (!m) {
      ++refusals;
      return std::nullopt;
    }
    ++matches;
    if (const auto truth = tissue_point(T, g)) abs_error_sum += std::abs(m->p_camera.z() - truth->z());
    pending = gaze::GazePoint{now, m->p_camera};
    ready_at = now + 0.5;
    return std::nullopt;
  }
};

/// A photograph of python3-skimage as the tissue's texture, or smoothed noise without it.
cv::Mat tissue_texture() {
  cv::Mat m = cv::imread("/usr/lib/python3/dist-packages/skimage/data/gravel.png", cv::IMREAD_GRAYSCALE), f;
  if (m.empty()) {
    Rng rng(5);
    f.create(512, 512, CV_32F);
    for (int y = 0; y < f.rows; ++y)
      for (int x = 0; x < f.cols; ++x) f.at<float>(y, x) = static_cast<float>(128 + 50 * rng.normal());
    cv::GaussianBlur(f, f, cv::Size(0, 0), 1.5);
  } else {
    m.convertTo(f, CV_32F);
  }
  return f;
}

/// One control cycle as recorded.
struct Row {
  double t;
  IntentionState state;
  bool left, right, out_ok;
  double gx, gy;  // mean of the latest sample's visible eyes (NaN when none)
  double wx, wy, w;
  double depth_mm;
};

/// Tint the white background of a rendered figure's plot area by the time of each column.
template <class F>
void tint(cv::Mat& img, double t0, double t1, bool titled, F colour_at) {
  const int left = 80, right = 20, top = titled ? 45 : 20, bottom = 60;
  const cv::Rect plot(left, top, img.cols - left - right, img.rows - top - bottom);
  for (int x = plot.x + 1; x < plot.x + plot.width; ++x) {
    const double t = t0 + (t1 - t0) * (x - plot.x) / plot.width;
    const cv::Vec3b c = colour_at(t);
    for (int y = plot.y + 1; y < plot.y + plot.height; ++y) {
      cv::Vec3b& p = img.at<cv::Vec3b>(y, x);
      if (p == cv::Vec3b(255, 255, 255)) p = c;
    }
  }
}

}  // namespace

int main() {
  sim::SimClock clock;
  sim::CartesianArmConfig ac;
  ac.period_s = 0.01;
  ac.clock = &clock;
  auto arm = *sim::CartesianArm::create(ac);
  User user;
  UserTracker tracker(&user, &clock);
  gaze::GazeLoopConfig cfg;
  cfg.p_base_pivot = Vec3<double>(0, 0, -0.15);  // the trocar, 150 mm behind the lens
  auto loop_r = gaze::GazeLoop<UserTracker, sim::CartesianArm, sim::SimClock, StereoAtGaze>::create(
      tracker, arm, clock, cfg, StereoAtGaze{&arm, tissue_texture()});
  if (!loop_r) {
    std::fprintf(stderr, "gaze_control: %s\n", loop_r.error().message);
    return 1;
  }
  auto loop = *std::move(loop_r);

  // Targets on the tissue (base frame, m) and the session plan.
  const std::vector<Vec3<double>> targets = {
      {0.025, -0.015, kPlaneZ}, {0.0, 0.01, kPlaneZ}, {0.025, 0.02, kPlaneZ}, {-0.005, -0.01, kPlaneZ}};
  const std::vector<double> blinks = {2.2, 8.9, 12.1, 14.2};  // 150 ms each
  const double short_blink = 10.6;                            // 40 ms
  enum class Phase { kCentre, kTarget, kAway, kDone };
  Phase phase = Phase::kCentre;
  std::size_t target = 0;
  double phase_start = 0.0, inside_since = -1.0, away_start = 0.0, back_at = 0.0;
  std::vector<double> reach_times;
  const double R = cfg.panning.zero_zone_radius;

  std::vector<Row> rows;
  const double dt = ac.period_s, t_end = 40.0;
  for (int k = 0; k * dt < t_end; ++k) {
    (void)clock.advance(dt);
    const double t = clock.now();
    const Pose3d T_base_camera = arm.T_base_tool() * cfg.T_tool_camera;
    // The user's plan.
    user.blinking = false;
    for (double b : blinks) user.blinking = user.blinking || (t >= b && t < b + 0.15);
    user.blinking = user.blinking || (t >= short_blink && t < short_blink + 0.04);
    switch (phase) {
      case Phase::kCentre:
        user.gaze = Vec2<double>(0.5, 0.5);
        if (loop.intention().state() == IntentionState::kOn && t - phase_start > 0.3) {
          phase = Phase::kTarget;
          phase_start = t;
          inside_since = -1.0;
        }
        break;
      case Phase::kTarget: {
        const Vec3<double> p_cam = T_base_camera.inverse() * targets[target];
        user.gaze = project(p_cam);
        const bool inside = (user.gaze - Vec2<double>(0.5, 0.5)).norm() < 1.5 * R;
        if (inside && inside_since < 0) {
          inside_since = t;
          reach_times.push_back(t - phase_start);
        }
        if (!inside) inside_since = -1.0;
        if (inside_since >= 0 && t - inside_since > 1.0) {  // dwell on it, then the next one
          ++target;
          phase_start = t;
          inside_since = -1.0;
          if (target == 2) {
            phase = Phase::kAway;  // talk to the assistant
            away_start = t;
          } else if (target == targets.size()) {
            phase = Phase::kDone;
          }
        }
        break;
      }
      case Phase::kAway:
        user.gaze = Vec2<double>(1.45, 0.3);
        if (t - away_start > 2.5) {
          phase = Phase::kCentre;
          phase_start = t;
          back_at = t;
        }
        break;
      case Phase::kDone:
        user.gaze = Vec2<double>(0.5, 0.5);
        break;
    }
    const gaze::GazeCycle c = loop.step();
    const hw::GazeSample& s = tracker.last();
    Row r{};
    r.t = t;
    r.state = c.intention.state;
    r.left = s.left.valid;
    r.right = s.right.valid;
    r.out_ok = c.intention.checks.out;
    const int n = int(s.left.valid) + int(s.right.valid);
    r.gx = n ? ((s.left.valid ? s.left.x : 0) + (s.right.valid ? s.right.x : 0)) / n : std::nan("");
    r.gy = n ? ((s.left.valid ? s.left.y : 0) + (s.right.valid ? s.right.y : 0)) / n : std::nan("");
    r.wx = c.camera_rate.x();
    r.wy = c.camera_rate.y();
    r.w = c.camera_rate.norm();
    const auto p = tissue_point(arm.T_base_tool() * cfg.T_tool_camera, Vec2<double>(0.5, 0.5));
    r.depth_mm = p ? 1000.0 * p->z() : std::nan("");
    rows.push_back(r);
    if (phase == Phase::kDone && t - phase_start > 4.0) break;
  }

  // ---- summary ----
  double t_on = -1.0, w_max = 0.0, a_max = 0.0;
  std::vector<double> activations;
  struct Pause {
    double start, length;
    std::string outcome;
  };
  std::vector<Pause> pauses;
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const Row& r = rows[i];
    if (t_on < 0 && r.state == IntentionState::kOn) t_on = r.t;
    if (i > 0 && r.state == IntentionState::kOn && rows[i - 1].state == IntentionState::kOff)
      activations.push_back(r.t);
    w_max = std::max(w_max, r.w);
    if (i > 0) a_max = std::max(a_max, std::hypot(r.wx - rows[i - 1].wx, r.wy - rows[i - 1].wy) / dt);
    if (i > 0 && r.state == IntentionState::kPaused && rows[i - 1].state != IntentionState::kPaused) {
      std::size_t j = i;
      while (j < rows.size() && rows[j].state == IntentionState::kPaused) ++j;
      pauses.push_back({r.t, (j < rows.size() ? rows[j].t : rows.back().t) - r.t,
                        j < rows.size() ? std::string(gaze::to_string(rows[j].state)) : "end"});
    }
  }
  std::printf("gaze_control: %.1f s simulated, %zu control cycles at 100 Hz\n", rows.back().t, rows.size());
  std::printf("  activation: ON at %.3f s after looking at the centre from t = 0\n", t_on);
  for (std::size_t i = 1; i < activations.size(); ++i)
    std::printf("  re-activation: ON again at %.3f s (%.3f s after the look back at the centre at %.3f s)\n",
                activations[i], activations[i] - back_at, back_at);
  for (std::size_t i = 0; i < reach_times.size(); ++i)
    std::printf("  target %zu reached (within 1.5 R of the centre) %.2f s after the user looked at it\n",
                i + 1, reach_times[i]);
  for (const Pause& p : pauses)
    std::printf("  pause at %6.2f s for %.3f s, then %s\n", p.start, p.length, p.outcome.c_str());
  std::printf(
      "  peak camera rate %.3f rad/s (limit %.3f), peak angular acceleration %.2f rad/s^2 (braking limit "
      "%.2f)\n",
      w_max, cfg.planner.max_velocity, a_max, cfg.planner.brake_acceleration);
  const StereoAtGaze& st = loop.depth_source();
  std::printf("  stereo at the gaze: %d matches (mean |depth error| %.2f mm), %d refused\n", st.matches,
              st.matches ? 1000.0 * st.abs_error_sum / st.matches : 0.0, st.refusals);
  std::printf("  tissue distance at the image centre: start %.1f mm, end %.1f mm (target 60 mm)\n",
              rows.front().depth_mm, rows.back().depth_mm);

  // ---- plots: Gras 2016 Fig. 2 and the camera's motion ----
  std::vector<double> t, left, right, either, gx, gy, wx, wy, w, depth;
  for (const Row& r : rows) {
    t.push_back(r.t);
    left.push_back(r.left ? 1.0 : 0.0);
    right.push_back(r.right ? 0.97 : 0.0);  // drawn a hair lower so both lines show
    either.push_back(r.left || r.right ? 1.0 : 0.0);
    gx.push_back(r.gx);
    gy.push_back(r.gy);
    wx.push_back(r.wx);
    wy.push_back(r.wy);
    w.push_back(r.w);
    depth.push_back(r.depth_mm);
  }
  const double t0 = 0.0, t1 = rows.back().t;
  auto state_at = [&](double tt) {
    const auto i = static_cast<std::size_t>(std::clamp(tt / dt, 0.0, double(rows.size() - 1)));
    return rows[i];
  };
  auto state_colour = [&](double tt) {
    switch (state_at(tt).state) {
      case IntentionState::kOn:
        return cv::Vec3b(200, 240, 200);  // green (BGR)
      case IntentionState::kPaused:
        return cv::Vec3b(170, 240, 250);  // yellow
      default:
        return cv::Vec3b(200, 200, 250);  // red
    }
  };
  auto out_colour = [&](double tt) {
    return state_at(tt).out_ok ? cv::Vec3b(255, 255, 255) : cv::Vec3b(250, 215, 180);  // white / blue
  };
  auto save = [&](plot::Figure& f, const std::string& path, auto colour) {
    cv::Mat img = f.render();
    tint(img, t0, t1, true, colour);
    cv::imwrite(path, img);
    std::printf("  wrote %s\n", path.c_str());
  };
  {
    plot::Figure f(1000, 300);
    f.title("Eye visibility (left, right); background: state (red OFF, yellow PAUSED, green ON)")
        .xlabel("time (s)")
        .ylabel("visible")
        .xlim(t0, t1)
        .ylim(-0.1, 1.2)
        .line(t, left, "left eye")
        .line(t, right, "right eye");
    save(f, "gaze_fig2_eyes.png", state_colour);
  }
  {
    plot::Figure f(1000, 300);
    f.title("Gaze x, y (normalised); background: blue where the out check fails")
        .xlabel("time (s)")
        .ylabel("gaze")
        .xlim(t0, t1)
        .ylim(-0.1, 1.6)
        .line(t, gx, "x")
        .line(t, gy, "y");
    save(f, "gaze_fig2_gaze.png", out_colour);
  }
  {
    plot::Figure f(1000, 300);
    f.title("Gaze x, y and either eye visible; background: state")
        .xlabel("time (s)")
        .ylabel("gaze / visible")
        .xlim(t0, t1)
        .ylim(-0.1, 1.6)
        .line(t, gx, "x")
        .line(t, gy, "y")
        .line(t, either, "an eye visible");
    save(f, "gaze_fig2_state.png", state_colour);
  }
  {
    plot::Figure f(1000, 340);
    f.title("Camera angular velocity (optical frame); background: state")
        .xlabel("time (s)")
        .ylabel("rad/s")
        .xlim(t0, t1)
        .line(t, wx, "pitch w_x")
        .line(t, wy, "yaw w_y")
        .line(t, w, "|w|");
    save(f, "gaze_angular_velocity.png", state_colour);
  }
  {
    plot::Figure f(1000, 300);
    f.title("Tissue distance along the optical axis (zoom target 60 mm); background: state")
        .xlabel("time (s)")
        .ylabel("mm")
        .xlim(t0, t1)
        .line(t, depth, "distance");
    save(f, "gaze_distance.png", state_colour);
  }
  return 0;
}

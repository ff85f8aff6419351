// Simulated interlaced endoscope scene (Krupa 2003 §II, §III): a breathing textured organ lit from
// the endoscope tip, an instrument in a laser-pointing holder whose 4 spots and 3 LEDs are drawn
// only in their own field, marker-less instruments and noise, each field at its own time.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <functional>
#include <numbers>
#include <optional>
#include <utility>
#include <vector>

#include "trocar/core/image.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/random.hpp"
#include "trocar/core/result.hpp"
#include "trocar/hw/concepts.hpp"
#include "trocar/sim/camera.hpp"
#include "trocar/sim/noise.hpp"
#include "trocar/sim/organ.hpp"

namespace trocar::sim {

/// The laser-pointing instrument holder: four beams around the tool axis (Krupa 2003 Fig. 2).
struct LaserHolder {
  double head_offset{-0.06};  ///< position of the collimators along the tool z axis from the tip, m
  double radius{0.004};       ///< distance of the beam origins from the axis, m
  double divergence{0.06};    ///< outward tilt of each beam from the axis, rad
  double spot_sigma{0.0011};  ///< 1-sigma radius of the diffused spot on the organ, m
  double peak{130.0};         ///< grey levels added at the centre of a spot
  std::array<bool, 4> enabled{true, true, true, true};  ///< individual beams (to hide spots)
};

/// The three LEDs on the instrument tip, on the tool axis (P1 nearest the organ).
struct LedStrip {
  std::array<double, 3> offsets{-0.004, -0.014, -0.029};  ///< along the tool z axis from the tip, m
  double radius{0.0012};                                  ///< radius of each (disc-shaped) LED, m
  double peak{140.0};                                     ///< grey levels added by a lit LED
};

/// A grey cylinder: the laser instrument's own shaft, or a marker-less instrument.
struct Cylinder {
  Vec3<double> tip{0.0, 0.0, 0.1};       ///< tip centre, world frame, m
  Vec3<double> axis{0.0, 0.0, -1.0};     ///< unit direction from the tip up the shaft
  double length{0.25};                   ///< m
  double radius{0.0025};                 ///< m
  double dark_tip_length{0.012};         ///< length of the dark (black) tip, m
  Vec3<double> velocity{0.0, 0.0, 0.0};  ///< rigid translation velocity, m/s (tip at t = tip + v t)
  double grey{105.0};                    ///< base grey level of the metal
  bool specular_stripe{true};            ///< a saturated highlight stripe along the shaft
};

/// Configuration of an EndoscopeScene.
struct EndoscopeConfig {
  Intrinsics<double> intrinsics{pal_intrinsics<double>(1.0)};
  bool interlaced{true};           ///< false: progressive frames, every row at time t
  double field_period_s{0.02};     ///< time between the two fields (PAL: 20 ms)
  Field first_field{Field::Even};  ///< the field exposed first, at time t
  Field laser_field{Field::Even};  ///< lasers are lit in this field, LEDs in the other
  bool lasers_on{true};
  bool leds_on{true};
  bool draw_tool_shaft{true};       ///< draw the laser instrument's shaft (grey cylinder)
  double noise_sigma{2.0};          ///< sensor noise, grey levels (1 sigma)
  double tissue_mean{105.0};        ///< mean grey level of lit tissue
  double tissue_contrast{28.0};     ///< standard deviation of the tissue texture
  bool specular{true};              ///< saturated highlight at the image centre
  double specular_radius_px{26.0};  ///< 1-sigma radius of the highlight
  int speckles{160};                ///< saturated speckle reflections on the organ texture
  double texel_m{1e-4};             ///< texture resolution on the organ, m per texel
  double reference_distance{0.1};   ///< distance at which the light falloff is 1, m
  int grid_step{16};                ///< ray-casting grid (pixels); the organ is interpolated
  LaserHolder lasers{};
  LedStrip leds{};
  double tool_radius{0.0025};  ///< radius of the laser instrument's shaft, m
};

/// Ground truth of one marker in one frame.
struct MarkerTruth {
  hw::MarkerGroup group{hw::MarkerGroup::Lasers};
  int index{0};
  Field field{Field::Even};                    ///< the field in which it is drawn
  double time{0.0};                            ///< time of that field, s
  Vec3<double> p_world{Vec3<double>::Zero()};  ///< centre of the light: spot on the organ, LED face
  Vec3<double> p_axis{Vec3<double>::Zero()};   ///< LEDs: the point of the tool axis under the LED
  Vec2<double> uv{Vec2<double>::Zero()};       ///< projection of p_world (= centre of the drawn spot)
  double radius_px{0.0};                       ///< 1-sigma radius (lasers) or disc radius (LEDs), pixels
  bool drawn{false};             ///< its light reached the image (enabled, in front, not hidden)
  bool visible{false};           ///< drawn and its centre not covered by an instrument
  bool saturated_centre{false};  ///< drawn onto an already saturated background (highlight, speckle)
};

/// Ground truth of one rendered frame.
struct FrameTruth {
  double time{0.0};  ///< exposure time of the first field, s
  std::array<MarkerTruth, 4> lasers{};
  std::array<MarkerTruth, 3> leds{};
  int visible_lasers{0};
  Vec2<double> laser_centre_uv{Vec2<double>::Zero()};  ///< mean uv of the visible spots
  bool axis_hits_organ{false};
  Vec3<double> axis_point_world{Vec3<double>::Zero()};  ///< P: the tool axis meets the organ (time t)
  Vec2<double> axis_point_uv{Vec2<double>::Zero()};
  double d0{0.0};            ///< |P P1|: organ to first LED along the axis (time t), m
  double tip_to_organ{0.0};  ///< organ to tool tip along the axis (time t), m
  Pose3<double> T_world_tool{Pose3<double>::Identity()};  ///< at time t
  Pose3<double> T_world_cam{Pose3<double>::Identity()};   ///< at time t
  int instruments_in_image{0};
  std::array<Vec2<double>, 4> instrument_tip_uv{};  ///< marker-less instruments (first 4)
  std::array<bool, 4> instrument_tip_visible{};
};

/// One BGR pixel.
struct Bgr {
  std::uint8_t b{0};
  std::uint8_t g{0};
  std::uint8_t r{0};
};

/// The simulated endoscope scene. Not thread-safe; render() allocates nothing after creation.
template <typename S = double>
class BasicEndoscopeScene {
 public:
  using PoseFn = std::function<Pose3<double>(double)>;

  /// Build a scene; errors for invalid intrinsics, a non-positive field period, a grid step below
  /// 2 or negative noise.
  [[nodiscard]] static Result<BasicEndoscopeScene> create(const EndoscopeConfig& config,
                                                          const Organ<double>& organ, std::uint64_t seed) {
    auto cam = PinholeCamera<double>::create(config.intrinsics);
    if (!cam) return cam.error();
    TROCAR_TRY(validate(config));
    BasicEndoscopeScene s(config, organ, *cam, seed);
    return s;
  }

  /// A ready-made PAL scene: camera at the origin looking down +z at a tilted plane ~110 mm away,
  /// breathing 3 mm over 4 s, instrument entering through a trocar and pointing at the centre.
  [[nodiscard]] static Result<BasicEndoscopeScene> make_default(std::uint64_t seed,
                                                                EndoscopeConfig config = {}) {
    Breathing<double> b;
    b.amplitude = 0.003;
    b.period = 4.0;
    b.direction = Vec3<double>(0.0, 0.0, 1.0);
    auto organ = Organ<double>::plane(Vec3<double>(0.0, 0.0, 0.11), Vec3<double>(0.15, -0.1, -1.0), b);
    if (!organ) return organ.error();
    auto scene = create(config, *organ, seed);
    if (!scene) return scene;
    scene->set_tool_from_trocar(Vec3<double>(0.08, -0.055, 0.035), Vec3<double>(0.004, 0.003, 0.112), 0.1,
                                0.2);
    return scene;
  }

  // ---- scene setup ----------------------------------------------------------------------------
  [[nodiscard]] const EndoscopeConfig& config() const noexcept { return config_; }
  /// Change the configuration in place. Fields that shape the precomputed state (intrinsics, grid,
  /// texture, highlight) are picked up at the next render, which then re-validates and rebuilds it
  /// (and allocates, once); marker switches and brightness take effect at once.
  [[nodiscard]] EndoscopeConfig& mutable_config() noexcept { return config_; }
  [[nodiscard]] const PinholeCamera<double>& camera() const noexcept { return camera_; }
  [[nodiscard]] const Organ<double>& organ() const noexcept { return organ_; }
  void set_organ(const Organ<double>& organ) { organ_ = organ; }

  void set_camera_pose(const Pose3<double>& T_world_cam) {
    camera_trajectory_ = nullptr;
    camera_.set_pose(T_world_cam);
  }
  /// Camera pose as a function of time (motion between fields makes combing).
  void set_camera_trajectory(PoseFn f) { camera_trajectory_ = std::move(f); }

  /// Tool frame at the tip: z along the tool axis towards the organ, LEDs facing +x.
  void set_tool_pose(const Pose3<double>& T_world_tool) {
    tool_trajectory_ = nullptr;
    T_world_tool_ = T_world_tool;
  }
  void set_tool_trajectory(PoseFn f) { tool_trajectory_ = std::move(f); }
  /// Place the tool through `trocar` aimed at `target`, with the tip `depth` past the trocar and
  /// the LEDs rolled by `roll` (rad) about the axis from facing the camera.
  void set_tool_from_trocar(const Vec3<double>& trocar, const Vec3<double>& target, double depth,
                            double roll) {
    const Vec3<double> z = (target - trocar).normalized();
    // Roll 0 turns the LEDs towards the camera.
    const Vec3<double> to_cam = camera_.centre_world() - target;
    Vec3<double> x = to_cam - z * z.dot(to_cam);
    if (x.norm() < 1e-9) x = z.unitOrthogonal();
    x.normalize();
    Mat3<double> R;
    R.col(0) = x;
    R.col(1) = z.cross(x);
    R.col(2) = z;
    R = R * Eigen::AngleAxisd(roll, Vec3<double>::UnitZ()).toRotationMatrix();
    trocar_ = trocar;
    set_tool_pose(se3::make_pose<double>(R, trocar + depth * z));
  }
  /// The trocar point reported in the ground truth (informational).
  [[nodiscard]] const Vec3<double>& trocar() const noexcept { return trocar_; }
  void set_trocar(const Vec3<double>& p) noexcept { trocar_ = p; }

  /// Marker-less instruments (drawn opaque over the organ and the lasers).
  void set_instruments(std::vector<Cylinder> instruments) { instruments_ = std::move(instruments); }
  [[nodiscard]] const std::vector<Cylinder>& instruments() const noexcept { return instruments_; }

  [[nodiscard]] Pose3<double> camera_pose_at(double t) const {
    return camera_trajectory_ ? camera_trajectory_(t) : camera_.T_world_cam();
  }
  [[nodiscard]] Pose3<double> tool_pose_at(double t) const {
    return tool_trajectory_ ? tool_trajectory_(t) : T_world_tool_;
  }

  /// Time at which field f of the frame starting at t is exposed.
  [[nodiscard]] double field_time(double t, Field f) const noexcept {
    if (!config_.interlaced) return t;
    return f == config_.first_field ? t : t + config_.field_period_s;
  }

  // ---- rendering ------------------------------------------------------------------------------

  /// Render the grey frame whose first field is exposed at time t; fills `truth` when given.
  Status render(double t, ImageView<std::uint8_t> out, FrameTruth* truth = nullptr) {
    TROCAR_TRY(refresh_if_config_changed());
    if (out.width() != camera_.width() || out.height() != camera_.height())
      return fail(Errc::kInvalidArgument, "EndoscopeScene::render: output size differs from the camera's");
    if (!std::isfinite(t)) return fail(Errc::kNotFinite, "EndoscopeScene::render: time is not finite");
    FrameTruth local;
    FrameTruth& tr = truth ? *truth : local;
    tr = FrameTruth{};
    tr.time = t;
    const Field fields[2] = {config_.first_field, other(config_.first_field)};
    const int passes = config_.interlaced ? 2 : 1;
    for (int k = 0; k < passes; ++k) {
      const Field f = fields[k];
      const double tf = field_time(t, f);
      camera_.set_pose(camera_pose_at(tf));
      const Pose3<double> T_world_tool = tool_pose_at(tf);
      const int row0 = config_.interlaced ? first_row(f) : 0;
      const int row_step = config_.interlaced ? 2 : 1;
      cast_grid(tf);
      fill_background(out, row0, row_step);
      prepare_segments(tf, T_world_tool);
      const bool laser_here = !config_.interlaced || f == config_.laser_field;
      const bool led_here = !config_.interlaced || f != config_.laser_field;
      if (laser_here) draw_lasers(out, tf, f, T_world_tool, row0, row_step, tr);
      draw_cylinders(out, row0, row_step);
      if (led_here) draw_leds(out, tf, f, T_world_tool, row0, row_step, tr);
    }
    add_noise(out, t);
    fill_frame_truth(t, tr);
    camera_.set_pose(camera_pose_at(t));
    return ok();
  }

  /// Render a BGR frame (tissue tinted red, saturation stays white); same geometry as render().
  Status render_bgr(double t, ImageView<Bgr> out, FrameTruth* truth = nullptr) {
    if (out.width() != camera_.width() || out.height() != camera_.height())
      return fail(Errc::kInvalidArgument,
                  "EndoscopeScene::render_bgr: output size differs from the camera's");
    grey_.resize(out.width(), out.height());
    TROCAR_TRY(render(t, grey_.view(), truth));
    for (int y = 0; y < out.height(); ++y) {
      const std::uint8_t* g = grey_.view().row(y);
      Bgr* o = out.row(y);
      for (int x = 0; x < out.width(); ++x) {
        const int v = g[x];
        o[x] = v >= 250 ? Bgr{255, 255, 255}
                        : Bgr{static_cast<std::uint8_t>(v * 9 / 20), static_cast<std::uint8_t>(v * 13 / 20),
                              static_cast<std::uint8_t>(std::min(255, v * 5 / 4))};
      }
    }
    return ok();
  }

 private:
  struct Node {
    float u{0}, v{0}, shade{0};
  };

  BasicEndoscopeScene(const EndoscopeConfig& c, const Organ<double>& organ, const PinholeCamera<double>& cam,
                      std::uint64_t seed)
      : config_(c), organ_(organ), camera_(cam), seed_(seed), gauss_(splitmix64(seed ^ 0xA11CEULL)) {
    build();
  }

  static Status validate(const EndoscopeConfig& config) {
    if (!(config.field_period_s > 0.0))
      return fail(Errc::kInvalidArgument, "EndoscopeScene: field period must be > 0");
    if (config.grid_step < 2 || config.grid_step > 256)
      return fail(Errc::kInvalidArgument, "EndoscopeScene: grid step must be in [2, 256]");
    if (!(config.noise_sigma >= 0.0) || !(config.texel_m > 0.0) || !(config.reference_distance > 0.0))
      return fail(Errc::kInvalidArgument,
                  "EndoscopeScene: noise must be >= 0, texel and reference distance > 0");
    if (config.speckles < 0 || !(config.specular_radius_px > 0.0))
      return fail(Errc::kInvalidArgument, "EndoscopeScene: speckles must be >= 0, specular radius > 0");
    return ok();
  }

  // (Re)build everything that depends on the configuration: grid, texture, highlight.
  void build() {
    const int g = config_.grid_step;
    nx_ = (config_.intrinsics.width - 1 + g - 1) / g + 1;
    ny_ = (config_.intrinsics.height - 1 + g - 1) / g + 1;
    nodes_.assign(static_cast<std::size_t>(nx_) * static_cast<std::size_t>(ny_), Node{});
    row_nodes_.assign(static_cast<std::size_t>(nx_), Node{});
    make_texture(seed_);
    make_highlight();
    built_for_ = config_;
  }

  static bool same_intrinsics(const Intrinsics<double>& a, const Intrinsics<double>& b) noexcept {
    return a.fx == b.fx && a.fy == b.fy && a.cx == b.cx && a.cy == b.cy && a.skew == b.skew && a.k1 == b.k1 &&
           a.k2 == b.k2 && a.width == b.width && a.height == b.height;
  }

  // Pick up configuration changes made through mutable_config().
  Status refresh_if_config_changed() {
    const EndoscopeConfig& c = config_;
    const EndoscopeConfig& b = built_for_;
    TROCAR_TRY(validate(c));
    if (!same_intrinsics(c.intrinsics, b.intrinsics)) {
      auto cam = PinholeCamera<double>::create(c.intrinsics, camera_.T_world_cam());
      if (!cam) return cam.error();
      camera_ = *cam;
      build();
      return ok();
    }
    if (c.grid_step != b.grid_step || c.tissue_mean != b.tissue_mean ||
        c.tissue_contrast != b.tissue_contrast || c.speckles != b.speckles || c.texel_m != b.texel_m ||
        c.specular != b.specular || c.specular_radius_px != b.specular_radius_px)
      build();
    return ok();
  }

  void make_texture(std::uint64_t seed) {
    constexpr int N = kTex;
    std::vector<float> acc(static_cast<std::size_t>(N) * N, 0.0f);
    Rng rng(splitmix64(seed ^ 0x7E47ULL));  // same stream on every standard library
    float total_amp = 0.0f;
    for (int cell = 128, oct = 0; cell >= 2; cell /= 2, ++oct) {
      const int m = N / cell;
      std::vector<float> lattice(static_cast<std::size_t>(m) * m);
      for (auto& v : lattice) v = static_cast<float>(rng.uniform(-1.0, 1.0));
      const float amp = std::pow(0.62f, static_cast<float>(oct));
      total_amp += amp * amp;
      for (int y = 0; y < N; ++y) {
        const int j = y / cell;
        float fy = static_cast<float>(y % cell) / static_cast<float>(cell);
        fy = fy * fy * (3.0f - 2.0f * fy);
        for (int x = 0; x < N; ++x) {
          const int i = x / cell;
          float fx = static_cast<float>(x % cell) / static_cast<float>(cell);
          fx = fx * fx * (3.0f - 2.0f * fx);
          auto L = [&](int a, int b) { return lattice[static_cast<std::size_t>((b % m) * m + (a % m))]; };
          const float top = L(i, j) + fx * (L(i + 1, j) - L(i, j));
          const float bot = L(i, j + 1) + fx * (L(i + 1, j + 1) - L(i, j + 1));
          acc[static_cast<std::size_t>(y) * N + x] += amp * (top + fy * (bot - top));
        }
      }
    }
    // Value noise of amplitude-weighted uniforms has std ~ sqrt(sum amp^2 / 3) * ~0.6.
    const float sd = std::sqrt(total_amp / 3.0f) * 0.6f;
    texture_.assign(static_cast<std::size_t>(N) * N, 0);
    for (std::size_t k = 0; k < acc.size(); ++k) {
      const float v =
          static_cast<float>(config_.tissue_mean) + static_cast<float>(config_.tissue_contrast) * acc[k] / sd;
      texture_[k] = static_cast<std::uint16_t>(std::clamp(v, 8.0f, 240.0f));
    }
    // Speckles: small saturated reflections that move with the organ.
    for (int s = 0; s < config_.speckles; ++s) {
      const int cx = static_cast<int>(rng.below(N)), cy = static_cast<int>(rng.below(N));
      const auto r = static_cast<float>(rng.uniform(0.8, 2.6));
      const int ri = static_cast<int>(std::ceil(r));
      for (int dy = -ri; dy <= ri; ++dy)
        for (int dx = -ri; dx <= ri; ++dx)
          if (static_cast<float>(dx * dx + dy * dy) <= r * r)
            texture_[static_cast<std::size_t>(((cy + dy) & (N - 1)) * N + ((cx + dx) & (N - 1)))] = 2000;
    }
  }

  void make_highlight() {
    const int W = config_.intrinsics.width, H = config_.intrinsics.height;
    highlight_.resize(W, H);
    const double cx = 0.5 * (W - 1), cy = 0.5 * (H - 1), s = config_.specular_radius_px;
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const double r2 = (x - cx) * (x - cx) + (y - cy) * (y - cy);
        const double v = config_.specular ? 400.0 * std::exp(-0.5 * r2 / (s * s)) : 0.0;
        highlight_(x, y) = static_cast<std::uint16_t>(std::min(1000.0, v));
      }
  }

  // Ray-cast the organ on the coarse grid at time tf.
  void cast_grid(double tf) {
    const Pose3<double> T_organ_world = organ_.T_world_organ(tf).inverse();
    const Vec3<double> c = camera_.centre_world();
    const double inv_texel = 1.0 / config_.texel_m;
    const bool curved = organ_.shape() == OrganShape::Ellipsoid;
    for (int j = 0; j < ny_; ++j)
      for (int i = 0; i < nx_; ++i) {
        const Vec2<double> uv(i * config_.grid_step, j * config_.grid_step);
        const Vec3<double> d = camera_.ray_world(uv);
        Node& n = nodes_[static_cast<std::size_t>(j * nx_ + i)];
        const auto hit = organ_.intersect(c, d, tf);
        if (!hit || hit->t > kMaxRange) {  // grazing hits far away: treat as no organ
          n = Node{};
          continue;
        }
        const Vec3<double> p = T_organ_world * hit->point;
        const double lambert = std::abs(hit->normal.dot(d));
        const double falloff = std::min(1.6, config_.reference_distance / hit->t);
        // Texture coordinates stay far inside int range (kMaxRange bounds them).
        n.u = static_cast<float>((p.x() + (curved ? 0.5 * p.z() : 0.0)) * inv_texel);
        n.v = static_cast<float>((p.y() + (curved ? 0.3 * p.z() : 0.0)) * inv_texel);
        n.shade = static_cast<float>((0.35 + 0.65 * lambert) * falloff);
      }
  }

  void fill_background(ImageView<std::uint8_t> out, int row0, int row_step) {
    const int W = out.width(), H = out.height(), g = config_.grid_step;
    const float inv_g = 1.0f / static_cast<float>(g);
    const std::uint16_t* tex = texture_.data();
    for (int y = row0; y < H; y += row_step) {
      const int j = y / g;
      const float fy = static_cast<float>(y - j * g) * inv_g;
      const Node* top = &nodes_[static_cast<std::size_t>(j * nx_)];
      const Node* bot = &nodes_[static_cast<std::size_t>(std::min(j + 1, ny_ - 1) * nx_)];
      for (int i = 0; i < nx_; ++i) {
        row_nodes_[static_cast<std::size_t>(i)] =
            Node{top[i].u + fy * (bot[i].u - top[i].u), top[i].v + fy * (bot[i].v - top[i].v),
                 top[i].shade + fy * (bot[i].shade - top[i].shade)};
      }
      std::uint8_t* o = out.row(y);
      const std::uint16_t* hl = highlight_.view().row(y);
      for (int i = 0; i + 1 < nx_ && i * g < W; ++i) {
        const Node a = row_nodes_[static_cast<std::size_t>(i)],
                   b = row_nodes_[static_cast<std::size_t>(i + 1)];
        const float du = (b.u - a.u) * inv_g, dv = (b.v - a.v) * inv_g, ds = (b.shade - a.shade) * inv_g;
        float u = a.u, v = a.v, s = a.shade;
        const int x1 = std::min(W, (i + 1) * g);
        const bool lit = a.shade > 0.0f || b.shade > 0.0f;
        for (int x = i * g; x < x1; ++x) {
          int val = 0;
          if (lit) {
            const int iu = static_cast<int>(u) & (kTex - 1);
            const int iv = static_cast<int>(v) & (kTex - 1);
            val = static_cast<int>(s * static_cast<float>(tex[iv * kTex + iu])) + hl[x];
          }
          o[x] = static_cast<std::uint8_t>(val > 255 ? 255 : val);
          u += du;
          v += dv;
          s += ds;
        }
      }
    }
  }

  // Occlusion of a 3-D point seen from the camera by the organ.
  [[nodiscard]] bool organ_occludes(const Vec3<double>& p, double tf) const {
    const Vec3<double> c = camera_.centre_world();
    const Vec3<double> d = p - c;
    const double dist = d.norm();
    const auto hit = organ_.intersect(c, d / dist, tf);
    return hit && hit->t < dist - 1e-4;
  }

  // True when the pixel of this field nearest to uv is already saturated before the marker is drawn.
  static bool background_saturated(ImageView<std::uint8_t> out, const Vec2<double>& uv, int row0,
                                   int row_step) noexcept {
    const int x = static_cast<int>(std::lround(uv.x()));
    int y = static_cast<int>(std::lround(uv.y()));
    y += ((y - row0) % row_step + row_step) % row_step;
    if (x < 0 || x >= out.width() || y < 0 || y >= out.height()) return false;
    return out(x, y) == 255;
  }

  static void add_saturating(std::uint8_t& px, int add) noexcept {
    const int v = px + add;
    px = static_cast<std::uint8_t>(v > 255 ? 255 : v);
  }

  void draw_lasers(ImageView<std::uint8_t> out, double tf, Field f, const Pose3<double>& T_world_tool,
                   int row0, int row_step, FrameTruth& tr) {
    const LaserHolder& L = config_.lasers;
    const Mat3<double> R = T_world_tool.linear();
    const Vec3<double> head = T_world_tool * Vec3<double>(0.0, 0.0, L.head_offset);
    for (int k = 0; k < 4; ++k) {
      MarkerTruth& m = tr.lasers[static_cast<std::size_t>(k)];
      m = MarkerTruth{hw::MarkerGroup::Lasers, k, f, tf};
      const double a = 0.5 * std::numbers::pi * k;
      const Vec3<double> radial(std::cos(a), std::sin(a), 0.0);
      const Vec3<double> origin = head + R * (L.radius * radial);
      const Vec3<double> dir =
          R * (Vec3<double>(0.0, 0.0, 1.0) + std::tan(L.divergence) * radial).normalized();
      const auto hit = organ_.intersect(origin, dir, tf);
      if (!hit) continue;
      m.p_world = hit->point;
      const Vec3<double> p_cam = camera_.T_cam_world() * hit->point;
      const auto uv = camera_.project_camera(p_cam);
      if (!uv) continue;
      m.uv = *uv;
      m.radius_px = L.spot_sigma * camera_.intrinsics().fx / p_cam.z();
      if (!config_.lasers_on || !L.enabled[static_cast<std::size_t>(k)] || organ_occludes(hit->point, tf))
        continue;
      if (!camera_.in_image(*uv, -3.0 * m.radius_px)) continue;
      m.saturated_centre = background_saturated(out, m.uv, row0, row_step);
      draw_gaussian(out, m.uv, m.radius_px, L.peak, row0, row_step);
      m.drawn = camera_.in_image(*uv);
      // Instruments (and the tool's own shaft) are drawn over the spots afterwards.
      m.visible = m.drawn && !covered(m.uv, p_cam.z(), false);
    }
  }

  static void draw_gaussian(ImageView<std::uint8_t> out, const Vec2<double>& c, double sigma, double peak,
                            int row0, int row_step) {
    const double r = 3.5 * sigma + 1.0;
    const int x0 = std::max(0, static_cast<int>(std::floor(c.x() - r)));
    const int x1 = std::min(out.width() - 1, static_cast<int>(std::ceil(c.x() + r)));
    int y0 = std::max(0, static_cast<int>(std::floor(c.y() - r)));
    const int y1 = std::min(out.height() - 1, static_cast<int>(std::ceil(c.y() + r)));
    y0 += ((y0 - row0) % row_step + row_step) % row_step;
    const double k = -0.5 / (sigma * sigma);
    for (int y = y0; y <= y1; y += row_step) {
      std::uint8_t* o = out.row(y);
      const double dy2 = (y - c.y()) * (y - c.y());
      for (int x = x0; x <= x1; ++x) {
        const double dx = x - c.x();
        add_saturating(o[x], static_cast<int>(std::lround(peak * std::exp(k * (dx * dx + dy2)))));
      }
    }
  }

  struct Segment2 {
    Vec2<double> a, b;    // tip and far end in the image
    double ra{0}, rb{0};  // radii in pixels
    double dark_fraction{0};
    double grey{100};
    bool stripe{false};
    double depth_tip{0};   // camera z of the tip end
    double depth_end{0};   // camera z of the far end
    bool is_shaft{false};  // the laser instrument's own shaft
    bool valid{false};
  };

  [[nodiscard]] Segment2 project_cylinder(const Cylinder& c, const Vec3<double>& tip) const {
    Segment2 s;
    const Vec3<double> tip_cam = camera_.T_cam_world() * tip;
    Vec3<double> end_cam = camera_.T_cam_world() * (tip + c.length * c.axis);
    const double near = 0.005;
    Vec3<double> a = tip_cam, b = end_cam;
    if (a.z() < near && b.z() < near) return s;
    double len = c.length, dark = c.dark_tip_length;
    if (a.z() < near) {  // clip the tip end
      const double u = (near - a.z()) / (b.z() - a.z());
      a = a + u * (b - a);
      dark = std::max(0.0, dark - u * len);
      len *= (1.0 - u);
    } else if (b.z() < near) {
      const double u = (near - a.z()) / (b.z() - a.z());
      b = a + u * (b - a);
      len *= u;
    }
    const auto pa = camera_.project_camera(a), pb = camera_.project_camera(b);
    if (!pa || !pb) return s;
    s.a = *pa;
    s.b = *pb;
    s.ra = c.radius * camera_.intrinsics().fx / a.z();
    s.rb = c.radius * camera_.intrinsics().fx / b.z();
    s.dark_fraction = len > 0 ? dark / len : 0.0;
    s.grey = c.grey;
    s.stripe = c.specular_stripe;
    s.depth_tip = a.z();
    s.depth_end = b.z();
    s.valid = true;
    return s;
  }

  // Distance test of pixel q against a projected cylinder; returns (inside, s along, d/r across).
  static bool inside(const Segment2& s, const Vec2<double>& q, double& along, double& across) noexcept {
    const Vec2<double> ab = s.b - s.a;
    const double L2 = ab.squaredNorm();
    double t = L2 > 0 ? (q - s.a).dot(ab) / L2 : 0.0;
    if (t < 0.0) {
      // A hemispherical tip cap.
      const double r = s.ra;
      const double d = (q - s.a).norm();
      if (d > r) return false;
      along = 0.0;
      across = d / r;
      return true;
    }
    if (t > 1.0) return false;
    const Vec2<double> foot = s.a + t * ab;
    const double r = s.ra + t * (s.rb - s.ra);
    const Vec2<double> n(-ab.y(), ab.x());
    const double d = (q - foot).dot(n) / std::sqrt(L2);
    if (std::abs(d) > r) return false;
    along = t;
    across = d / r;
    return true;
  }

  void draw_segment(ImageView<std::uint8_t> out, const Segment2& s, int row0, int row_step) const {
    const double rmax = std::max(s.ra, s.rb) + 1.0;
    const int x0 = std::max(0, static_cast<int>(std::floor(std::min(s.a.x(), s.b.x()) - rmax)));
    const int x1 = std::min(out.width() - 1, static_cast<int>(std::ceil(std::max(s.a.x(), s.b.x()) + rmax)));
    int y0 = std::max(0, static_cast<int>(std::floor(std::min(s.a.y(), s.b.y()) - rmax)));
    const int y1 = std::min(out.height() - 1, static_cast<int>(std::ceil(std::max(s.a.y(), s.b.y()) + rmax)));
    if (x0 > x1 || y0 > y1) return;
    y0 += ((y0 - row0) % row_step + row_step) % row_step;
    for (int y = y0; y <= y1; y += row_step) {
      std::uint8_t* o = out.row(y);
      for (int x = x0; x <= x1; ++x) {
        double along = 0, across = 0;
        if (!inside(s, Vec2<double>(x, y), along, across)) continue;
        int v;
        if (along < s.dark_fraction) {
          v = 28 + static_cast<int>(12.0 * (1.0 - across * across));
        } else {
          v = static_cast<int>(s.grey * (0.55 + 0.45 * std::sqrt(std::max(0.0, 1.0 - across * across))));
          if (s.stripe && across > -0.45 && across < -0.15) v = 255;
        }
        o[x] = static_cast<std::uint8_t>(std::clamp(v, 0, 255));
      }
    }
  }

  // Project the tool shaft and the marker-less instruments at time tf, farthest first.
  void prepare_segments(double tf, const Pose3<double>& T_world_tool) {
    n_segs_ = 0;
    if (config_.draw_tool_shaft) {
      Cylinder shaft;
      shaft.tip = T_world_tool.translation();
      shaft.axis = -T_world_tool.linear().col(2);
      shaft.radius = config_.tool_radius;
      shaft.dark_tip_length = 0.0;
      shaft.grey = 95.0;
      shaft.specular_stripe = false;
      Segment2 seg = project_cylinder(shaft, shaft.tip);
      seg.is_shaft = true;
      if (seg.valid) segs_[n_segs_++] = seg;
    }
    for (std::size_t i = 0; i < instruments_.size() && i < kMaxInstruments; ++i) {
      const Cylinder& c = instruments_[i];
      const Segment2 seg = project_cylinder(c, c.tip + tf * c.velocity);
      if (seg.valid) segs_[n_segs_++] = seg;
    }
    std::sort(segs_.begin(), segs_.begin() + static_cast<std::ptrdiff_t>(n_segs_),
              [](const Segment2& a, const Segment2& b) { return a.depth_tip > b.depth_tip; });
  }

  void draw_cylinders(ImageView<std::uint8_t> out, int row0, int row_step) const {
    for (std::size_t k = 0; k < n_segs_; ++k) draw_segment(out, segs_[k], row0, row_step);
  }

  // True when pixel q is covered by a prepared segment nearer than `depth` (camera z, m). With
  // skip_shaft the tool's own shaft does not count (the LEDs sit on it).
  [[nodiscard]] bool covered(const Vec2<double>& q, double depth, bool skip_shaft) const noexcept {
    for (std::size_t k = 0; k < n_segs_; ++k) {
      const Segment2& seg = segs_[k];
      if (skip_shaft && seg.is_shaft) continue;
      double along = 0, across = 0;
      if (!inside(seg, q, along, across)) continue;
      // 1/z is affine along the projected segment.
      const double inv_z = 1.0 / seg.depth_tip + along * (1.0 / seg.depth_end - 1.0 / seg.depth_tip);
      if (1.0 / inv_z < depth) return true;
    }
    return false;
  }

  void draw_leds(ImageView<std::uint8_t> out, double tf, Field f, const Pose3<double>& T_world_tool, int row0,
                 int row_step, FrameTruth& tr) const {
    const LedStrip& L = config_.leds;
    const Mat3<double> R = T_world_tool.linear();
    const Vec3<double> normal = R.col(0), e1 = R.col(2), e2 = R.col(1);
    for (int k = 0; k < 3; ++k) {
      MarkerTruth& m = tr.leds[static_cast<std::size_t>(k)];
      m = MarkerTruth{hw::MarkerGroup::Leds, k, f, tf};
      // The LED sits on the shaft surface, facing +x of the tool frame.
      const Vec3<double> centre_axis =
          T_world_tool * Vec3<double>(0.0, 0.0, L.offsets[static_cast<std::size_t>(k)]);
      const Vec3<double> c = centre_axis + config_.tool_radius * normal;
      m.p_world = c;
      m.p_axis = centre_axis;
      const Vec3<double> c_cam = camera_.T_cam_world() * c;
      const auto uv = camera_.project_camera(c_cam);
      if (!uv) continue;
      const auto ua = camera_.project(c + L.radius * e1), ub = camera_.project(c + L.radius * e2);
      if (!ua || !ub) continue;
      m.uv = *uv;
      const Vec2<double> a1 = *ua - *uv, a2 = *ub - *uv;
      m.radius_px = 0.5 * (a1.norm() + a2.norm());
      const bool facing = normal.dot(camera_.centre_world() - c) > 0.0;
      if (!config_.leds_on || !facing || organ_occludes(c, tf) || !camera_.in_image(*uv, -m.radius_px))
        continue;
      m.saturated_centre = background_saturated(out, *uv, row0, row_step);
      draw_disc(out, *uv, a1, a2, L.peak, row0, row_step, c_cam.z());
      m.drawn = camera_.in_image(*uv);
      m.visible = m.drawn && !covered(*uv, c_cam.z(), true);
    }
  }

  void draw_disc(ImageView<std::uint8_t> out, const Vec2<double>& c, const Vec2<double>& a1,
                 const Vec2<double>& a2, double peak, int row0, int row_step, double depth) const {
    Mat2<double> M;
    M.col(0) = a1;
    M.col(1) = a2;
    if (std::abs(M.determinant()) < 1e-9) return;
    const Mat2<double> Minv = M.inverse();
    const double rmax = std::max(a1.norm(), a2.norm()) + 1.5;
    const double minor = std::max(0.5, std::min(a1.norm(), a2.norm()));
    const double soft = 0.7 / minor;  // about 0.7 px of soft edge
    const int x0 = std::max(0, static_cast<int>(std::floor(c.x() - rmax)));
    const int x1 = std::min(out.width() - 1, static_cast<int>(std::ceil(c.x() + rmax)));
    int y0 = std::max(0, static_cast<int>(std::floor(c.y() - rmax)));
    const int y1 = std::min(out.height() - 1, static_cast<int>(std::ceil(c.y() + rmax)));
    y0 += ((y0 - row0) % row_step + row_step) % row_step;
    for (int y = y0; y <= y1; y += row_step) {
      std::uint8_t* o = out.row(y);
      for (int x = x0; x <= x1; ++x) {
        const Vec2<double> ab = Minv * (Vec2<double>(x, y) - c);
        const double rho = ab.norm();
        double w = (1.0 + soft - rho) / (2.0 * soft);
        if (w <= 0.0) continue;
        if (covered(Vec2<double>(x, y), depth, true)) continue;  // behind an instrument
        w = std::min(1.0, w);
        add_saturating(o[x], static_cast<int>(std::lround(peak * w)));
      }
    }
  }

  void add_noise(ImageView<std::uint8_t> out, double t) const {
    if (config_.noise_sigma <= 0.0) return;
    const int scale = static_cast<int>(std::lround(config_.noise_sigma * 256.0));
    const std::int16_t* g = gauss_.data();
    for (int y = 0; y < out.height(); ++y) {
      std::uint8_t* o = out.row(y);
      std::size_t idx = hash_time(seed_, t, static_cast<std::uint64_t>(y)) & (GaussianTable::kSize - 1);
      for (int x = 0; x < out.width(); ++x) {
        const int v = o[x];
        if (v == 255) continue;  // saturated pixels stay clipped
        const int n = (g[idx] * scale) >> 16;
        idx = (idx + 1) & (GaussianTable::kSize - 1);
        const int r = v + n;
        o[x] = static_cast<std::uint8_t>(r < 0 ? 0 : (r > 255 ? 255 : r));
      }
    }
  }

  void fill_frame_truth(double t, FrameTruth& tr) {
    camera_.set_pose(camera_pose_at(t));
    tr.T_world_cam = camera_.T_world_cam();
    tr.T_world_tool = tool_pose_at(t);
    Vec2<double> sum = Vec2<double>::Zero();
    for (const auto& m : tr.lasers)
      if (m.visible) {
        sum += m.uv;
        ++tr.visible_lasers;
      }
    if (tr.visible_lasers > 0) tr.laser_centre_uv = sum / tr.visible_lasers;
    const Vec3<double> tip = tr.T_world_tool.translation();
    const Vec3<double> z = tr.T_world_tool.linear().col(2);
    // Ahead of the tip first (inside a cavity the wall behind would be hit), then from behind it
    // (a tip touching or just past the surface).
    auto hit = organ_.intersect(tip - 0.001 * z, z, t);
    if (!hit) hit = organ_.intersect(tip - 0.5 * z, z, t);
    if (hit) {
      tr.axis_hits_organ = true;
      tr.axis_point_world = hit->point;
      const auto uv = camera_.project(hit->point);
      tr.axis_point_uv = uv ? *uv : Vec2<double>::Zero();
      tr.tip_to_organ = (hit->point - tip).dot(z);
      tr.d0 = (hit->point - (tip + config_.leds.offsets[0] * z)).norm();
    }
    for (std::size_t i = 0; i < instruments_.size() && i < 4; ++i) {
      const Vec3<double> p = instruments_[i].tip + t * instruments_[i].velocity;
      const auto uv = camera_.project(p);
      tr.instrument_tip_visible[i] = uv && camera_.in_image(*uv);
      tr.instrument_tip_uv[i] = uv ? *uv : Vec2<double>::Zero();
      if (tr.instrument_tip_visible[i]) ++tr.instruments_in_image;
    }
  }

  static constexpr int kTex = 1024;
  static constexpr double kMaxRange = 2.0;  ///< organ hits farther than this (m) are not drawn

  EndoscopeConfig config_;
  Organ<double> organ_;
  PinholeCamera<double> camera_;
  std::uint64_t seed_;
  GaussianTable gauss_;
  PoseFn camera_trajectory_{};
  PoseFn tool_trajectory_{};
  Pose3<double> T_world_tool_{Pose3<double>::Identity()};
  Vec3<double> trocar_{Vec3<double>::Zero()};
  std::vector<Cylinder> instruments_;
  std::vector<std::uint16_t> texture_;
  Image<std::uint16_t> highlight_;
  Image<std::uint8_t> grey_;
  std::vector<Node> nodes_;
  std::vector<Node> row_nodes_;
  int nx_{0}, ny_{0};
  static constexpr std::size_t kMaxInstruments = 8;  ///< marker-less instruments drawn
  std::array<Segment2, kMaxInstruments + 1> segs_{};
  std::size_t n_segs_{0};
  EndoscopeConfig built_for_{};  ///< the configuration the precomputed state was built for
};

/// S is unused: a class template only so that its member functions are compiled where they are
/// called, not in every includer (docs/index.md, "Compile time").
using EndoscopeScene = BasicEndoscopeScene<double>;

/// A simulated interlaced camera over an EndoscopeScene: each grab() renders the next frame
/// (frame period = two field periods). Satisfies hw::InterlacedCamera.
template <typename S = double>
class BasicSimInterlacedCamera {
 public:
  using pixel_type = std::uint8_t;

  explicit BasicSimInterlacedCamera(BasicEndoscopeScene<S>& scene, double t0 = 0.0)
      : scene_(&scene), t_(t0), image_(scene.camera().width(), scene.camera().height()) {}

  Result<hw::InterlacedFrame<std::uint8_t>> grab() {
    TROCAR_TRY(scene_->render(t_, image_.view(), &truth_));
    hw::InterlacedFrame<std::uint8_t> f;
    f.image = image_.cview();
    f.timestamp_s = t_;
    f.field_period_s = scene_->config().field_period_s;
    f.first_field = scene_->config().first_field;
    f.sequence = sequence_++;
    t_ += 2.0 * scene_->config().field_period_s;
    return f;
  }
  [[nodiscard]] int width() const { return image_.width(); }
  [[nodiscard]] int height() const { return image_.height(); }
  /// Ground truth of the last grabbed frame.
  [[nodiscard]] const FrameTruth& truth() const noexcept { return truth_; }
  [[nodiscard]] double time() const noexcept { return t_; }

 private:
  BasicEndoscopeScene<S>* scene_;
  double t_;
  Image<std::uint8_t> image_;
  FrameTruth truth_{};
  std::uint64_t sequence_{0};
};

/// S is unused: a class template only so that its member functions are compiled where they are
/// called, not in every includer (docs/index.md, "Compile time").
using SimInterlacedCamera = BasicSimInterlacedCamera<double>;

static_assert(hw::InterlacedCamera<SimInterlacedCamera>);

}  // namespace trocar::sim

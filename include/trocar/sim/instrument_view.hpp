// A simulated marker-less laparoscopic view for Agustinos 2014 §III.A: grey metallic instruments
// (shaded shaft, specular stripe, darker tip part) through their insertion points over a textured
// tissue plane (a photograph or a procedural texture) with speculars, light fall-off and noise,
// with ground truth (3-D and 2-D axes, borders, tip); and a camera on the simulated holder.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <type_traits>
#include <vector>

#include "trocar/control/endoscope_holder.hpp"
#include "trocar/core/image.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/random.hpp"
#include "trocar/core/result.hpp"
#include "trocar/hw/camera.hpp"
#include "trocar/sim/camera.hpp"
#include "trocar/sim/clock.hpp"
#include "trocar/sim/joint_robot.hpp"
#include "trocar/vision/instrument_model.hpp"

namespace trocar::sim {

/// One simulated instrument (world frame, metres; grey levels 0-255).
struct SimInstrument {
  Vec3<double> insertion{Vec3<double>::Zero()};   ///< insertion point
  Vec3<double> direction{Vec3<double>::UnitZ()};  ///< unit, into the body
  double depth_m{0.12};                           ///< insertion point to the far end of the tip part
  double radius_m{0.0025};                        ///< shaft radius
  double tip_length_m{0.012};                     ///< darker end part (jaws); the shaft ends before it
  double shaft_grey{165.0};
  double tip_grey{55.0};
  double specular{90.0};       ///< peak of the specular stripe on the shaft
  double stripe_offset{0.35};  ///< stripe position across the shaft, -1..1
  bool visible{true};
  /// End of the shaft (the paper's "tip"): insertion + (depth - tip_length) direction.
  [[nodiscard]] Vec3<double> shaft_end() const noexcept {
    return insertion + (depth_m - tip_length_m) * direction;
  }
};

/// A specular highlight on the tissue (plane coordinates, m).
struct TissueSpecular {
  Vec2<double> centre{Vec2<double>::Zero()};
  double sigma_m{0.002};
  double amplitude{120.0};
};

/// Ground truth of one instrument in one camera.
struct InstrumentTruth {
  bool in_view{false};  ///< some of its axis is in the image
  Vec3<double> insertion_cam{Vec3<double>::Zero()};
  Vec3<double> direction_cam{Vec3<double>::UnitZ()};
  Vec3<double> tip_cam{Vec3<double>::Zero()};  ///< shaft end
  Vec2<double> tip_px{Vec2<double>::Zero()};
  bool tip_in_image{false};
  vision::CylinderImage<double> image{};  ///< 2-D axis and borders
};

/// The scene: a textured tissue plane (z = 0 of T_world_tissue, the texture centred on its origin),
/// instruments and speculars, rendered into images of `Pixel` (grey levels 0-255, clamped to the
/// pixel's range). render() is noexcept and allocation-free.
template <PixelType Pixel = std::uint8_t>
class BasicInstrumentScene {
 public:
  /// texture: grey levels (any range, mapped by gain and offset), metres per texel > 0.
  [[nodiscard]] static Result<BasicInstrumentScene> create(const Image<float>& texture,
                                                           double metres_per_texel,
                                                           const Pose3d& T_world_tissue) {
    if (texture.empty()) return fail(Errc::kEmptyInput, "InstrumentScene: empty texture");
    if (!(metres_per_texel > 0.0) || !std::isfinite(metres_per_texel))
      return fail(Errc::kInvalidArgument, "InstrumentScene: metres_per_texel must be positive");
    if (!T_world_tissue.matrix().allFinite())
      return fail(Errc::kNotFinite, "InstrumentScene: non-finite pose");
    BasicInstrumentScene s;
    s.texture_ = texture;
    s.mpt_ = metres_per_texel;
    s.T_tissue_world_ = T_world_tissue.inverse();
    return s;
  }

  std::vector<SimInstrument> instruments;
  std::vector<TissueSpecular> speculars;
  double gain{0.7};  ///< texture grey * gain + offset
  double offset{30.0};
  double noise_sigma{2.0};  ///< Gaussian pixel noise, grey levels
  double falloff{0.35};     ///< light fall-off towards the image corners (fraction)

  /// Render the view of `camera` into `out` (the camera's size; 8 bit). Distortion is ignored.
  Status render(const PinholeCamera<double>& camera, ImageView<Pixel> out, Rng& rng) const noexcept {
    const auto& k = camera.intrinsics();
    if (out.width() != k.width || out.height() != k.height)
      return fail(Errc::kInvalidArgument, "InstrumentScene::render: image is not the camera's size");
    const Pose3d T_tissue_cam = T_tissue_world_ * camera.T_world_cam();
    const Mat3<double> Rt = T_tissue_cam.linear();
    const Vec3<double> ot = T_tissue_cam.translation();
    const Pose3d& T_wc = camera.T_world_cam();
    const Mat3<double> Rw = T_wc.linear();
    const Vec3<double> ow = T_wc.translation();
    const double r_corner2 = 0.25 * (double(k.width) * k.width + double(k.height) * k.height) / (k.fx * k.fx);
    for (int y = 0; y < out.height(); ++y) {
      Pixel* row = out.row(y);
      for (int x = 0; x < out.width(); ++x) {
        const double ny = (y - k.cy) / k.fy;
        const double nx = (x - k.cx - k.skew * ny) / k.fx;
        const Vec3<double> rc = Vec3<double>(nx, ny, 1.0);
        const double rn = rc.norm();
        // Tissue.
        double value = 0.0;
        const Vec3<double> rt = Rt * rc;
        if (rt.z() * ot.z() < 0.0) {
          const double t = -ot.z() / rt.z();
          const Vec3<double> p = ot + t * rt;
          value = gain * texel(p.x() / mpt_, p.y() / mpt_) + offset;
          for (const TissueSpecular& s : speculars) {
            const double d2 = (p.template head<2>() - s.centre).squaredNorm() / (s.sigma_m * s.sigma_m);
            if (d2 < 16.0) value += s.amplitude * std::exp(-0.5 * d2);
          }
        }
        value *= 1.0 - falloff * std::min(1.0, (nx * nx + ny * ny) / r_corner2);
        // Instruments, far to near (at most a few): blend each over what is behind it.
        const Vec3<double> rw = Rw * (rc / rn);
        double hit_t[8];
        double hit_v[8];
        double hit_c[8];
        int hits = 0;
        for (const SimInstrument& ins : instruments) {
          if (!ins.visible || hits == 8) continue;
          double t = 0.0, v = 0.0, c = 0.0;
          if (shade(ins, ow, rw, k.fx, t, v, c)) {
            hit_t[hits] = t;
            hit_v[hits] = v;
            hit_c[hits] = c;
            ++hits;
          }
        }
        for (int pass = 0; pass < hits; ++pass) {  // farthest first
          int far = -1;
          for (int h = 0; h < hits; ++h)
            if (hit_c[h] >= 0.0 && (far < 0 || hit_t[h] > hit_t[far])) far = h;
          value = hit_c[far] * hit_v[far] + (1.0 - hit_c[far]) * value;
          hit_c[far] = -1.0;
        }
        value += noise_sigma * rng.normal();
        if constexpr (std::is_floating_point_v<Pixel>)
          row[x] = static_cast<Pixel>(value);
        else
          row[x] = static_cast<Pixel>(
              std::clamp(std::lround(value), 0L, static_cast<long>(std::numeric_limits<Pixel>::max())));
      }
    }
    return ok();
  }

  /// Ground truth of instrument i in `camera`.
  [[nodiscard]] InstrumentTruth truth(const PinholeCamera<double>& camera, std::size_t i) const noexcept {
    InstrumentTruth t;
    if (i >= instruments.size()) return t;
    const SimInstrument& ins = instruments[i];
    const Pose3d& T_cw = camera.T_cam_world();
    t.insertion_cam = T_cw * ins.insertion;
    t.direction_cam = T_cw.linear() * ins.direction;
    t.tip_cam = T_cw * ins.shaft_end();
    if (t.tip_cam.z() > 1e-6) {
      const auto& k = camera.intrinsics();
      t.tip_px =
          Vec2<double>(k.fx * t.tip_cam.x() / t.tip_cam.z() + k.skew * t.tip_cam.y() / t.tip_cam.z() + k.cx,
                       k.fy * t.tip_cam.y() / t.tip_cam.z() + k.cy);
      t.tip_in_image = camera.in_image(t.tip_px, 2.0);
    }
    auto cam = vision::PinholeModel<double>::create(camera.intrinsics());
    if (!cam) return t;
    auto ci = vision::project_cylinder<double>(*cam, t.insertion_cam, t.direction_cam, ins.radius_m,
                                               ins.depth_m - ins.tip_length_m);
    if (ci) {
      t.image = *ci;
      t.in_view = ins.visible;
    }
    return t;
  }

 private:
  BasicInstrumentScene() = default;

  /// Bilinear texel, the texture mirrored beyond its borders; plane coordinates in texels.
  [[nodiscard]] double texel(double u, double v) const noexcept {
    const int w = texture_.width(), h = texture_.height();
    u += 0.5 * w;
    v += 0.5 * h;
    const auto mirror = [](double a, int n) {
      const double p = 2.0 * (n - 1);
      a = std::fmod(std::abs(a), p);
      return a > n - 1 ? p - a : a;
    };
    u = std::min(mirror(u, w), w - 1.001);
    v = std::min(mirror(v, h), h - 1.001);
    const int x0 = static_cast<int>(u), y0 = static_cast<int>(v);
    const double fx = u - x0, fy = v - y0;
    return (1 - fy) * ((1 - fx) * texture_(x0, y0) + fx * texture_(x0 + 1, y0)) +
           fy * ((1 - fx) * texture_(x0, y0 + 1) + fx * texture_(x0 + 1, y0 + 1));
  }

  /// The instrument along the unit world ray o + t r: hit distance t, grey v, coverage c in (0, 1].
  static bool shade(const SimInstrument& ins, const Vec3<double>& o, const Vec3<double>& r, double f,
                    double& t, double& v, double& c) noexcept {
    const Vec3<double>& d = ins.direction;
    const Vec3<double> w0 = o - ins.insertion;
    const double b = r.dot(d), dd = r.dot(w0), e = d.dot(w0);
    const double den = 1.0 - b * b;
    if (!(den > 1e-12)) return false;
    t = (b * e - dd) / den;
    const double s = (e - b * dd) / den;
    if (!(t > 1e-3)) return false;
    const Vec3<double> gap = (o + t * r) - (ins.insertion + s * d);
    const double dist = gap.norm();
    const double px = t / f;  // metres per pixel at that distance
    c = std::clamp((ins.radius_m - dist) / px + 0.5, 0.0, 1.0);
    if (s < 0.0) return false;
    c *= std::clamp((ins.depth_m - s) / px + 0.5, 0.0, 1.0);
    if (!(c > 0.0)) return false;
    const Vec3<double> side = d.cross(r);
    const double u = std::clamp(gap.dot(side) / (side.norm() * ins.radius_m + 1e-12), -1.0, 1.0);
    const double lambert = std::sqrt(std::max(0.0, 1.0 - u * u));
    const double shaft_end = ins.depth_m - ins.tip_length_m;
    const double in_tip = std::clamp((s - shaft_end) / px + 0.5, 0.0, 1.0);
    const double du = (u - ins.stripe_offset) / 0.12;
    const double shaft = ins.shaft_grey * (0.35 + 0.65 * lambert) + ins.specular * std::exp(-0.5 * du * du);
    const double tip = ins.tip_grey * (0.5 + 0.5 * lambert);
    v = (1.0 - in_tip) * shaft + in_tip * tip;
    return true;
  }

  Image<float> texture_;
  double mpt_{1e-4};
  Pose3d T_tissue_world_{Pose3d::Identity()};
};

/// The scene rendering 8-bit frames.
using InstrumentScene = BasicInstrumentScene<std::uint8_t>;

/// A smooth procedural tissue texture (sum of random Gaussian blobs and fine grain), 0-255.
template <class T = float>
[[nodiscard]] Image<T> procedural_tissue(int width, int height, Rng& rng) {
  Image<T> img(width, height, T(0));
  std::vector<Vec4<double>> blobs(60);
  for (auto& b : blobs)
    b = Vec4<double>(rng.uniform(0, width), rng.uniform(0, height), rng.uniform(8, 60), rng.uniform(-60, 60));
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      double v = 120.0;
      for (const auto& b : blobs) {
        const double d2 = ((x - b(0)) * (x - b(0)) + (y - b(1)) * (y - b(1))) / (b(2) * b(2));
        if (d2 < 9.0) v += b(3) * std::exp(-0.5 * d2);
      }
      img(x, y) = static_cast<T>(std::clamp(v + 6.0 * rng.normal(), 0.0, 255.0));
    }
  return img;
}

/// The laparoscope on the simulated holder (hw::ProgressiveCamera, mono): each grab() renders the
/// scene from T_world_base * model.T_base_cam(q) with q the holder's joints, stamped by the clock.
/// The image is allocated at construction; grab() allocates nothing.
template <PixelType Pixel = std::uint8_t>
class BasicHolderCamera {
 public:
  using pixel_type = Pixel;

  BasicHolderCamera(const BasicInstrumentScene<Pixel>& scene, const EndoscopeHolder& holder,
                    const control::HolderModel& model, const Pose3d& T_world_base,
                    const PinholeCamera<double>& camera, const SimClock* clock, std::uint64_t seed = 1)
      : scene_(&scene),
        holder_(&holder),
        model_(model),
        T_world_base_(T_world_base),
        camera_(camera),
        clock_(clock),
        rng_(seed),
        image_(camera.width(), camera.height()) {}

  Result<hw::Frame<Pixel>> grab() noexcept {
    if (fault_) return fail(Errc::kDeviceError, "HolderCamera: device fault");
    camera_.set_pose(pose());
    if (auto s = scene_->render(camera_, image_.view(), rng_); !s) return s.error();
    hw::Frame<Pixel> f;
    f.image = image_.cview();
    f.timestamp_s = clock_ != nullptr ? clock_->now() : 0.04 * static_cast<double>(sequence_);
    f.sequence = sequence_++;
    return f;
  }
  [[nodiscard]] const hw::Intrinsics<double>& intrinsics() const noexcept { return camera_.intrinsics(); }
  /// The camera pose the holder's joints give now.
  [[nodiscard]] Pose3d pose() const noexcept {
    return T_world_base_ * model_.T_base_cam(holder_->state().position);
  }
  /// The camera as last rendered (pose included), for ground truth.
  [[nodiscard]] PinholeCamera<double> camera_now() const {
    PinholeCamera<double> c = camera_;
    c.set_pose(pose());
    return c;
  }
  void set_fault(bool f) noexcept { fault_ = f; }

 private:
  const BasicInstrumentScene<Pixel>* scene_;
  const EndoscopeHolder* holder_;
  control::HolderModel model_;
  Pose3d T_world_base_;
  PinholeCamera<double> camera_;
  const SimClock* clock_;
  Rng rng_;
  Image<Pixel> image_;
  std::uint64_t sequence_{0};
  bool fault_{false};
};

/// The holder's camera with 8-bit frames (what the holder loop takes).
using HolderCamera = BasicHolderCamera<std::uint8_t>;

static_assert(hw::ProgressiveCamera<HolderCamera>);

}  // namespace trocar::sim

// The depth at the gaze from a rectified pair: on tilted planes textured with photographs (exact
// geometry, 1 grey level of noise) the depth is within a few sigma of the truth; on the Middlebury
// motorcycle pair (real images, ground-truth disparities) the accepted matches are as accurate
// as OpenCV's StereoSGBM at the same pixels; bad input gives its error; no allocation.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <trocar/core/image.hpp>
#include <trocar/core/random.hpp>
#include <trocar/gaze/gaze_stereo.hpp>
#include <vector>
#if defined(TROCAR_TEST_HAVE_ZLIB)
#include <zlib.h>
#endif

#include "alloc_counter.hpp"

namespace {

using namespace trocar;
using gaze::GazeStereoConfig;
using gaze::RectifiedStereo;

std::string data_dir() {
  const char* env = std::getenv("TROCAR_PHOTO_DIR");
  return env != nullptr ? std::string(env) : std::string("/usr/lib/python3/dist-packages/skimage/data");
}

/// A photograph as float grey levels, or a smoothed random texture when the photographs are absent.
cv::Mat texture(const std::string& name, std::uint64_t seed) {
  cv::Mat m = cv::imread(data_dir() + "/" + name, cv::IMREAD_GRAYSCALE);
  cv::Mat f;
  if (m.empty()) {
    Rng rng(seed);
    f.create(512, 512, CV_32F);
    for (int y = 0; y < f.rows; ++y)
      for (int x = 0; x < f.cols; ++x) f.at<float>(y, x) = static_cast<float>(128 + 60 * rng.normal());
    cv::GaussianBlur(f, f, cv::Size(0, 0), 1.5);
  } else {
    m.convertTo(f, CV_32F);
  }
  return f;
}

/// Reflect a coordinate into [0, n - 1) (the texture tiles by mirroring, without seams).
double reflect(double x, int n) {
  const double p = 2.0 * (n - 1.001);
  x = std::fmod(std::abs(x), p);
  return x > 0.5 * p ? p - x : x;
}

float bilinear(const cv::Mat& t, double x, double y) {
  x = reflect(x, t.cols);
  y = reflect(y, t.rows);
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const double ax = x - x0, ay = y - y0;
  return static_cast<float>((1 - ay) * ((1 - ax) * t.at<float>(y0, x0) + ax * t.at<float>(y0, x0 + 1)) +
                            ay * ((1 - ax) * t.at<float>(y0 + 1, x0) + ax * t.at<float>(y0 + 1, x0 + 1)));
}

/// A plane n . X = c (left camera frame) textured at `texels_per_m`, seen by a rectified pair.
struct PlaneScene {
  Vec3<double> n{0, 0, 1};
  double c{0.06};
  double texels_per_m{6000};
  Vec3<double> e1{1, 0, 0}, e2{0, 1, 0};

  /// Depth of the left pixel (u, v).
  double depth(const RectifiedStereo& cam, double u, double v) const {
    const Vec3<double> r((u - cam.cx) / cam.f, (v - cam.cy) / cam.f, 1.0);
    return c / n.dot(r);
  }
  /// Render one camera (offset along x by `bx`) with Gaussian noise sigma.
  Image<std::uint8_t> render(const cv::Mat& tex, const RectifiedStereo& cam, double bx, double sigma,
                             Rng& rng, int w, int h) const {
    Image<std::uint8_t> img(w, h);
    const Vec3<double> o(bx, 0, 0);
    for (int v = 0; v < h; ++v)
      for (int u = 0; u < w; ++u) {
        const Vec3<double> r((u - cam.cx) / cam.f, (v - cam.cy) / cam.f, 1.0);
        const double s = (c - n.dot(o)) / n.dot(r);
        const Vec3<double> X = o + s * r;
        const double g = bilinear(tex, tex.cols / 2.0 + X.dot(e1) * texels_per_m,
                                  tex.rows / 2.0 + X.dot(e2) * texels_per_m) +
                         sigma * rng.normal();
        img(u, v) = static_cast<std::uint8_t>(std::clamp(std::lround(g), 0L, 255L));
      }
    return img;
  }
};

TEST(GazeStereo, DepthOnTexturedPlanesIsWithinTheNoiseOfTheTruth) {
  const RectifiedStereo cam{800.0, 319.5, 239.5, 0.005, 0.0};
  const char* names[] = {"brick.png",     "gravel.png", "grass.png",
                         "astronaut.png", "coffee.png", "chelsea.png"};
  Rng rng(42);
  int accepted = 0, trials = 0, within = 0;
  std::vector<double> err_px;
  // All twelve under the sanitizers too: the acceptance and coverage rates are statistics over them.
  const int scenes = 12;
  for (int s = 0; s < scenes; ++s) {
    const cv::Mat tex = texture(names[s % 6], 100 + s);
    PlaneScene p;
    p.c = rng.uniform(0.04, 0.1);
    p.n = Vec3<double>(rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), 1.0).normalized();
    p.e1 = Vec3<double>(1, 0, 0).cross(p.n).cross(p.n).normalized() * -1.0;
    p.e2 = p.n.cross(p.e1);
    const int w = 640, h = 480;
    const Image<std::uint8_t> L = p.render(tex, cam, 0.0, 1.0, rng, w, h);
    const Image<std::uint8_t> R = p.render(tex, cam, cam.baseline, 1.0, rng, w, h);
    for (int k = 0; k < 20; ++k) {
      const Vec2<double> px(rng.uniform(150, 600), rng.uniform(40, 440));
      const double z = p.depth(cam, std::round(px.x()), std::round(px.y()));
      GazeStereoConfig cfg;
      const auto m = gaze::match_at_gaze<std::uint8_t>(L.cview(), R.cview(), px, cam, cfg);
      ++trials;
      if (!m) continue;
      ++accepted;
      // The disparity at the rounded pixel against the truth; a tilted plane makes the patch's
      // disparity vary across it, so the bound is the noise term plus that spread.
      const double d_true = cam.f * cam.baseline / z;
      err_px.push_back(std::abs(m->disparity - d_true));
      within += err_px.back() <= 3.0 * m->disparity_sigma + 0.1;  // noise, and 0.1 px of sub-pixel bias
      EXPECT_NEAR(m->p_camera.z(), cam.f * cam.baseline / m->disparity, 1e-12);
      EXPECT_NEAR(m->depth_per_pixel, z * z / (cam.f * cam.baseline), 1e-3 * z);
    }
  }
  EXPECT_GE(accepted, 0.7 * trials);  // photographs magnified 2-5 times have smooth, textureless parts
  EXPECT_GE(within, 0.9 * accepted);  // the rest: slants of up to 30 degrees bias square patches
  std::sort(err_px.begin(), err_px.end());
  ASSERT_FALSE(err_px.empty());
  const double median = err_px[err_px.size() / 2];
  std::printf(
      "planes: %d of %d accepted, median disparity error %.3f px, max %.3f px, %d within 3 sigma + 0.1 px\n",
      accepted, trials, median, err_px.back(), within);
  EXPECT_LT(median, 0.1);
}

#if defined(TROCAR_TEST_HAVE_ZLIB)
/// The ground-truth disparity of the motorcycle pair (a float32 .npy inside a deflated .npz).
cv::Mat load_motorcycle_disparity() {
  std::ifstream in(data_dir() + "/motorcycle_disp.npz", std::ios::binary);
  if (!in) return {};
  const std::string zip((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (zip.size() < 30 || std::memcmp(zip.data(), "PK\x03\x04", 4) != 0) return {};
  const auto u16 = [&](std::size_t o) {
    return static_cast<unsigned>(static_cast<unsigned char>(zip[o])) |
           static_cast<unsigned>(static_cast<unsigned char>(zip[o + 1])) << 8;
  };
  const std::size_t data = 30 + u16(26) + u16(28);
  std::string npy(500 * 741 * 4 + 256, '\0');
  z_stream zs{};
  if (inflateInit2(&zs, -15) != Z_OK) return {};
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(zip.data() + data));
  zs.avail_in = static_cast<uInt>(zip.size() - data);
  zs.next_out = reinterpret_cast<Bytef*>(npy.data());
  zs.avail_out = static_cast<uInt>(npy.size());
  const int rc = inflate(&zs, Z_FINISH);
  const std::size_t out = zs.total_out;
  inflateEnd(&zs);
  if (rc != Z_STREAM_END || npy.compare(0, 6, "\x93NUMPY") != 0) return {};
  const std::size_t header =
      10 + (static_cast<unsigned char>(npy[8]) | static_cast<unsigned char>(npy[9]) << 8);
  if (npy.find("(500, 741)") > header || out != header + 500 * 741 * 4) return {};
  cv::Mat d(500, 741, CV_32F);
  std::memcpy(d.data, npy.data() + header, 500 * 741 * 4);
  return d;
}

TEST(GazeStereo, OnTheMiddleburyMotorcycleAsAccurateAsOpenCVSGBM) {
  const cv::Mat L = cv::imread(data_dir() + "/motorcycle_left.png", cv::IMREAD_GRAYSCALE);
  const cv::Mat R = cv::imread(data_dir() + "/motorcycle_right.png", cv::IMREAD_GRAYSCALE);
  const cv::Mat gt = load_motorcycle_disparity();
  if (L.empty() || R.empty() || gt.empty()) GTEST_SKIP() << "motorcycle pair not found (python3-skimage)";
  // OpenCV's semi-global matcher over the whole pair: the well-kept reference.
  auto sgbm = cv::StereoSGBM::create(0, 128, 5, 8 * 25, 32 * 25, 1, 0, 10, 100, 2, cv::StereoSGBM::MODE_SGBM);
  cv::Mat d16;
  sgbm->compute(L, R, d16);
  const ImageView<const std::uint8_t> lv(L.ptr<std::uint8_t>(), L.cols, L.rows,
                                         static_cast<std::ptrdiff_t>(L.step));
  const ImageView<const std::uint8_t> rv(R.ptr<std::uint8_t>(), R.cols, R.rows,
                                         static_cast<std::ptrdiff_t>(R.step));
  const RectifiedStereo cam{994.978, 311.193, 254.877, 0.193001, 31.086};
  Rng rng(7);
  int tried = 0, ours_ok = 0, cv_ok = 0, ours_bad = 0, cv_bad = 0;
  std::vector<double> ours_err, cv_err;
  while (tried < 600) {
    const int u = static_cast<int>(rng.uniform(140, 730)), v = static_cast<int>(rng.uniform(10, 490));
    const float g = gt.at<float>(v, u);
    if (!std::isfinite(g)) continue;
    ++tried;
    const auto m = gaze::match_at_gaze<std::uint8_t>(lv, rv, Vec2<double>(u, v), cam);
    const short s = d16.at<short>(v, u);
    if (m) {
      ++ours_ok;
      ours_err.push_back(std::abs(m->disparity - g));
      ours_bad += ours_err.back() > 1.0;
    }
    if (s >= 0) {
      ++cv_ok;
      cv_err.push_back(std::abs(s / 16.0 - g));
      cv_bad += cv_err.back() > 1.0;
    }
  }
  ASSERT_FALSE(ours_err.empty());
  ASSERT_FALSE(cv_err.empty());
  std::sort(ours_err.begin(), ours_err.end());
  std::sort(cv_err.begin(), cv_err.end());
  const double ours_bad_rate = static_cast<double>(ours_bad) / ours_ok,
               cv_bad_rate = static_cast<double>(cv_bad) / cv_ok;
  std::printf(
      "motorcycle: ours %d of %d accepted, median error %.3f px, bad-1 %.3f; SGBM %d valid, median %.3f px, "
      "bad-1 %.3f\n",
      ours_ok, tried, ours_err[ours_err.size() / 2], ours_bad_rate, cv_ok, cv_err[cv_err.size() / 2],
      cv_bad_rate);
  EXPECT_LE(ours_bad_rate, cv_bad_rate + 0.02);  // as reliable as SGBM on the pixels each accepts
  EXPECT_LE(ours_err[ours_err.size() / 2], cv_err[cv_err.size() / 2] + 0.05);
  EXPECT_GE(ours_ok, tried / 3);  // it accepts a useful share of the pixels
}
#endif

TEST(GazeStereo, BadInputGivesItsErrorAndAMatchAllocatesNothing) {
  const RectifiedStereo cam;
  Rng rng(3);
  Image<std::uint8_t> a(64, 48), b(64, 48), flat(64, 48, 100), other(32, 48);
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 64; ++x) a(x, y) = static_cast<std::uint8_t>(rng.below(256));
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 64; ++x) b(x, y) = a(std::min(63, x + 10), y);  // disparity 10
  GazeStereoConfig cfg;
  cfg.max_disparity = 20;
  const Vec2<double> px(40, 24);
  auto m = gaze::match_at_gaze<std::uint8_t>(a.cview(), b.cview(), px, cam, cfg);
  ASSERT_TRUE(m) << m.error().message;
  EXPECT_NEAR(m->disparity, 10.0, 0.05);
  EXPECT_GT(m->zncc, 0.99);
  EXPECT_EQ(
      gaze::match_at_gaze<std::uint8_t>(ImageView<const std::uint8_t>(), b.cview(), px, cam, cfg).code(),
      Errc::kEmptyInput);
  EXPECT_EQ(gaze::match_at_gaze<std::uint8_t>(a.cview(), other.cview(), px, cam, cfg).code(),
            Errc::kInvalidArgument);
  EXPECT_EQ(
      gaze::match_at_gaze<std::uint8_t>(a.cview(), b.cview(), Vec2<double>(std::nan(""), 3), cam, cfg).code(),
      Errc::kNotFinite);
  EXPECT_EQ(gaze::match_at_gaze<std::uint8_t>(a.cview(), b.cview(), Vec2<double>(2, 24), cam, cfg).code(),
            Errc::kOutOfRange);
  EXPECT_EQ(gaze::match_at_gaze<std::uint8_t>(a.cview(), b.cview(), Vec2<double>(70, 24), cam, cfg).code(),
            Errc::kOutOfRange);
  EXPECT_EQ(gaze::match_at_gaze<std::uint8_t>(flat.cview(), flat.cview(), px, cam, cfg).code(),
            Errc::kDegenerate);
  GazeStereoConfig bad = cfg;
  bad.max_disparity = bad.min_disparity;
  EXPECT_EQ(gaze::match_at_gaze<std::uint8_t>(a.cview(), b.cview(), px, cam, bad).code(),
            Errc::kInvalidArgument);
  RectifiedStereo bad_cam = cam;
  bad_cam.baseline = 0;
  EXPECT_EQ(gaze::match_at_gaze<std::uint8_t>(a.cview(), b.cview(), px, bad_cam, cfg).code(),
            Errc::kInvalidArgument);
  // A periodic texture has no unique peak.
  Image<std::uint8_t> stripes(64, 48), stripes_r(64, 48);
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 64; ++x) {
      stripes(x, y) = static_cast<std::uint8_t>(128 + 100 * std::sin(x * 2 * 3.141592653589793 / 4.0));
      stripes_r(x, y) = stripes(x, y);
    }
  EXPECT_EQ(gaze::match_at_gaze<std::uint8_t>(stripes.cview(), stripes_r.cview(), px, cam, cfg).code(),
            Errc::kDegenerate);
  test::AllocationCounter counter;
  for (int k = 0; k < 20; ++k) (void)gaze::match_at_gaze<std::uint8_t>(a.cview(), b.cview(), px, cam, cfg);
  EXPECT_EQ(counter.count(), 0u);
}

}  // namespace

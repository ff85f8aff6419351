// Quick start: trocar's core in a few lines. Builds an interlaced frame in which a marker is lit
// only in the even field, splits it into its two fields without copying, and plots the row
// profile of each; also plots the SO(3) exp/log round-trip error across rotation angles.
// Writes quickstart_fields.png, quickstart_lie.png and quickstart.txt.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <trocar/opencv/plot.hpp>
#include <trocar/trocar.hpp>

int main() {
  using namespace trocar;
  constexpr int kW = 64, kH = 48;
  Image<std::uint8_t> frame(kW, kH, 60);
  // A blinking marker: bright on even rows only, around (32, 24).
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      const double r2 = (x - 32.0) * (x - 32.0) + (y - 24.0) * (y - 24.0);
      if (field_of_row(y) == Field::Even)
        frame(x, y) = static_cast<std::uint8_t>(60 + 180 * std::exp(-r2 / 40.0));
    }
  const auto even = frame.cview().field(Field::Even);
  const auto odd = frame.cview().field(Field::Odd);
  std::vector<double> rows, even_profile, odd_profile;
  for (int k = 0; k < even.height(); ++k) {
    rows.push_back(2.0 * k);
    even_profile.push_back(even(32, k));
    odd_profile.push_back(k < odd.height() ? odd(32, k) : std::nan(""));
  }
  plot::Figure fields;
  fields.title("Column 32 of an interlaced frame, per field")
      .xlabel("frame row")
      .ylabel("grey level")
      .line_markers(rows, even_profile, "even field (marker lit)")
      .line_markers(rows, odd_profile, "odd field (marker off)");
  const bool ok1 = static_cast<bool>(fields.save("quickstart_fields.png"));

  std::vector<double> angles, errors;
  double worst = 0.0;
  for (int i = 0; i <= 314; ++i) {
    const double a = 0.01 * i;
    const Vec3<double> w = Vec3<double>(1.0, 2.0, -0.5).normalized() * a;
    const double e = (so3::log<double>(so3::exp<double>(w)) - w).norm();
    worst = std::max(worst, e);
    angles.push_back(a);
    errors.push_back(std::log10(std::max(e, 1e-18)));
  }
  plot::Figure lie;
  lie.title("SO(3) log(exp(w)) round trip").xlabel("rotation angle (rad)").ylabel("log10 error (rad)");
  lie.scatter(angles, errors, "double");
  const bool ok2 = static_cast<bool>(lie.save("quickstart_lie.png"));

  std::ofstream txt("quickstart.txt");
  txt << "even field rows: " << even.height() << ", odd field rows: " << odd.height() << "\n"
      << "peak at (32, 24): even " << int(frame(32, 24)) << ", odd neighbour " << int(frame(32, 25)) << "\n"
      << "worst SO(3) round-trip error over [0, pi]: " << worst << " rad\n";
  std::printf(
      "quickstart: fields %dx%d and %dx%d, worst exp/log error %.2e rad; wrote %s\n", even.width(),
      even.height(), odd.width(), odd.height(), worst,
      ok1 && ok2 ? "quickstart_fields.png, quickstart_lie.png, quickstart.txt" : "(PNG write FAILED)");
  return ok1 && ok2 ? 0 : 1;
}

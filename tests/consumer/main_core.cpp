// Uses trocar's core through an installed package.
#include <cstdio>
#include <trocar/trocar.hpp>

int main() {
  const trocar::Vec3<double> w(0.1, -0.2, 0.3);
  const trocar::Vec3<double> back = trocar::so3::log<double>(trocar::so3::exp<double>(w));
  unsigned char pixels[4 * 6] = {};
  const trocar::ImageView<unsigned char> view(pixels, 4, 6);
  const auto odd = view.field(trocar::Field::Odd);
  const bool good = (back - w).norm() < 1e-12 && odd.height() == 3;
  std::printf("trocar consumer (core): %s\n", good ? "ok" : "FAILED");
  return good ? 0 : 1;
}

// C++17 translation unit around vpHandEyeCalibration::calibrate (see visp_ref.hpp).
#include "visp_ref.hpp"

#include <fcntl.h>
#include <unistd.h>
#include <visp3/core/vpHomogeneousMatrix.h>
#include <visp3/vision/vpHandEyeCalibration.h>

#include <cstdio>
#include <iostream>
#include <vector>

namespace trocar::bench {

namespace {
vpHomogeneousMatrix from_raw(const double* m) {
  vpHomogeneousMatrix M;
  for (unsigned r = 0; r < 4; ++r)
    for (unsigned c = 0; c < 4; ++c) M[r][c] = m[4 * r + c];
  return M;
}
}  // namespace

bool visp_hand_eye_raw(const double* rMe, const double* cMo, std::size_t n, double* eMc) {
  std::vector<vpHomogeneousMatrix> c_M_o, r_M_e;
  for (std::size_t i = 0; i < n; ++i) {
    r_M_e.push_back(from_raw(rMe + 16 * i));
    c_M_o.push_back(from_raw(cMo + 16 * i));
  }
  vpHomogeneousMatrix X;
  // ViSP 3.5 prints every station's residual to std::cout: silence stdout around the call.
  std::cout.flush();
  std::fflush(stdout);
  const int saved = dup(1);
  const int null = open("/dev/null", O_WRONLY);
  if (null >= 0) dup2(null, 1);
  const int rc = vpHandEyeCalibration::calibrate(c_M_o, r_M_e, X);
  std::cout.flush();
  std::fflush(stdout);
  if (saved >= 0) {
    dup2(saved, 1);
    close(saved);
  }
  if (null >= 0) close(null);
  if (rc != 0) return false;
  for (unsigned r = 0; r < 4; ++r)
    for (unsigned c = 0; c < 4; ++c) eMc[4 * r + c] = X[r][c];
  return true;
}

}  // namespace trocar::bench

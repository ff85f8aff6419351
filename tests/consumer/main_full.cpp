// Uses trocar with both optional components through an installed package.
#include <ceres/ceres.h>

#include <cstdio>
#include <trocar/opencv/plot.hpp>
#include <trocar/trocar.hpp>

int main() {
  trocar::plot::Figure fig(200, 150);
  fig.line({0.0, 1.0, 2.0}, {0.0, 1.0, 4.0}, "y");
  const cv::Mat img = fig.render();
  ceres::Problem problem;  // Ceres is linked and usable
  const bool good = img.cols == 200 && img.rows == 150 && problem.NumParameterBlocks() == 0;
  std::printf("trocar consumer (opencv + ceres): %s\n", good ? "ok" : "FAILED");
  return good ? 0 : 1;
}

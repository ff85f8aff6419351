// Umbrella header: every Eigen-only part of trocar. OpenCV adapters (trocar/opencv/, *_opencv.hpp)
// and Ceres refinements (*_ceres.hpp) are included separately, with their CMake components.
#pragma once

#include "trocar/core/hw_types.hpp"
#include "trocar/core/image.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/ring_buffer.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/concepts.hpp"

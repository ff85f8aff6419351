// Umbrella header: every Eigen-only part of trocar. OpenCV adapters (trocar/opencv/, *_opencv.hpp)
// and Ceres refinements (*_ceres.hpp) are included separately, with their CMake components.
#pragma once

#include "trocar/core/hw_types.hpp"
#include "trocar/core/image.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/ring_buffer.hpp"
#include "trocar/core/types.hpp"
#include "trocar/control/interaction.hpp"
#include "trocar/geometry/cross_ratio.hpp"
#include "trocar/geometry/line.hpp"
#include "trocar/hw/concepts.hpp"
#include "trocar/sim/camera.hpp"
#include "trocar/sim/devices.hpp"
#include "trocar/sim/endoscope.hpp"
#include "trocar/sim/eye_tracker.hpp"
#include "trocar/sim/mirror.hpp"
#include "trocar/sim/organ.hpp"
#include "trocar/sim/random.hpp"
#include "trocar/sim/rcm_robot.hpp"

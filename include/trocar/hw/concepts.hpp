// The hardware contract: C++20 concepts that a user's device drivers implement so that trocar's
// control loops can drive them (facade over hw/clock, camera, robot, light and tracker headers;
// no paper equation). Data types are in trocar/hw/types.hpp; units are SI (s, m, rad).
#pragma once

#include "trocar/hw/camera.hpp"
#include "trocar/hw/clock.hpp"
#include "trocar/hw/light.hpp"
#include "trocar/hw/robot.hpp"
#include "trocar/hw/tracker.hpp"
#include "trocar/hw/types.hpp"

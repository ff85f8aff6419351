// The blinking-marker filter of Krupa 2003 §III (Fig. 3), whole: its definition (blink_taps.hpp),
// the thresholded scan and screening (blink_scan.hpp) and the response's noise estimate
// (noise_estimate.hpp). Include the part you need, or this header for all of them.
#pragma once

#include "trocar/vision/blink_scan.hpp"
#include "trocar/vision/blink_taps.hpp"
#include "trocar/vision/noise_estimate.hpp"

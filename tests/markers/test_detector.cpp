#include <gtest/gtest.h>
#include "trocar/vision/marker_detector.hpp"

#!/usr/bin/env bash
# The flagship demo: installs what is missing, builds the examples and runs the demo, which writes
# its figures and a text summary into build/demo/.
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
cd "$ROOT"
ensure_packages
# The closed loop of Krupa 2003 §V (recovery of a hidden instrument and 3-D positioning, Fig. 15-16,
# Table I), its stability map (Fig. 12), marker detection on a simulated interlaced frame and the
# cross-ratio depth sensitivity study (Fig. 8).
DEMOS=(instrument_recovery stability_map marker_detection depth_sensitivity laser_calibration)
build_preset release "${DEMOS[@]}"
mkdir -p build/demo
cd build/demo
for demo in "${DEMOS[@]}"; do
  "$ROOT/build/release/examples/$demo/$demo"
done
echo "trocar: demo output in $ROOT/build/demo"

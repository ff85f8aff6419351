#!/usr/bin/env bash
# The flagship demo: installs what is missing, builds the examples and runs the demo, which writes
# its figures and a text summary into build/demo/.
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
cd "$ROOT"
ensure_packages
# Until the closed-loop demo exists: marker detection on a simulated interlaced frame, then the
# cross-ratio depth sensitivity study (Krupa et al. Fig. 8).
DEMOS=(marker_detection depth_sensitivity)
build_preset release "${DEMOS[@]}"
mkdir -p build/demo
cd build/demo
for demo in "${DEMOS[@]}"; do
  "$ROOT/build/release/examples/$demo/$demo"
done
echo "trocar: demo output in $ROOT/build/demo"

#!/usr/bin/env bash
# The flagship demo: installs what is missing, builds the examples and runs the demo, which writes
# its figures and a text summary into build/demo/.
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
cd "$ROOT"
ensure_packages
DEMO=depth_sensitivity
build_preset release "$DEMO"
mkdir -p build/demo
cd build/demo
"$ROOT/build/release/examples/$DEMO/$DEMO"
echo "trocar: demo output in $ROOT/build/demo"

#!/usr/bin/env bash
# The whole test suite from nothing: installs what is missing, builds the release and the
# sanitizer (ASan + UBSan) configurations and runs every test in both.
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
cd "$ROOT"
ensure_packages
start=$(date +%s)
build_preset release
ctest --preset release -j "$JOBS"
build_preset asan
ctest --preset asan -j "$JOBS"
echo "trocar: all tests passed in $(( $(date +%s) - start )) s"

#!/usr/bin/env bash
# The whole test suite from nothing: installs what is missing, builds the release and the
# sanitizer (ASan + UBSan) configurations and runs every test in both. Ends with the wall time
# of each phase.
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
cd "$ROOT"
PHASES=()
# phase <name> <command>...: run it and remember its wall time.
phase() {
  local name="$1" t0
  shift
  t0=$(date +%s)
  "$@"
  PHASES+=("$name $(($(date +%s) - t0))")
}
start=$(date +%s)
phase packages ensure_packages
phase release_configure configure_preset release
phase release_build build_preset release
phase release_test ctest --preset release -j "$JOBS"
phase asan_configure configure_preset asan
phase asan_build build_preset asan
phase asan_test ctest --preset asan -j "$JOBS"
echo "trocar: phase times (wall seconds, $JOBS jobs):"
for p in "${PHASES[@]}"; do printf '  %-18s %5s\n' ${p}; done
echo "trocar: all tests passed in $(($(date +%s) - start)) s"

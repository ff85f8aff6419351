#!/usr/bin/env bash
# The whole test suite from nothing: installs what is missing, builds the release and the
# sanitizer (ASan + UBSan) configurations and runs every test in both. Ends with the wall time
# and CPU time of each phase (CPU seconds: user + system of every process the phase ran, which,
# unlike wall seconds, do not depend on what else the machine is running).
# TROCAR_CPU_LOG=<file> also logs the CPU seconds of every compile and link (scripts/cpucc.sh);
# scripts/cpu_table.sh <file> sums them per target.
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
cd "$ROOT"
PHASES=()
TIMES_FILE="$(mktemp)"
trap 'rm -f "$TIMES_FILE"' EXIT
# cpu_seconds: user + system seconds of the finished children of this shell (bash's times). The
# builtin must run in this shell, not in a $(...) subshell, whose own children are none.
cpu_seconds() {
  times >"$TIMES_FILE"
  CPU_S=$(awk 'NR == 2 { s = 0; for (i = 1; i <= 2; i++) { split($i, a, "m"); s += a[1] * 60 + a[2] }
                         printf "%.0f", s }' "$TIMES_FILE")
}
# phase <name> <command>...: run it and remember its wall and CPU time.
phase() {
  local name="$1" t0 c0
  shift
  t0=$(date +%s)
  cpu_seconds
  c0=$CPU_S
  "$@"
  cpu_seconds
  PHASES+=("$name $(($(date +%s) - t0)) $((CPU_S - c0))")
}
start=$(date +%s)
phase packages ensure_packages
phase release_configure configure_preset release
phase release_build build_preset release
phase release_test ctest --preset release -j "$JOBS"
phase asan_configure configure_preset asan
phase asan_build build_preset asan
phase asan_test ctest --preset asan -j "$JOBS"
echo "trocar: phase times ($JOBS jobs; load average at the end: $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null)):"
printf '  %-18s %6s %6s\n' phase wall_s cpu_s
for p in "${PHASES[@]}"; do printf '  %-18s %6s %6s\n' ${p}; done
echo "trocar: all tests passed in $(($(date +%s) - start)) s"

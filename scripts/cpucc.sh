#!/usr/bin/env bash
# Compiler and linker launcher that logs the CPU seconds (user + system) of each command:
#   cmake ... -DCMAKE_CXX_COMPILER_LAUNCHER=$PWD/scripts/cpucc.sh \
#             -DCMAKE_CXX_LINKER_LAUNCHER=$PWD/scripts/cpucc.sh
#   scripts/cpucc.sh [--log <file>] <command>...
# Appends "<cpu s> <wall s> <output>" to <file> (default $CPUCC_LOG, else /tmp/cpucc.log), where
# <output> is the argument of -o. CPU seconds hardly depend on what else the machine runs; wall
# seconds do. The header check uses it to record each public header's compile cost.
log="${CPUCC_LOG:-/tmp/cpucc.log}"
if [ "${1:-}" = "--log" ]; then
  log="$2"
  shift 2
fi
out=""
prev=""
for a in "$@"; do
  [ "$prev" = "-o" ] && out="$a"
  prev="$a"
done
TIMEFORMAT='%U %S %R'
exec 3>&1 4>&2
t=$({ time "$@" 1>&3 2>&4; } 2>&1)
rc=$?
# A failed command still prints its time line last.
read -r u s e <<<"$(printf '%s\n' "$t" | tail -n 1)"
awk -v u="$u" -v s="$s" -v e="$e" -v o="$out" 'BEGIN { printf "%.2f %.2f %s\n", u + s, e, o }' >>"$log"
exit $rc

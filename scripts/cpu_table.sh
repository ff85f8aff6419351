#!/usr/bin/env bash
# Sums a scripts/cpucc.sh log per target: CPU seconds of its compiles, of its link, and the
# number of translation units, largest first.
#   scripts/cpu_table.sh <log>...
# A compile's output is <dir>/CMakeFiles/<target>.dir/<source>.o; a link's is the executable.
set -euo pipefail
if [ $# -eq 0 ]; then
  echo "usage: scripts/cpu_table.sh <cpucc log>..." >&2
  exit 2
fi
cat "$@" | awk '
  {
    out = $3
    if (match(out, /CMakeFiles\/[^\/]+\.dir\//)) {
      t = substr(out, RSTART + 11, RLENGTH - 16)
      if (out ~ /\.gch$/ || out ~ /\.hxx\.gch$/) { pch[t] += $1 } else { cc[t] += $1; n[t]++ }
    } else {
      k = split(out, p, "/"); t = p[k]; ld[t] += $1
    }
    seen[t] = 1
  }
  END {
    for (t in seen) {
      tot = cc[t] + ld[t] + pch[t]
      printf "%9.1f %9.1f %7.1f %4d  %s\n", tot, cc[t] + pch[t], ld[t], n[t], t
      all += tot; allcc += cc[t] + pch[t]; allld += ld[t]; alln += n[t]
    }
    printf "%9.1f %9.1f %7.1f %4d  %s\n", all, allcc, allld, alln, "(all)"
  }' | sort -rn | awk 'BEGIN { printf "%9s %9s %7s %4s  %s\n", "cpu_s", "compile", "link", "tus", "target" } { print }'

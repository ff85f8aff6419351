#!/usr/bin/env bash
# Compile cost of each public header: a translation unit that includes only that header, compiled
# at -O2, timed in CPU seconds (user + system of the compiler, not wall time: the build machine is
# shared). Prints one "seconds header" line per header, slowest first. No assertion: it measures.
#
# usage: scripts/header_times.sh [--cxx <compiler>] [--flags "<flags>"] [-I<dir>]... [<header>...]
#        scripts/header_times.sh --from-log <build>/header_check/cpu_seconds.log
# --from-log prints what the header check (cmake/HeaderCheck.cmake) measured while it compiled
# each header alone at -O2 with the warning flags, through scripts/cpucc.sh: the same translation
# units, so the build does not compile them twice. Without a log (or with an empty one), the
# script compiles each header itself.
# With no header named, every header under include/trocar except those of the OpenCV and Ceres
# components (trocar/opencv/, *_opencv.hpp, *_ceres.hpp) unless their include dirs are given with
# --opencv / --ceres.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CXX="${CXX:-c++}"
FLAGS="-std=c++20 -O2"
INCLUDES=(-I"$ROOT/include")
USER_INCLUDES=0
WITH_OPENCV=0
WITH_CERES=0
HEADERS=()
FROM_LOG=""
while [ $# -gt 0 ]; do
  case "$1" in
    --from-log) FROM_LOG="$2"; shift 2 ;;
    --cxx) CXX="$2"; shift 2 ;;
    --flags) FLAGS="$2"; shift 2 ;;
    --opencv) WITH_OPENCV=1; shift ;;
    --ceres) WITH_CERES=1; shift ;;
    -I*) INCLUDES+=("$1"); USER_INCLUDES=1; shift ;;
    *) HEADERS+=("$1"); shift ;;
  esac
done
if [ -n "$FROM_LOG" ] && [ -s "$FROM_LOG" ]; then
  # Lines are "<cpu s> <wall s> <object>", object .../header_check/trocar__core__lie.cpp.o; the
  # last line of an object wins (a rebuild appends), headers no longer present are left out.
  echo "CPU seconds (user + sys) per header alone, as compiled by the header check (-O2):"
  awk '{ n = split($3, p, "/"); o = p[n]; sub(/\.cpp\.o$/, ".hpp", o); gsub(/__/, "/", o); t[o] = $1 }
       END { for (h in t) printf "%6.2f %s\n", t[h], h }' "$FROM_LOG" |
    while read -r sec h; do
      if [ -f "$ROOT/include/$h" ]; then printf '%6.2f %s\n' "$sec" "$h"; fi
    done | sort -rn |
    awk '{ t += $1; print } END { printf "%6.2f total over %d headers\n", t, NR }'
  exit 0
fi
if [ "$USER_INCLUDES" = 0 ]; then
  for d in /usr/include/eigen3 /usr/include/opencv4; do [ -d "$d" ] && INCLUDES+=(-I"$d"); done
fi
if [ ${#HEADERS[@]} -eq 0 ]; then
  while IFS= read -r h; do
    case "$h" in
      trocar/opencv/* | *_opencv.hpp) [ "$WITH_OPENCV" = 1 ] || continue ;;
      *_ceres.hpp) [ "$WITH_CERES" = 1 ] || continue ;;
    esac
    HEADERS+=("$h")
  done < <(cd "$ROOT/include" && find trocar -name '*.hpp' | LC_ALL=C sort)
fi

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
results="$work/results"
: >"$results"
TIMEFORMAT='%U %S'
read -r -a flags <<<"$FLAGS"
for h in "${HEADERS[@]}"; do
  printf '#include <%s>\n' "$h" >"$work/tu.cpp"
  if ! t=$({ time "$CXX" "${flags[@]}" "${INCLUDES[@]}" -c "$work/tu.cpp" -o "$work/tu.o" 2>"$work/err"; } 2>&1); then
    echo "header_times: $h does not compile alone:" >&2
    cat "$work/err" >&2
    exit 1
  fi
  read -r user sys <<<"$t"
  awk -v u="$user" -v s="$sys" -v h="$h" 'BEGIN { printf "%6.2f %s\n", u + s, h }' >>"$results"
done
echo "CPU seconds (user + sys) per header alone, $CXX $FLAGS:"
sort -rn "$results"
awk '{ t += $1 } END { printf "%6.2f total over %d headers\n", t, NR }' "$results"

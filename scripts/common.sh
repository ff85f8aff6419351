# Shared by demo.sh and test.sh: install what is missing, then configure and build a preset.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
JOBS="${TROCAR_JOBS:-$(nproc 2>/dev/null || echo 2)}"

# Debian/Ubuntu packages trocar needs to build its tests, examples and benchmarks.
PACKAGES=(cmake g++ make libeigen3-dev libopencv-dev libceres-dev libgtest-dev libgmock-dev
          libbenchmark-dev doxygen python3-skimage)

ensure_packages() {
  local missing=()
  if command -v dpkg-query >/dev/null 2>&1; then
    for p in "${PACKAGES[@]}"; do
      if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$p")
      fi
    done
  else
    echo "trocar: dpkg-query not found: this script installs packages on Debian or Ubuntu only." >&2
    echo "trocar: install by hand: ${PACKAGES[*]}" >&2
    return 0
  fi
  if [ ${#missing[@]} -eq 0 ]; then
    return 0
  fi
  echo "trocar: installing ${missing[*]}"
  local sudo=()
  if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
      sudo=(sudo)
    else
      echo "trocar: missing packages: ${missing[*]}" >&2
      echo "trocar: run as root (or with password-less sudo), or install them first:" >&2
      echo "  sudo apt-get install -y ${missing[*]}" >&2
      exit 1
    fi
  fi
  export DEBIAN_FRONTEND=noninteractive
  "${sudo[@]}" apt-get update -qq || { echo "trocar: apt-get update failed" >&2; exit 1; }
  "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" ||
    { echo "trocar: apt-get install failed for: ${missing[*]}" >&2; exit 1; }
}

# configure_preset <preset> [cmake arguments...]
# With TROCAR_CPU_LOG=<file>, every compile and link goes through scripts/cpucc.sh, which appends
# its CPU seconds to <file> (scripts/cpu_table.sh sums them per target).
configure_preset() {
  local preset="$1"
  shift
  local launcher=()
  if [ -n "${TROCAR_CPU_LOG:-}" ]; then
    export CPUCC_LOG="$TROCAR_CPU_LOG"
    launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER="$ROOT/scripts/cpucc.sh"
              -DCMAKE_CXX_LINKER_LAUNCHER="$ROOT/scripts/cpucc.sh")
  fi
  cmake --preset "$preset" "${launcher[@]}" "$@" >/dev/null
}

# build_preset <preset> [target...]: configure and build (every target when none is named).
build_preset() {
  local preset="$1"
  shift
  configure_preset "$preset"
  if [ $# -gt 0 ]; then
    cmake --build --preset "$preset" -j "$JOBS" --target "$@"
  else
    cmake --build --preset "$preset" -j "$JOBS"
  fi
}

#!/usr/bin/env bash
# Set up graspenvs on this machine: .venv at the repository root with a pinned CPU torch and the
# project (+ test extras), and a software Vulkan driver when SAPIEN cannot open a render device.
# Idempotent: a second run checks a stamp and the Vulkan probe and returns in about a second.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"
TORCH_PIN="torch==2.13.0"   # CPU build; an unpinned torch pulls a multi-GB CUDA build
STAMP="$VENV/.graspenvs-setup"

log() { printf '[setup] %s\n' "$*" >&2; }

want_stamp() {
  # What the installed environment must match: the dependency list and the torch pin.
  { cat "$ROOT/pyproject.toml"; echo "$TORCH_PIN"; } | sha256sum | cut -d' ' -f1
}

install_python_env() {
  if [ ! -x "$VENV/bin/python" ]; then
    log "creating $VENV"
    "$PY" -m venv "$VENV"
  fi
  if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$(want_stamp)" ]; then
    return 0
  fi
  log "installing $TORCH_PIN and the project (this takes a few minutes the first time)"
  "$VENV/bin/python" -m pip install --quiet --upgrade pip
  "$VENV/bin/python" -m pip install --quiet "$TORCH_PIN"
  "$VENV/bin/python" -m pip install --quiet -e "$ROOT[test]"
  want_stamp > "$STAMP"
}

vulkan_ok() {
  "$VENV/bin/python" - <<'PY' >/dev/null 2>&1
import sapien
# A RenderSystem creates the Vulkan instance: this is what fails without a usable driver.
sapien.render.RenderSystem(sapien.Device("cpu"))
PY
}

backports_stanza() {
  # Print a deb822 stanza for bookworm-backports, derived from the machine's own bookworm source
  # (same URIs and keyring), so no mirror host name is written anywhere by hand.
  local f apt_dir="${APT_ETC:-/etc/apt}"
  for f in "$apt_dir"/sources.list.d/*.sources; do
    [ -f "$f" ] || continue
    awk 'BEGIN{RS=""; FS="\n"}
      /Suites:[^\n]*bookworm([ \n]|$)/ && /URIs:/ && $0 !~ /security/ {
        uris=""; key=""; comp="main"
        for (i=1;i<=NF;i++) {
          if ($i ~ /^URIs:/) uris=$i
          if ($i ~ /^Signed-By:/) key=$i
          if ($i ~ /^Components:/) comp=$i
        }
        print "Types: deb"; print uris; print "Suites: bookworm-backports"; print comp
        if (key != "") print key
        exit
      }' "$f"
  done | head -n 5
  if [ -f "$apt_dir/sources.list" ]; then
    awk '$1=="deb" && $3=="bookworm" && $0 !~ /security/ {
           print "Types: deb"; print "URIs: " $2; print "Suites: bookworm-backports"
           printf "Components:"; for (i=4;i<=NF;i++) printf " %s", $i; print ""; exit }' "$apt_dir/sources.list"
  fi
}

install_software_vulkan() {
  local codename=""
  [ -r /etc/os-release ] && codename="$(. /etc/os-release; echo "${VERSION_CODENAME:-}")"
  if [ "$(id -u)" != 0 ] || [ "$codename" != bookworm ] || ! command -v apt-get >/dev/null; then
    cat >&2 <<'MSG'
[setup] SAPIEN cannot open a Vulkan device, and this is not a Debian 12 machine where we are root.
[setup] Rendering (cameras, point clouds) needs either a GPU Vulkan driver (NVIDIA driver with
[setup] its Vulkan ICD), or Mesa >= 25's software driver "lavapipe":
[setup]   Debian 12 : enable bookworm-backports, then
[setup]               apt-get install -t bookworm-backports mesa-vulkan-drivers libvulkan1
[setup]   Ubuntu    : apt-get install mesa-vulkan-drivers libvulkan1   (needs Mesa >= 25)
[setup] Then re-run this script. Mesa 22's lavapipe fails with ErrorFeatureNotPresent.
MSG
    return 1
  fi
  local target=/etc/apt/sources.list.d/graspenvs-bookworm-backports.sources
  if ! grep -rqs 'bookworm-backports' /etc/apt/sources.list /etc/apt/sources.list.d/; then
    local stanza; stanza="$(backports_stanza)"
    if [ -z "$stanza" ]; then
      log "no Debian bookworm apt source found to derive bookworm-backports from"; return 1
    fi
    log "adding apt source $target (derived from this machine's bookworm source)"
    printf '%s\n' "$stanza" > "$target"
  fi
  log "installing Mesa software Vulkan from bookworm-backports (apt)"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 >/dev/null
}

# Sourced with GRASPENVS_SETUP_LIB=1 (tests), only the functions above are defined.
[ "${GRASPENVS_SETUP_LIB:-0}" = 1 ] && return 0

install_python_env
if ! vulkan_ok; then
  install_software_vulkan || exit 1
  if ! vulkan_ok; then
    log "SAPIEN still cannot create a render system after installing Mesa; see the message above"
    exit 1
  fi
fi
log "ready: $VENV"

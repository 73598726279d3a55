#!/usr/bin/env bash
# Sets up PD-GS on a fresh Debian machine: a Vulkan driver when none is present (Mesa's lavapipe),
# a virtual environment in .venv with the CPU build of torch 2.13.0 and every Python package.
# Idempotent: a second run only checks. Usage: bash setup.sh
set -euo pipefail
cd "$(dirname "$0")"
VENV=${PDGS_VENV:-.venv}
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3

have_vulkan_icd() {
  local f
  for f in /usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json; do
    [ -e "$f" ] && return 0
  done
  return 1
}
if ! have_vulkan_icd; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: no Vulkan driver found, installing Mesa's lavapipe (mesa-vulkan-drivers)" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
  else
    echo "setup: no Vulkan driver found; install one (Debian: apt-get install mesa-vulkan-drivers)" >&2
  fi
fi

# Xvfb (the window tests draw into a virtual screen), PortAudio (sound beside --window, the
# microphone of --live) and chromium with its driver (pdgs-serve's page is tested in a real browser).
missing=""
command -v xvfb-run >/dev/null 2>&1 || missing="$missing xvfb"
ldconfig -p 2>/dev/null | grep -q libportaudio.so.2 || missing="$missing libportaudio2"
command -v chromium >/dev/null 2>&1 || missing="$missing chromium"
command -v chromedriver >/dev/null 2>&1 || missing="$missing chromium-driver"
if [ -n "$missing" ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "setup: installing$missing" >&2
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
fi

if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
PIP="$VENV/bin/python -m pip --disable-pip-version-check -q"
# torch first and pinned: the CPU build lies on local disk; an unpinned torch pulls a CUDA build.
$PIP install "torch==2.13.0"
# The commit that bundles and runs record (pdgs.provenance): a regular install has no git tree to ask.
if command -v git >/dev/null 2>&1 && git rev-parse HEAD >/dev/null 2>&1; then
  dirty=$(git status --porcelain --untracked-files=no)
  echo "$(git rev-parse HEAD)${dirty:+-dirty}" > pdgs/build_commit.txt
fi
# A regular install, so the tests run against the installed package (shaders included);
# PDGS_EDITABLE=1 installs in development mode instead.
if [ "${PDGS_EDITABLE:-0}" = 1 ]; then
  $PIP install -e ".[train,eval,dev,scale]"
else
  $PIP install ".[train,eval,dev,scale]"
fi
# mediapipe last and without its dependencies: a plain install downgrades numpy and overwrites
# the headless opencv with a GUI one (see docs/install.md). Last, because its metadata still
# asks for protobuf<5: installed before PD-GS, pip's resolver would print an "ERROR: pip's
# dependency resolver ..." block about it on every later install (--no-deps skips that check).
$PIP install --no-deps "mediapipe==0.10.21"
echo "setup: done; environment in $VENV" >&2

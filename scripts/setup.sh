#!/usr/bin/env bash
# Sets up everything `make demo` and `make test` need, and only what is missing:
#  - Debian packages: ffmpeg (torchcodec's video decoding) and Mesa's EGL/OSMesa (MuJoCo's off-screen rendering),
#    installed with apt-get when missing and apt is usable (root, or sudo without a password);
#  - .venv with Python 3.11 and this package installed editable with its test extra, its dependencies at the
#    versions pinned in constraints.txt (the whole dependency tree, so every checkout resolves the same).
# A stamp file records the hash of pyproject.toml and constraints.txt, so a second run costs a second.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3.11}
VENV=.venv
STAMP=$VENV/.oneshot-installed

need_debs=()
command -v ffmpeg >/dev/null 2>&1 || need_debs+=(ffmpeg)
ldconfig -p 2>/dev/null | grep -q "libEGL.so.1" || need_debs+=(libegl1 libgl1-mesa-dri)
ldconfig -p 2>/dev/null | grep -q "libOSMesa.so" || need_debs+=(libosmesa6)
if [ ${#need_debs[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing Debian packages: ${need_debs[*]}"
    apt-get update -qq >/dev/null 2>&1 || true
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need_debs[@]}" >/dev/null
  elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    echo "setup: installing Debian packages: ${need_debs[*]}"
    sudo -n apt-get update -qq >/dev/null 2>&1 || true
    sudo -n DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need_debs[@]}" >/dev/null
  else
    echo "setup: note: missing ${need_debs[*]} and no apt-get as root; video decodes with PyAV, rendering needs EGL or OSMesa" >&2
  fi
fi

if ! command -v "$PYTHON" >/dev/null 2>&1; then
  echo "setup: error: $PYTHON not found; install Python 3.11 (lerobot 0.4.4 is the newest release for it)" >&2
  exit 2
fi
want=$(cat pyproject.toml constraints.txt | sha256sum | cut -d' ' -f1)
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ]; then
  exit 0
fi
[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
echo "setup: installing oneshot-lerobot and its dependencies into $VENV (lerobot pulls torch 2.10, a CUDA build of ~8.6 GB: several minutes the first time)"
"$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null
"$VENV/bin/python" -m pip install -q -c constraints.txt -e ".[test]" 2>&1 | grep -v "^WARNING: Location" || true
"$VENV/bin/python" -c "import oneshot_lerobot, mujoco, rosbags, lerobot" 
echo "$want" > "$STAMP"
echo "setup: done"

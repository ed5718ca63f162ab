#!/usr/bin/env bash
# Install what `python -m hil.vm` needs to run the vcan suite in a qemu guest
# (docs/vcan.md): Debian's kernel with CAN modules, qemu, busybox for the guest's
# initramfs, can-utils (candump), kmod and iproute2 (modprobe, ip in the guest), and
# PyPI's virtme-ng into the project's Python. Idempotent: with everything present it
# only checks. Needs root (apt-get). Usage: tools/vm-setup.sh [PYTHON]
#   PYTHON: the interpreter the project runs with (default: $PYTHON, else `python`).
set -euo pipefail

PY="${1:-${PYTHON:-python}}"
APT_PACKAGES=(qemu-system-x86 linux-image-amd64 busybox-static can-utils kmod iproute2)
PIP_PACKAGES=(virtme-ng)

say() { echo "vm-setup: $*"; }

missing=()
for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
    if [ "$(id -u)" != 0 ]; then
        say "ERROR: need root to apt-get install ${missing[*]}"; exit 2
    fi
    say "apt-get install ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q
    apt-get install -y -q --no-install-recommends "${missing[@]}"
else
    say "Debian packages present: ${APT_PACKAGES[*]}"
fi

if ! "$PY" -c 'import virtme' 2>/dev/null || [ ! -x "$("$PY" -c 'import sys,os;print(os.path.join(os.path.dirname(sys.executable),"vng"))')" ]; then
    say "$PY -m pip install ${PIP_PACKAGES[*]}"
    "$PY" -m pip install -q "${PIP_PACKAGES[@]}"
else
    say "PyPI packages present: ${PIP_PACKAGES[*]}"
fi
# pyenv: make the new console scripts (vng, virtme-run) visible through the shims too
if command -v pyenv >/dev/null 2>&1; then pyenv rehash || true; fi

cd "$(dirname "$0")/.."
"$PY" -m hil.vm --check

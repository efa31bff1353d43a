#!/usr/bin/env bash
# Installs what rotorlink needs, idempotently: Debian packages (cross compiler,
# QEMU, clang for the fuzzer, stm32flash for the compatibility test) and a
# virtual environment with the Python package and its dev dependencies.
# Safe to run again: each step checks before it acts.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(gcc-arm-none-eabi libnewlib-arm-none-eabi binutils-arm-none-eabi
              qemu-system-arm clang libclang-rt-14-dev stm32flash valgrind
              gcc make python3-venv)

missing=()
for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "bootstrap: installing Debian packages: ${missing[*]}"
    SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    echo "bootstrap: creating .venv"
    "$PY" -m venv .venv
fi
stamp=.venv/.rotorlink-deps
# The editable install maps the top-level packages it found when it ran, so a
# new package (a folder with __init__.py) needs a re-install as much as a
# changed pyproject.toml or setup.py (the package map) does. The editable
# install builds no C: in the checkout `make sim-lib` builds the emulator
# library when it is first used.
want=$( { cat pyproject.toml setup.py; ls -d host/*/__init__.py host/rotorlink/*/__init__.py 2>/dev/null; } \
        | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    echo "bootstrap: installing Python dependencies into .venv"
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q -e '.[dev]'
    echo "$want" > "$stamp"
fi

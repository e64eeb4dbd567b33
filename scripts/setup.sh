#!/usr/bin/env bash
# Installs everything the project needs beyond the Rust toolchain, and does
# nothing that is already done:
#   - Debian packages (apt): nasm for openh264, libudev for gilrs (wheels,
#     pedals, gamepads), Mesa's software Vulkan for the camera and the
#     window, Xvfb for the window where there is no display, iproute2 for the multi-host tests, OpenSSL
#     for the secure mode's test certificates, DejaVu fonts for the text of
#     the study's figures, Python for the cross-checks against independent
#     tools;
#   - a Python virtual environment in .venv with the tools listed in
#     scripts/requirements-test.txt.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(
  build-essential pkg-config nasm libudev-dev
  mesa-vulkan-drivers xvfb
  iproute2 openssl fonts-dejavu-core
  python3 python3-venv python3-pip
)

missing=()
for package in "${APT_PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "ok installed"; then
    missing+=("$package")
  fi
done
if ((${#missing[@]})); then
  sudo=()
  if [ "$(id -u)" -ne 0 ]; then sudo=(sudo); fi
  echo "setup: installing Debian packages: ${missing[*]}"
  "${sudo[@]}" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

requirements=scripts/requirements-test.txt
stamp=.venv/.requirements
if ! cmp -s "$requirements" "$stamp" 2>/dev/null; then
  echo "setup: preparing the Python environment in .venv"
  python3 -m venv .venv
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r "$requirements"
  cp "$requirements" "$stamp"
fi

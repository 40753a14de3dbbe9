#!/usr/bin/env bash
# Set-up of a fresh machine: the system tools the test suite uses, then a build of everything.
# Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."

# urdfdom's check_urdf (Debian's liburdfdom-tools) validates the shipped URDFs as ROS tools read them;
# python3 regenerates them in a test; the latency harness draws its plot's text with DejaVu Sans.
font=/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf
if ! command -v check_urdf >/dev/null 2>&1 || ! command -v python3 >/dev/null 2>&1 || [ ! -f "$font" ]; then
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq liburdfdom-tools python3 fonts-dejavu-core >/dev/null
fi
command -v cargo-nextest >/dev/null 2>&1 || cargo install --locked cargo-nextest

cargo build --workspace --bins

#!/usr/bin/env bash
# Set-up of a fresh machine: the system tools the test suite uses, the project's Python
# environment and the MuJoCo library. It builds nothing: each of README.md's commands builds what it
# runs (the demo the release binaries, the test command the debug ones). Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."

# urdfdom's check_urdf (Debian's liburdfdom-tools) validates the shipped URDFs as ROS tools read them;
# python3 regenerates them in a test and runs the Python bridge; the latency harness and the demo draw
# their text with DejaVu Sans; the demo's frame strip renders offscreen with EGL on Mesa's software
# renderer (libegl1, libegl-mesa0, libgl1-mesa-dri; no GPU needed); systemd's systemd-analyze verifies the
# units config/install.sh writes (nothing of systemd needs to run).
missing=""
for pkg in liburdfdom-tools python3 python3-venv fonts-dejavu-core libegl1 libegl-mesa0 libgl1-mesa-dri systemd; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing="$missing $pkg"
done
if [ -n "$missing" ] || ! python3 -c 'import venv, ensurepip' >/dev/null 2>&1; then
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq liburdfdom-tools python3 python3-venv fonts-dejavu-core \
        libegl1 libegl-mesa0 libgl1-mesa-dri systemd >/dev/null
fi
command -v cargo-nextest >/dev/null 2>&1 || cargo install --locked cargo-nextest

# The Python side of the wire: a project-local virtual environment (.venv) with iceoryx2's Python
# bindings (the same 0.10 as the Rust crate) and python/preshape_wire (editable).
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
if ! .venv/bin/python -c 'import iceoryx2, preshape_wire' >/dev/null 2>&1; then
    .venv/bin/pip install --quiet --disable-pip-version-check 'iceoryx2==0.10.0'
    .venv/bin/pip install --quiet --disable-pip-version-check -e python
fi

# MuJoCo for the bridge's `mujoco` feature: the 3.17.0 library (the one mujoco-rs 7.0.0 is made for)
# from its PyPI wheel, unpacked into .mujoco/ (no Python needed to use it), with the libmujoco.so that
# .cargo/config.toml's MUJOCO_DYNAMIC_LINK_DIR points the build at.
if [ ! -e .mujoco/lib/libmujoco.so ]; then
    .venv/bin/pip install --quiet --disable-pip-version-check --no-deps --target .mujoco/wheel 'mujoco==3.17.0'
    mkdir -p .mujoco/lib
    ln -sf ../wheel/mujoco/libmujoco.so.3.17.0 .mujoco/lib/libmujoco.so
    ln -sf ../wheel/mujoco/libmujoco.so.3.17.0 .mujoco/lib/libmujoco.so.3.17.0
fi


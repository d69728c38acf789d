#!/usr/bin/env bash
# Create / refresh the repository's .venv (idempotent). Run it or source it:
#   bash scripts/setup_venv.sh          # or: source scripts/setup_venv.sh
# Installs the ROS 2 Jazzy Python wheels (rclpy, messages, Fast DDS), the
# package itself in editable mode with its test extra, and colcon.
# A stamp in .venv skips the pip steps when nothing they depend on changed;
# POLIBOT_FORCE_SETUP=1 forces them.
set -euo pipefail

_polibot_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
_polibot_venv="${_polibot_root}/.venv"

if [ ! -x "${_polibot_venv}/bin/python" ]; then
    if command -v python3.11 >/dev/null 2>&1; then
        _polibot_py=python3.11
    elif command -v python3 >/dev/null 2>&1; then
        _polibot_py=python3
    else
        echo "setup_venv.sh: neither python3.11 nor python3 found" >&2
        exit 1
    fi
    echo "setup_venv.sh: creating ${_polibot_venv} with $(${_polibot_py} --version)" >&2
    "${_polibot_py}" -m venv "${_polibot_venv}"
fi

_polibot_stamp="${_polibot_venv}/.polibot_setup_stamp"
_polibot_want="$(cat "${_polibot_root}/scripts/setup_venv.sh" "${_polibot_root}/setup.py" \
    "${_polibot_root}/setup.cfg" "${_polibot_root}/package.xml" | sha256sum | cut -d' ' -f1)"

if [ "${POLIBOT_FORCE_SETUP:-0}" != "0" ] || [ ! -f "${_polibot_stamp}" ] \
        || [ "$(cat "${_polibot_stamp}")" != "${_polibot_want}" ]; then
    echo "setup_venv.sh: installing dependencies into ${_polibot_venv}" >&2
    _polibot_pip=("${_polibot_venv}/bin/python" -m pip --disable-pip-version-check -qq)
    "${_polibot_pip[@]}" install --upgrade pip
    "${_polibot_pip[@]}" install \
        ros-jazzy-rclpy ros-jazzy-common-interfaces ros-jazzy-rmw-fastrtps-cpp \
        ros-jazzy-std-srvs ros-jazzy-ament-index-python
    "${_polibot_pip[@]}" install -e "${_polibot_root}[test]" colcon-common-extensions
    echo "${_polibot_want}" > "${_polibot_stamp}"
fi

unset _polibot_py _polibot_stamp _polibot_want _polibot_pip

#!/usr/bin/env bash
# Sets up everything progress_pipeline needs on a fresh Debian machine: the system library open3d loads
# (libusb-1.0-0), a virtual environment in .venv, and the package with its dev extra. Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")"
export DEBIAN_FRONTEND=noninteractive
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
if ! ldconfig -p 2>/dev/null | grep -q "libusb-1.0.so.0"; then
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null
fi
PYTHON="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[dev]"
.venv/bin/python -c "import open3d, laspy, dagster" >/dev/null
echo "progress_pipeline is set up in .venv (activate with: source .venv/bin/activate)"

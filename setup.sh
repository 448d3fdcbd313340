#!/usr/bin/env bash
# Sets up everything progress_pipeline needs on a fresh Debian machine: the system library open3d loads
# (libusb-1.0-0), Chromium (headless, for the test that renders the HTML report), PostgreSQL's server programs
# (the production tests start a server of their own on a free port), a virtual environment
# in .venv, and the package with its dev extra (moto's S3 server among it). Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")"
export DEBIAN_FRONTEND=noninteractive
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
APT_PACKAGES=()
ldconfig -p 2>/dev/null | grep -q "libusb-1.0.so.0" || APT_PACKAGES+=(libusb-1.0-0)
[ -x /usr/bin/chromium ] || APT_PACKAGES+=(chromium)
compgen -G "/usr/lib/postgresql/*/bin/initdb" >/dev/null || APT_PACKAGES+=(postgresql)
if [ "${#APT_PACKAGES[@]}" -gt 0 ]; then
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq "${APT_PACKAGES[@]}" >/dev/null
fi
PYTHON="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[dev]"
.venv/bin/python -c "import open3d, laspy, dagster" >/dev/null
echo "progress_pipeline is set up in .venv (activate with: source .venv/bin/activate)"

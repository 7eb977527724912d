#!/usr/bin/env bash
# Set up everything the project needs in ./.venv (idempotent): Python packages with the test, Ray,
# Gymnasium, video and browser-test extras, from pyproject.toml (the browser test also needs
# Debian's chromium: apt-get install chromium; it skips without it). Safe to re-run; a second
# run only checks what is installed.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install --quiet --disable-pip-version-check --upgrade pip
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e '.[dev,ray,gym,video,browser]'

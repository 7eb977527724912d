#!/usr/bin/env bash
# Set up everything the project needs in ./.venv: Python packages with the test, Ray, Gymnasium,
# video and browser-test extras, from pyproject.toml (the browser test also needs Debian's
# chromium: apt-get install chromium; it skips without it). A second run only checks: when
# pyproject.toml and the interpreter are those of the last install and the packages import, it
# says so and stops (a few seconds); otherwise it installs (about 90 s on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/.."
STAMP=.venv/.bootstrap-stamp
want="$(python3 --version 2>&1) $(sha256sum pyproject.toml | cut -d' ' -f1)"
if [[ -f $STAMP && "$(cat "$STAMP")" == "$want" ]] \
    && .venv/bin/python -c "import tabletennis, reps, mujoco, rerun, pytest" 2>/dev/null; then
    echo "bootstrap: .venv is up to date with pyproject.toml (nothing to install)"
    exit 0
fi
start=$SECONDS
echo "bootstrap: installing into .venv (about 90 s)..."
python3 -m venv .venv
export PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONWARNINGS=ignore
echo "bootstrap: [1/2] pip"
.venv/bin/python -m pip install --quiet --upgrade pip
echo "bootstrap: [2/2] the project and its extras (dev, ray, gym, video, browser)"
.venv/bin/python -m pip install --quiet -e '.[dev,ray,gym,video,browser]'
echo "$want" > "$STAMP"
echo "bootstrap: done in $((SECONDS - start)) s; run the tests with: .venv/bin/python -m pytest -q"

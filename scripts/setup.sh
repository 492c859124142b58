#!/usr/bin/env bash
# What a fresh machine lacks for building and testing conemap:
# fontconfig and a font (the evaluation's PNG plots), and a local Python
# venv with numpy (the dataset-format test) and the rerun CLI (the
# visualiser's recording checks), and Chromium (the fleet page's test in a
# real headless browser). Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! pkg-config --exists fontconfig 2>/dev/null || ! fc-list 2>/dev/null | grep -q .; then
    echo "installing fontconfig and a font for the evaluation plots"
    apt-get update -qq && apt-get install -y -qq pkg-config libfontconfig1-dev fonts-dejavu-core >/dev/null
fi

if ! .venv/bin/python -c 'import numpy' 2>/dev/null; then
    echo "setting up .venv (numpy) for the dataset-format tests"
    python3 -m venv .venv
    .venv/bin/pip install --quiet --disable-pip-version-check 'numpy==2.4.6'
fi

# The rerun CLI (`rerun rrd verify/print/stats`) that the visualiser's tests use
# to check the recordings it writes; same version as the `rerun` crate.
if [ ! -x .venv/bin/rerun ]; then
    echo "installing rerun-sdk into .venv for the visualiser tests"
    .venv/bin/pip install --quiet --disable-pip-version-check 'rerun-sdk==0.36.3'
fi

# A real headless browser for the fleet page's test (services/fleet/tests).
if ! command -v chromium >/dev/null && ! command -v chromium-browser >/dev/null && [ -z "${CONEMAP_CHROMIUM:-}" ]; then
    echo "installing chromium for the fleet page's browser test"
    apt-get update -qq && apt-get install -y -qq --no-install-recommends chromium >/dev/null
fi

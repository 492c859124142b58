#!/usr/bin/env bash
# What a fresh machine lacks for building and testing conemap:
# fontconfig and a font (the evaluation's PNG plots), and a local Python
# venv with numpy (the dataset-format test). Safe to run again.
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

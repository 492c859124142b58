#!/usr/bin/env bash
# Run every conemap test on a fresh machine: sets up what the tests need
# (a local Python venv with numpy, for the numpy-compatibility test), then
# runs the whole workspace's tests.
set -euo pipefail
cd "$(dirname "$0")/.."

venv=.venv
if ! "$venv/bin/python" -c 'import numpy' 2>/dev/null; then
    echo "setting up $venv (numpy) for the dataset-format tests"
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check 'numpy==2.4.6'
fi
export CONEMAP_PYTHON="$PWD/$venv/bin/python"

cargo test --workspace --all-targets "$@"

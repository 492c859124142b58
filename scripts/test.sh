#!/usr/bin/env bash
# Run every conemap test on a fresh machine: sets up what the tests need
# (scripts/setup.sh), then runs the whole workspace's tests.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/setup.sh
export CONEMAP_PYTHON="$PWD/.venv/bin/python"

# Release: the learned baselines train in the tests, and burn unoptimised is slow.
cargo test --workspace --all-targets --release "$@"

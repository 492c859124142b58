#!/usr/bin/env bash
# Play every NMEA capture of gpsd's regression corpus through conemap's NMEA
# ingest and set it against gpsd's own answers (the test
# services/device-parsers/tests/gpsd_corpus.rs on the whole corpus instead of
# the excerpt in data/gpsd/).
#
#   scripts/gpsd-corpus.sh [DIR]    (default DIR: target/gpsd-corpus)
#
# Fetches github ntpsec/gpsd's test/daemon/ (BSD-2-Clause) with git, writes
# DIR/answers.json with data/gpsd/derive.py, and prints a row per capture.
set -euo pipefail
cd "$(dirname "$0")/.."
dir="${1:-target/gpsd-corpus}"
if [ ! -d "$dir/.git" ]; then
    git clone --quiet --depth 1 --filter=blob:none --sparse https://github.com/ntpsec/gpsd "$dir"
    git -C "$dir" sparse-checkout set test/daemon
fi
python3 data/gpsd/derive.py "$dir/test/daemon" "$dir/test/daemon/answers.json"
CONEMAP_GPSD_CORPUS="$(cd "$dir/test/daemon" && pwd)" \
    cargo test --release --locked -p device-parsers --test gpsd_corpus -- --nocapture

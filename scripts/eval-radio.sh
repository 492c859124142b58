#!/usr/bin/env bash
# The product's evaluation with real-radio errors, in three reports under OUT
# (default reports/eval-radio):
#   OUT/validation/  20 validation sites (layouts 1000000..1000020): where the
#                    default is chosen, the candidate model against the
#                    previous default and raw ranges;
#   OUT/             50 test sites (layouts 2000000..2000050, radios drawn
#                    uncalibrated, each replayed calibrated too) and the six
#                    LIAS drives (each also with the other run's calibration
#                    of its tag) in one report: raw ranges and the default;
#   OUT/geometry/    10 of the test sites with the tag height off by 0.3 m and
#                    the lever arm off by 0.1 m.
# The LIAS import and calibrations come from scripts/lias-eval.sh (run first
# if its imported logs are missing).
# Usage: scripts/eval-radio.sh [OUT] [CANDIDATE_MODEL]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-reports/eval-radio}
candidate=${2:-models/proposed-radio-h64}
previous=models/proposed-sites-step-h64
lias=reports/eval-drives-lias
cargo build --release --locked -p conemap-lab
conemap() { "${CARGO_TARGET_DIR:-target}/release/conemap-lab" "$@"; }  # the lab runs the product's commands too
[ -f "$lias/import/lias-fast-tag0.log" ] || scripts/lias-eval.sh "$lias"

common=(--losses huber --ranges best-fit --jobs 2 --resume)
conemap eval-drives --sites 20 --first-layout 1000000 --model "$candidate" \
    --methods "raw,proposed,proposed@$previous" "${common[@]}" --out "$out/validation"

recorded=()
for tag in 0 1 2; do
    recorded+=(--log "$lias/import/lias-mid-tag$tag.log" --truth "$lias/import/lias-mid-tag$tag.survey.json"
               --calibration "$lias/calibrations/fast-tag$tag.toml")
    recorded+=(--log "$lias/import/lias-fast-tag$tag.log" --truth "$lias/import/lias-fast-tag$tag.survey.json"
               --calibration "$lias/calibrations/mid-tag$tag.toml")
done
conemap eval-drives --sites 50 --first-layout 2000000 --calibrated-sites "${recorded[@]}" --tag-height-m 0.972 \
    --model "$candidate" --methods raw,proposed "${common[@]}" --out "$out"

conemap eval-drives --sites 10 --first-layout 2000000 --height-error-m 0.3 --lever-arm-error-m 0.1 \
    --model "$candidate" --methods raw,proposed "${common[@]}" --out "$out/geometry"

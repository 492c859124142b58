#!/usr/bin/env bash
# The real-radio evaluation on the LIAS-CUHKSZ recordings (data/lias):
# import the six drives (2 runs x 3 tags) and check the import against the
# authors' calibration (OUT/import-check.md), calibrate each tag on one run,
# then replay every drive through the live pipeline uncalibrated and with the
# OTHER run's calibration of its tag (reports/eval-drives-lias/report.md).
# Usage: scripts/lias-eval.sh [OUT]   (default reports/eval-drives-lias)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-reports/eval-drives-lias}
cargo build --release --locked -p conemap-lab -p sim-feeder
conemap() { "${CARGO_TARGET_DIR:-target}/release/conemap-lab" "$@"; }  # the lab runs the product's commands too
sim_feeder() { "${CARGO_TARGET_DIR:-target}/release/sim-feeder" "$@"; }

mkdir -p "$out/calibrations"
conemap import lias --dir data/lias --out "$out/import"
# The tags ride 0.970-0.973 m above the floor (motion capture); the anchors' heights are in the surveys.
tag_height_m=0.972
# The simulator's radio model fitted to all six drives, then each drive against it.
fit=(); for d in "$out"/import/lias-*.log; do fit+=(--log "$d" --truth "${d%.log}.survey.json"); done
sim_feeder fit-radio "${fit[@]}" --tag-height-m "$tag_height_m" --out sim-feeder/presets/radio-lias.toml
{
    echo "# Real against simulated radios on the LIAS drives"
    echo
    echo "Written by \`scripts/lias-eval.sh\`: each run's range errors against the slant reference (its three tags pooled,"
    echo "each tag-anchor pair a radio of its own), and the same drives with their ranges drawn from the fitted radio model"
    echo "(\`sim-feeder report --compare LOG TRUTH ...\`, seed 7; drive k simulated under seed 7 + k)."
    echo
    for run in fast mid; do
        drives=(); for tag in 0 1 2; do d="$out/import/lias-$run-tag$tag"; drives+=(--compare "$d.log" "$d.survey.json"); done
        sim_feeder report "${drives[@]}" --radio sim-feeder/presets/radio-lias.toml --tag-height-m "$tag_height_m" \
            || echo "(a statistic is outside its band)"
        echo
    done
} > "$out/radio-compare.md"
args=()
for tag in 0 1 2; do
    for run in fast mid; do
        conemap calibrate --log "$out/import/lias-$run-tag$tag.log" --truth "$out/import/lias-$run-tag$tag.survey.json" \
            --tag-height-m "$tag_height_m" --out "$out/calibrations/$run-tag$tag.toml"
    done
    # Each drive scored with the other run's calibration of its tag.
    args+=(--log "$out/import/lias-mid-tag$tag.log" --truth "$out/import/lias-mid-tag$tag.survey.json"
           --calibration "$out/calibrations/fast-tag$tag.toml")
    args+=(--log "$out/import/lias-fast-tag$tag.log" --truth "$out/import/lias-fast-tag$tag.survey.json"
           --calibration "$out/calibrations/mid-tag$tag.toml")
done
conemap eval-drives "${args[@]}" --tag-height-m "$tag_height_m" --methods raw,proposed --losses huber \
    --ranges denoised,best-fit --out "$out"

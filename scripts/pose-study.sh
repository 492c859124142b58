#!/usr/bin/env bash
# The pose-encoding study (reports/pose-encoding/report.md): one H = 64 model per
# pose encoding, trained alike on the same 100 randomised training layouts,
# each scored on the 60 held-out test layouts as simulated and with every
# scene turned 90 degrees and moved 500 m. About 40 minutes on 2 cores.
#   scripts/pose-study.sh [WORK_DIR]   (default out/pose-study)
set -euo pipefail
cd "$(dirname "$0")/.."
work=${1:-out/pose-study}
cargo build --release -p sim-feeder -p training --bin sim-feeder --bin train -p bench --bin pose-study
bin=${CARGO_TARGET_DIR:-target}/release
"$bin/sim-feeder" sites --train-layouts 100 --val-layouts 40 --test-layouts 60 --seed 7 --out "$work/data"
train() { # NAME ENCODING [EXTRA...]
    local name=$1 encoding=$2
    shift 2
    if [ ! -f "$work/$name/model.safetensors" ]; then
        resume=()
        [ -d "$work/$name/checkpoint" ] && resume=(--resume)
        "$bin/train" --data "$work/data" --hidden 64 --same-step-feature --pose-encoding "$encoding" \
            --stage1-epochs 0 --stage2-epochs 8 --seed 0 --keep range "$@" "${resume[@]}" --out "$work/$name"
    fi
}
for e in absolute start velocity motion; do
    train "$e" "$e"
done
# The loss the shipped sites model uses: nearly L1, NLOS samples fully weighted.
train motion-l1 motion --huber-delta-m 0.05 --alpha 1.0
"$bin/pose-study" --data "$work/data" --out reports/pose-encoding \
    --seen "the study models: layouts 0..100; proposed-sites-h64: layouts 0..300; no test layout (from 1000000) by any" \
    --model "$work/absolute" --model "$work/start" --model "$work/velocity" --model "$work/motion" --model "$work/motion-l1" \
    --model models/proposed-sites-h64
# The paper's trapezoid, which the sites model never saw and the field model was trained on.
"$bin/sim-feeder" generate --regime field --seed 7 --episodes 200 --out "$work/trapezoid"
"$bin/pose-study" --data "$work/trapezoid" --out reports/pose-encoding/trapezoid \
    --seen "proposed-field-h64: this site (the field drive, seed 11); proposed-sites-h64: never (layouts 0..300, no trapezoid within 20 % of the paper's)" \
    --model models/proposed-sites-h64 --model models/proposed-field-h64

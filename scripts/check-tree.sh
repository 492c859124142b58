#!/usr/bin/env bash
# The repository's weight rules (docs/models.md, "Training"), checked on the
# tracked files of a git work tree (default: this one; or the one given):
# - no tracked file over 5 MB (5 000 000 bytes) outside models/: a trained
#   model ships there, and nothing else of that size belongs in git;
# - a training's resumable checkpoint (a `checkpoint/` folder) holds one
#   epoch's state, not several: at most one `net-*.bpk` and one
#   `optimizer-*.bpk`;
# - a finished training (its folder holds `model.safetensors`) keeps its
#   model and reports, not its checkpoint.
# Prints each offence and exits 1 if there is one.
set -euo pipefail
cd "${1:-$(dirname "$0")/..}"

limit=5000000
failed=0

while IFS= read -r -d '' file; do
    [ -f "$file" ] || continue
    size=$(stat -c %s -- "$file")
    case "$file" in
        models/*) ;;
        *) if [ "$size" -gt "$limit" ]; then
               echo "tree: $file is $size bytes, over $limit outside models/" >&2
               failed=1
           fi ;;
    esac
done < <(git ls-files -z)

# Each tracked checkpoint folder, once.
mapfile -t checkpoints < <(git ls-files | grep -E '(^|/)checkpoint/[^/]+$' | sed -E 's#/[^/]+$##' | sort -u)
for dir in "${checkpoints[@]}"; do
    for kind in net optimizer; do
        count=$(git ls-files -- "$dir" | grep -cE "/$kind-[0-9]+\.bpk$" || true)
        if [ "$count" -gt 1 ]; then
            echo "tree: $dir holds $count $kind checkpoints; a training keeps its latest only" >&2
            failed=1
        fi
    done
    training=$(dirname "$dir")
    if git ls-files --error-unmatch -- "$training/model.safetensors" >/dev/null 2>&1; then
        echo "tree: $dir is the checkpoint of a finished training ($training/model.safetensors); remove it" >&2
        failed=1
    fi
done

exit "$failed"

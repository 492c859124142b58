#!/usr/bin/env bash
# Run fuzz targets for SECONDS each, all at once, at low priority:
#   fuzz/run.sh SECONDS TARGET...
# Each target's corpus grows in fuzz/corpus/TARGET (seeded from fuzz/seeds/TARGET),
# crashes land in fuzz/artifacts/TARGET, and libFuzzer's log with its final
# statistics (executions, coverage, peak RSS) in fuzz/logs/TARGET.log.
set -euo pipefail
cd "$(dirname "$0")"
seconds=$1; shift
features=()
for t in "$@"; do
  case $t in
    pipeline_toml|model_config) features+=(heavy);;
    event_log) features+=(replay);;
  esac
done
heavy=""
[ ${#features[@]} -gt 0 ] && heavy="--features $(IFS=,; echo "${features[*]}")"
export RUSTC_BOOTSTRAP=1   # cargo fuzz asks for nightly flags; the machine has one stable toolchain
# Its own target directory: the fuzz build never shares (or locks) the project's.
export CARGO_TARGET_DIR=${CONEMAP_FUZZ_TARGET_DIR:-$HOME/.cache/conemap-fuzz/target}
mkdir -p logs
cargo fuzz build -O -a -s none $heavy
pids=()
for t in "$@"; do
  mkdir -p "corpus/$t" "artifacts/$t"
  nice -n 19 cargo fuzz run -O -a -s none $heavy "$t" "corpus/$t" "seeds/$t" -- \
    -max_total_time="$seconds" -print_final_stats=1 -artifact_prefix="artifacts/$t/" \
    > "logs/$t.log" 2>&1 &
  pids+=($!)
done
status=0
for p in "${pids[@]}"; do wait "$p" || status=1; done
for t in "$@"; do
  echo "== $t"; grep -E "^stat::(number_of_executed_units|peak_rss_mb|new_units_added)|cov:|crash|panicked|ERROR" "logs/$t.log" | tail -6
done
exit $status

#!/usr/bin/env bash
# The crate graph's rules (docs/architecture.md), checked with `cargo tree`
# on the normal and build dependencies (what a binary links):
# - formats depends on nothing of conemap's;
# - the mapper, ingest and denoiser services' builds contain no simulator;
# - the mapper (the pure solver and the online map) contains no iceoryx2 and no runtime (it reads the
#   pipeline's payloads, ipc-types without its `shm` feature, as plain data);
# - the range calibration and the recording importers are pure (no iceoryx2);
# - the device parsers are pure: no IPC, no runtime, no simulator (the fuzz targets link them alone);
# - the denoisers (inference) and the denoiser service link no burn, training, plotting or progress-bar code;
# - the fleet service (many vehicles over the network) links no iceoryx2, model or simulator;
# - the vehicle's fleet bridge links no model, recording or simulator.
# - the product (`conemap`, as `cargo build -p conemap` builds it for the vehicle) links no lab, no
#   training engine and no simulator: no plotting, burn, training, bench, `conemap-lab`, sim-feeder
#   or rand_distr (the simulator is the `sim` feature: docs/architecture.md, "What the product links").
set -euo pipefail
cd "$(dirname "$0")/.."

ours=(formats ipc-types runtime binner binner-service calibration recordings device-parsers ingest-service range-filters denoisers training
      denoiser-service mapper mapper-service wzdx fleet fleet-bridge visualiser sim-feeder bench conemap conemap-lab)
failed=0

deps_of() {
    cargo tree -p "$1" -e normal,build --prefix none --format '{p}' "${@:2}" | awk '{print $1}' | sort -u
}

forbid() { # package, forbidden dependency...
    local pkg=$1; shift
    local tree
    tree=$(deps_of "$pkg")
    for dep in "$@"; do
        if grep -qx -- "$dep" <<<"$tree"; then
            echo "crate graph: \`$pkg\` depends on \`$dep\`" >&2
            cargo tree -p "$pkg" -e normal,build -i "$dep" >&2 || true
            failed=1
        fi
    done
}

others=()
for p in "${ours[@]}"; do [ "$p" != formats ] && others+=("$p"); done
forbid formats "${others[@]}"
forbid mapper sim-feeder iceoryx2 runtime
forbid ingest-service sim-feeder
forbid denoiser-service sim-feeder burn training plotters indicatif mapper
forbid binner iceoryx2 sim-feeder
forbid calibration iceoryx2 ipc-types runtime sim-feeder
forbid recordings iceoryx2 ipc-types runtime sim-feeder
forbid device-parsers iceoryx2 ipc-types runtime sim-feeder serialport
forbid range-filters iceoryx2 burn sim-feeder
forbid denoisers iceoryx2 sim-feeder burn training plotters indicatif mapper
forbid fleet iceoryx2 burn rerun sim-feeder
forbid fleet-bridge burn rerun sim-feeder training
forbid conemap plotters burn training bench conemap-lab sim-feeder rand_distr

if [ "$failed" = 0 ]; then echo "crate graph: ok"; fi
exit "$failed"

#!/usr/bin/env bash
# Build the product, `conemap`, for a 64-bit ARM in-vehicle computer
# (aarch64-unknown-linux-gnu, glibc), with nothing but Debian's cross C
# compiler: installs gcc-aarch64-linux-gnu and the Rust target if missing,
# then builds `target/aarch64-unknown-linux-gnu/release/conemap` and prints
# its size and what `file` says of it. The lab (`conemap-lab`) is not built:
# it links the plotting (fontconfig) the vehicle does not need; nor is the
# built-in simulator, unless asked for (cargo's flags are passed on).
#
#   scripts/cross-build.sh                  # into $CARGO_TARGET_DIR or target/
#   scripts/cross-build.sh --features sim   # with the simulator (`run --sim` on the target)
#
# Deploy: copy the binary to the vehicle's PREFIX/bin/ and
# models/proposed-radio-h64/ to PREFIX/share/conemap/models/ (README.md).
set -euo pipefail
cd "$(dirname "$0")/.."

target=aarch64-unknown-linux-gnu
# What the build needs and cannot get (no package mirror, no rustup
# server) exits 3, so that CI can say so apart from a build that failed.
if ! command -v aarch64-linux-gnu-gcc >/dev/null; then
    echo "== installing Debian's gcc-aarch64-linux-gnu and g++-aarch64-linux-gnu"
    sudo=""
    [ "$(id -u)" -eq 0 ] || sudo="sudo"
    $sudo apt-get install -y -q gcc-aarch64-linux-gnu g++-aarch64-linux-gnu \
        || { echo "cross-build: the cross C compiler could not be installed" >&2; exit 3; }
fi
if ! rustup target list --installed | grep -qx "$target"; then
    echo "== rustup target add $target"
    rustup target add "$target" || { echo "cross-build: the Rust target $target could not be added" >&2; exit 3; }
fi

export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
export CXX_aarch64_unknown_linux_gnu=aarch64-linux-gnu-g++
export AR_aarch64_unknown_linux_gnu=aarch64-linux-gnu-ar

start=$(date +%s)
cargo build --release --locked --target "$target" -p conemap --bin conemap "$@"
took=$(( $(date +%s) - start ))

bin="${CARGO_TARGET_DIR:-target}/$target/release/conemap"
aarch64-linux-gnu-strip -o "$bin.stripped" "$bin"
echo "== built $bin in ${took} s: $(stat -c %s "$bin") bytes ($(stat -c %s "$bin.stripped") stripped, $bin.stripped)"
file "$bin" 2>/dev/null || true

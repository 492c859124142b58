#!/usr/bin/env bash
# A picture of Rerun's web viewer showing a recording (docs/viewer.png):
#   scripts/viewer-screenshot.sh RECORDING.rrd OUT.png
# Serves the recording with the project's rerun CLI (`rerun --serve-web`),
# opens the page in headless Chromium (software WebGL: no GPU, no display)
# over the DevTools protocol, and writes the screenshot once the viewer has
# drawn. Needs scripts/setup.sh's .venv and Chromium; installs the DevTools
# client (websocket-client) into .venv.
set -euo pipefail
cd "$(dirname "$0")/.."
rrd=${1:?usage: scripts/viewer-screenshot.sh RECORDING.rrd OUT.png}
out=${2:?usage: scripts/viewer-screenshot.sh RECORDING.rrd OUT.png}
[ -f "$rrd" ] || { echo "no recording at $rrd" >&2; exit 1; }
[ -x .venv/bin/rerun ] || scripts/setup.sh
.venv/bin/python -c 'import websocket' 2>/dev/null \
    || .venv/bin/pip install --quiet --disable-pip-version-check 'websocket-client==1.9.2'
free_port() { .venv/bin/python -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
grpc=$(free_port)
web=$(free_port)
# In a process group of its own: .venv/bin/rerun is a Python wrapper that runs
# the viewer as its child, and both must stop.
setsid .venv/bin/rerun --serve-web --port "$grpc" --web-viewer-port "$web" "$rrd" >/dev/null 2>&1 &
server=$!
trap 'kill -- -$server 2>/dev/null || true' EXIT
for _ in $(seq 100); do
    curl -fs "http://127.0.0.1:$web/" >/dev/null 2>&1 && break
    sleep 0.2
done
.venv/bin/python scripts/viewer-screenshot.py \
    "http://127.0.0.1:$web/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A$grpc%2Fproxy" "$out"

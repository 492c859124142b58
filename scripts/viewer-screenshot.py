#!/usr/bin/env python3
"""A screenshot of Rerun's web viewer showing a recording, from headless Chromium.

Usage: scripts/viewer-screenshot.sh RECORDING.rrd OUT.png

The shell wrapper serves the recording with `rerun --serve-web` (the project's
.venv) and runs this with the page's URL. This drives Chromium over the DevTools
protocol: it opens the page, waits until the viewer has drawn (the page's
canvas stops changing), and writes the PNG. Chromium renders WebGL in software
(SwiftShader), so it needs no GPU and no display.
"""

import base64
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request

import websocket  # websocket-client, installed into .venv by the wrapper


def devtools(port, timeout_s=30):
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list") as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
                if pages:
                    return pages[0]["webSocketDebuggerUrl"]
        except OSError:
            pass
        time.sleep(0.2)
    raise SystemExit(f"Chromium's DevTools did not answer on port {port}")


class Page:
    def __init__(self, ws_url):
        self.ws = websocket.create_connection(ws_url, timeout=60)
        self.next_id = 0

    def call(self, method, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise SystemExit(f"{method}: {msg['error']}")
                return msg.get("result", {})


def main():
    url, out, width, height = sys.argv[1], sys.argv[2], 1600, 1000
    chromium = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if chromium is None:
        raise SystemExit("no chromium on PATH")
    port = 9300 + os.getpid() % 500
    profile = tempfile.mkdtemp(prefix="conemap-viewer-shot-")
    browser = subprocess.Popen(
        [
            chromium, "--headless=new", "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", f"--window-size={width},{height}",
            f"--remote-debugging-port={port}", f"--user-data-dir={profile}", "about:blank",
        ],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        page = Page(devtools(port))
        page.call("Page.enable")
        page.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        page.call("Page.navigate", url=url)
        # Wait until two screenshots 3 s apart are equal and the viewer has drawn something.
        previous, shot, deadline = None, None, time.time() + 180
        while time.time() < deadline:
            time.sleep(3)
            shot = page.call("Page.captureScreenshot", format="png")["data"]
            if shot == previous and len(shot) > 100_000:
                break
            previous = shot
        else:
            print("warning: the viewer was still changing when the time was up", file=sys.stderr)
        with open(out, "wb") as f:
            f.write(base64.b64decode(shot))
        print(f"wrote {out}")
    finally:
        browser.terminate()
        browser.wait(timeout=10)
        shutil.rmtree(profile, ignore_errors=True)


if __name__ == "__main__":
    main()

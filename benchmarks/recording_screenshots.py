"""Look at a recording the way a user does: rerun's web viewer in headless Chromium, screenshots.

    python benchmarks/recording_screenshots.py recordings/pile-300.rrd --out shots/ [--zoom 4 --zoom 16]

Needs Debian's chromium (apt-get install chromium) and websocket-client (pip). Starts
`rerun --web-viewer` on the file, opens it in headless Chromium (WebGL on SwiftShader: the default
WebGPU path fails there), waits for the viewer to load and play to the last row, and writes
`overview.png`, then one screenshot per --zoom factor (ctrl + wheel over the pile view, centred on the
--at fraction of the view) and, with --row, one with the time cursor moved to that row.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout: float = 30.0) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        try:
            urllib.request.urlopen(url, timeout=2).read()
            return
        except Exception:
            time.sleep(0.5)
    raise RuntimeError(f"{url} did not answer in {timeout} s")


class Page:
    def __init__(self, ws_url: str):
        import websocket

        self.ws = websocket.create_connection(ws_url, timeout=240)
        self.n = 0

    def call(self, method: str, **params):
        self.n += 1
        self.ws.send(json.dumps({"id": self.n, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self.n:
                return msg.get("result", {})

    def shot(self, path: Path) -> None:
        data = self.call("Page.captureScreenshot", format="png")["data"]
        path.write_bytes(base64.b64decode(data))
        print(f"wrote {path}")

    def wheel(self, x: float, y: float, dy: float, ctrl: bool = True) -> None:
        self.call("Input.dispatchMouseEvent", type="mouseWheel", x=x, y=y, deltaX=0, deltaY=dy,
                  modifiers=2 if ctrl else 0)

    def key(self, key: str, code: str, vk: int) -> None:
        for t in ("keyDown", "keyUp"):
            self.call("Input.dispatchKeyEvent", type=t, key=key, code=code, windowsVirtualKeyCode=vk)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("rrd")
    ap.add_argument("--out", default="shots")
    ap.add_argument("--zoom", type=float, action="append", default=[])
    ap.add_argument("--at", default="0.3,0.5", help="where to zoom, as fractions of the window (x,y)")
    ap.add_argument("--wait", type=float, default=20.0, help="seconds for the viewer to load and play")
    ap.add_argument("--size", default="1600,1000")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    W, H = (int(v) for v in a.size.split(","))
    web, grpc, dbg = free_port(), free_port(), free_port()
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    viewer = subprocess.Popen([shutil.which("rerun") or "rerun", "--web-viewer", "--web-viewer-port", str(web),
                               "--port", str(grpc), "--bind", "127.0.0.1", a.rrd],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    profile = tempfile.mkdtemp(prefix="chromium-")
    chrome = subprocess.Popen(["chromium", "--headless=new", "--no-sandbox", "--disable-quic", "--no-first-run",
                               "--disable-background-networking", "--disable-component-update", "--disable-sync",
                               "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                               f"--window-size={W},{H}", f"--user-data-dir={profile}",
                               f"--remote-debugging-port={dbg}", "--remote-allow-origins=*", "about:blank"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_http(f"http://127.0.0.1:{web}/")
        wait_http(f"http://127.0.0.1:{dbg}/json/version")
        tabs = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{dbg}/json").read())
        page = Page(next(t for t in tabs if t.get("type") == "page")["webSocketDebuggerUrl"])
        page.call("Emulation.setDeviceMetricsOverride", width=W, height=H, deviceScaleFactor=1, mobile=False)
        url = f"http://127.0.0.1:{web}/?renderer=webgl&url=rerun%2Bhttp://127.0.0.1:{grpc}/proxy"
        page.call("Page.navigate", url=url)
        time.sleep(a.wait)
        page.shot(out / "overview.png")
        fx, fy = (float(v) for v in a.at.split(","))
        zoomed = 1.0
        for z in sorted(a.zoom):
            while zoomed < z:
                page.wheel(fx * W, fy * H, -480)
                zoomed *= 2.0
                time.sleep(1.0)
            time.sleep(2)
            page.shot(out / f"zoom-{z:g}x.png")
    finally:
        chrome.terminate()
        viewer.terminate()
        shutil.rmtree(profile, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())

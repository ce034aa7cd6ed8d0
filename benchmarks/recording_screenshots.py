"""Look at a recording the way a user does: rerun's viewers, headless, and screenshots.

    python benchmarks/recording_screenshots.py recordings/pile-400.rrd --out shots/ \
        [--viewer native --viewer web] [--theme light --theme dark] [--tries 3] \
        [--wheel 3 --wheel 6 --at 0.3,0.5] [--click 160,985 ...]

`--viewer native` (the default) runs the viewer a user gets from `rerun FILE` on a virtual X display:
Debian's xvfb and mesa-vulkan-drivers (the viewer draws with Vulkan on lavapipe, the CPU; its GL
path lacks a texture format the viewer needs), xdotool for the pointer (apt-get install xvfb
mesa-vulkan-drivers xdotool). The X server runs without its Composite extension: with it, the
viewer's window reads back black. The theme is set the way a user sets it (Settings > Theme), through
the viewer's saved state (which also turns off its toasts about the software rasterizer and the
container), in a home folder of its own for each try so that no layout or setting a try leaves behind
reaches the next. `--viewer web` runs rerun's web viewer in headless Chromium (WebGL
on SwiftShader: the default WebGPU path fails there) with the page's colour scheme set to the theme;
it needs Debian's chromium and websocket-client (pip).

For each viewer and --theme, each of --tries opens the recording in a fresh viewer and measures the
first view: the seconds from starting the viewer until its picture stops changing (the native viewer:
the last change before --still seconds without one, the screen read every few hundredths of a second;
the web viewer: two screenshots 3 s apart the same, so to within 3 s), the viewer or the browser idle
meanwhile; the native tries also say when the window was first drawn and when the picture above the
time panel last changed (the viewer refines the time panel's data-density strip for seconds after the
rest is drawn). The last try then writes
`<viewer>-<theme>-overview.png`; for each --wheel N, moves the pointer to the --at fraction of the
window and zooms in there with ctrl + wheel until N notches have been turned in all
(`<viewer>-<theme>-wheel-<N>.png`); then, for each --click X,Y (pixels, of the window), clicks there
(`<viewer>-<theme>-click-<i>.png`: a chain, the selection panel's toggle at the top right, a tab, a
timeline's name in the time panel). In the web viewer each click comes after a middle click at the
same spot (Page.click): the web viewer picks what lies under a pointer newly at rest only after the
next click there, so a single click on a chain selected nothing in a fresh page, or the view itself. The times (and where the picture changed) are written to
--out as JSON. Every process it starts is stopped (its whole process group) when it ends, also on an error or
ctrl-c.
"""

from __future__ import annotations

import argparse
import base64
import ctypes
import json
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

# the pointer rests on an empty stretch of the top bar between actions: no hover tooltip in the picture
REST = (0.3, 4)
# a viewer (or browser) using less than this share of one core is idle: it draws nothing new then (a
# headless Chromium at rest uses a few per cent; a starved viewer loading on a loaded machine more)
IDLE = 0.10
# web viewer: pointer moves onto a spot before a click there, one every 0.1 s (see Page.click)
HOVER_EVENTS = 10
# the time panel's strip at the bottom of the native window (px), where the viewer keeps refining its
# data-density graph for seconds after everything above it is drawn
TIME_PANEL = 40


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


def start(cmd: list[str], env=None, **kw) -> subprocess.Popen:
    # a process group of its own, so that its children (the viewer's server, Chromium's helpers) go too
    return subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True, **kw
    )


def stop(proc: subprocess.Popen | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    for sig, wait in ((signal.SIGTERM, 5), (signal.SIGKILL, 5)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait)
            return
        except subprocess.TimeoutExpired:
            continue


def rerun_command() -> list[str]:
    # the viewer of the rerun-sdk this Python has (another `rerun` on the PATH can be another version)
    return [sys.executable, "-m", "rerun_cli"]


def cpu_seconds(proc: subprocess.Popen | None) -> float:
    """CPU time the processes of proc's process group (start gives each its own) have used so far."""
    ticks = 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if proc is not None and int(fields[2]) == proc.pid:
            ticks += int(fields[11]) + int(fields[12])
    return ticks / os.sysconf("SC_CLK_TCK")


def rerun_version() -> str:
    said = subprocess.run([*rerun_command(), "--version"], capture_output=True, text=True, check=True).stdout
    return said.split()[1]  # "rerun-cli 0.41.0 [rustc ...]"


class Page:
    """The web viewer in a Chromium tab, driven through its remote debugging protocol."""

    def __init__(self, ws_url: str, browser: subprocess.Popen):
        import websocket

        self.ws = websocket.create_connection(ws_url, timeout=240)
        self.n, self.browser = 0, browser

    def call(self, method: str, **params):
        self.n += 1
        self.ws.send(json.dumps({"id": self.n, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self.n:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def png(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def shot(self, path: Path) -> None:
        path.write_bytes(self.png())
        print(f"wrote {path}", flush=True)

    def settle(self, t0: float, timeout: float, every: float = 3.0) -> float:
        """Seconds from t0 until the first of two screenshots `every` seconds apart that are the same,
        the browser idle between them (a page still loading, starved on a loaded machine, can show the
        same picture twice)."""
        last, at, after, busy = None, t0, cpu_seconds(self.browser), 0.0
        while time.time() - t0 < timeout:
            time.sleep(every)
            # the browser's time between the screenshots, not the time it takes to take them
            shot_at, before = time.time(), cpu_seconds(self.browser)
            now = self.png()
            if now == last:
                busy = (before - after) / (shot_at - at)
                if busy <= IDLE:
                    return at - t0
            last, at, after = now, shot_at, cpu_seconds(self.browser)
        note = f"the same picture, the browser busy ({busy:.0%} of a core)" if busy else "the picture kept changing"
        print(f"  not settled in {timeout:.0f} s: {note}", flush=True)
        return float("nan")

    def after_action(self) -> None:
        self.settle(time.time(), 60, every=2.0)

    def move(self, x: float, y: float) -> None:
        self.call("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)

    def wheel(self, x: float, y: float) -> None:
        # the viewer zooms about the pointer it last saw: move it there first; one notch of 50 px
        self.move(x, y)
        self.call("Input.dispatchMouseEvent", type="mouseWheel", x=x, y=y, deltaX=0, deltaY=-50, modifiers=2)

    def click(self, x: float, y: float) -> None:
        # a view selects what it picked under the pointer. The web viewer's pick of what lies under a
        # pointer that came to rest somewhere new arrives only after the next click there, whatever the
        # hover before it (seconds of pointer moves, to and fro by a pixel, the page focused): a single
        # click selected nothing in a fresh page and the view itself later. So a middle click there
        # first, which selects nothing and presses no button (and pans a view by nothing)
        self._press(x, y, "middle", 4)
        self._press(x, y, "left", 1)

    def _press(self, x: float, y: float, button: str, held: int) -> None:
        for i in range(HOVER_EVENTS, -1, -1):
            # to and fro by a pixel: the page sends no event for a move to where the pointer already is
            self.call("Input.dispatchMouseEvent", type="mouseMoved", x=x + i % 2, y=y, buttons=0, pointerType="mouse")
            time.sleep(0.1)
        for t, buttons in (("mousePressed", held), ("mouseReleased", 0)):
            self.call(
                "Input.dispatchMouseEvent",
                type=t,
                x=x,
                y=y,
                button=button,
                buttons=buttons,
                clickCount=1,
                pointerType="mouse",
            )
            time.sleep(0.2)
        time.sleep(1.5)


class XImage(ctypes.Structure):
    # the head of Xlib's XImage, up to the fields read here
    _fields_ = [
        ("width", ctypes.c_int),
        ("height", ctypes.c_int),
        ("xoffset", ctypes.c_int),
        ("format", ctypes.c_int),
        ("data", ctypes.c_void_p),
        ("byte_order", ctypes.c_int),
        ("bitmap_unit", ctypes.c_int),
        ("bitmap_bit_order", ctypes.c_int),
        ("bitmap_pad", ctypes.c_int),
        ("depth", ctypes.c_int),
        ("bytes_per_line", ctypes.c_int),
        ("bits_per_pixel", ctypes.c_int),
    ]


class Screen:
    """An X display's root window read in this process (XGetImage): a few hundredths of a second a frame,
    where a screenshot program's start alone takes tenths on a loaded machine."""

    def __init__(self, display: str, W: int, H: int):
        x = ctypes.CDLL("libX11.so.6")
        x.XOpenDisplay.restype = ctypes.c_void_p
        x.XOpenDisplay.argtypes = [ctypes.c_char_p]
        x.XDefaultRootWindow.restype = ctypes.c_ulong
        x.XDefaultRootWindow.argtypes = [ctypes.c_void_p]
        x.XGetImage.restype = ctypes.POINTER(XImage)
        x.XGetImage.argtypes = [ctypes.c_void_p, ctypes.c_ulong] + [ctypes.c_int] * 2 + [ctypes.c_uint] * 2
        x.XGetImage.argtypes += [ctypes.c_ulong, ctypes.c_int]
        x.XDestroyImage.argtypes = [ctypes.POINTER(XImage)]
        x.XCloseDisplay.argtypes = [ctypes.c_void_p]
        self.x, self.W, self.H = x, W, H
        self.dpy = x.XOpenDisplay(display.encode())
        if not self.dpy:
            raise RuntimeError(f"cannot open X display {display}")
        self.root = x.XDefaultRootWindow(self.dpy)

    def grab(self) -> tuple[bytes, int]:
        img = self.x.XGetImage(self.dpy, self.root, 0, 0, self.W, self.H, 0xFFFFFFFF, 2)  # ZPixmap
        if not img:
            raise RuntimeError("XGetImage failed")
        try:
            bpl = img.contents.bytes_per_line
            return ctypes.string_at(img.contents.data, bpl * self.H), bpl
        finally:
            self.x.XDestroyImage(img)

    def save(self, path: Path) -> None:
        from PIL import Image

        data, bpl = self.grab()
        Image.frombuffer("RGB", (self.W, self.H), data, "raw", "BGRX", bpl, 1).save(path, optimize=True)
        print(f"wrote {path}", flush=True)

    def changed(self, a: bytes, b: bytes) -> tuple | None:
        """Where two frames differ: the box (x0, y0, x1, y1) in pixels."""
        from PIL import Image, ImageChops

        a_, b_ = (Image.frombuffer("RGBX", (self.W, self.H), f, "raw", "BGRX", 0, 1).convert("RGB") for f in (a, b))
        return ImageChops.difference(a_, b_).getbbox()

    def close(self) -> None:
        self.x.XCloseDisplay(self.dpy)


class Native:
    """The native viewer on a virtual display: the screen read directly, the pointer moved with xdotool."""

    def __init__(self, screen: Screen, display: str):
        self.screen, self.env = screen, {**os.environ, "DISPLAY": display}
        self.blank = self.proc = self.note = self.shown = self.content = None

    def xdotool(self, *args) -> None:
        subprocess.run(["xdotool", *map(str, args)], env=self.env, check=True)

    def frame(self) -> bytes:
        return self.screen.grab()[0]

    def busy(self) -> float:
        return cpu_seconds(self.proc)

    def settle(self, t0: float, timeout: float, still: float, every: float = 0.03) -> float:
        """Seconds from t0 to the last change of the picture before `still` seconds without one in which
        the viewer was idle too (a loading viewer, starved on a loaded machine, can leave its picture
        as it is for seconds); the picture before the viewer's window appears does not count."""
        last, before, changed, ticks, drawn = None, None, t0, self.busy(), t0
        self.shown, self.content, self.note, self.changes = None, None, None, []
        while (now := time.time()) - t0 < timeout:
            f = self.frame()
            if f != last:
                if last is not None:
                    box = self.screen.changed(last, f)
                    if len(self.changes) < 40:  # when and where the first view is drawn
                        self.changes.append((round(now - t0, 2), box))
                    if box[1] < self.screen.H - TIME_PANEL:
                        self.content = now - t0
                last, before, changed, drawn, ticks = f, last, now, now, self.busy()
                if self.shown is None and f != self.blank:
                    self.shown = now - t0
            elif f != self.blank and now - changed >= still:
                used = (self.busy() - ticks) / (now - changed)
                if used <= IDLE:
                    return drawn - t0
                self.note = f"the picture last changed {drawn - t0:.1f} s in; the viewer busy ({used:.0%} of a core)"
                changed, ticks = now, self.busy()
            time.sleep(every)
        if self.note is None and before is not None:
            self.note = f"the picture kept changing, last in the box {self.screen.changed(before, last)}"
        print(f"  not settled in {timeout:.0f} s: {self.note}", flush=True)
        return float("nan")

    def after_action(self) -> None:
        self.settle(time.time(), 60, still=1.5)

    def shot(self, path: Path) -> None:
        self.screen.save(path)

    def move(self, x: float, y: float) -> None:
        self.xdotool("mousemove", round(x), round(y))

    def wheel(self, x: float, y: float) -> None:
        # the viewer reads a frame's events at once: hover first, so that it zooms about the pointer
        self.move(x, y)
        time.sleep(0.3)
        self.xdotool("keydown", "ctrl", "click", 4, "keyup", "ctrl")

    def click(self, x: float, y: float) -> None:
        # a view picks what lies under the pointer a frame or two after it arrives, and a click selects
        # what is picked: hover there, nudge (a new frame), wait, then press and release in separate frames
        self.move(x + 1, y)
        time.sleep(1.0)
        self.move(x, y)
        time.sleep(1.5)
        self.xdotool("mousedown", 1)
        time.sleep(0.2)
        self.xdotool("mouseup", 1)
        # a slow frame can see the release and the pointer's next move at once: the click then lands there
        time.sleep(1.5)


def actions(viewer, a, prefix: str, out: Path, W: int, H: int) -> None:
    """The overview, the zooms and the clicks, each a screenshot once the picture has settled."""
    viewer.shot(out / f"{prefix}-overview.png")
    fx, fy = (float(v) for v in a.at.split(","))
    turned = 0
    for n in sorted(a.wheel):
        while turned < n:
            viewer.wheel(fx * W, fy * H)
            turned += 1
            time.sleep(0.5)
        viewer.move(W * REST[0], REST[1])
        viewer.after_action()
        viewer.shot(out / f"{prefix}-wheel-{n}.png")
    for i, xy in enumerate(a.click):
        x, y = (float(v) for v in xy.split(","))
        viewer.click(x, y)
        viewer.move(W * REST[0], REST[1])
        viewer.after_action()
        viewer.shot(out / f"{prefix}-click-{i + 1}.png")


def xvfb(W: int, H: int) -> tuple[subprocess.Popen, str]:
    """A virtual X display of W x H (its number chosen by the server: no clash with another's)."""
    r, w = os.pipe()
    proc = start(
        ["Xvfb", "-displayfd", str(w), "-screen", "0", f"{W}x{H}x24", "-nolisten", "tcp", "-extension", "Composite"],
        pass_fds=(w,),
    )
    os.close(w)
    with os.fdopen(r) as f:
        number = f.readline().strip()
    if not number:
        stop(proc)
        raise RuntimeError("Xvfb did not start (apt-get install xvfb)")
    return proc, f":{number}"


def native_home(theme: str) -> str:
    """A home folder whose saved viewer state holds only the theme (Settings > Theme in the viewer)."""
    home = tempfile.mkdtemp(prefix="rerun-home-")
    state = Path(home, "data", "rerun")
    state.mkdir(parents=True)
    # the viewer drops a saved state written by another version of it
    saved = {
        "egui": f"(options:(theme_preference:{theme.title()}))",
        "app": "(app_options:(show_notification_toasts:false))",
        "rerun.version": rerun_version(),
    }
    (state / "app.ron").write_text(
        "{\n" + "".join(f"    {json.dumps(k)}: {json.dumps(v)},\n" for k, v in saved.items()) + "}\n"
    )
    run = Path(home, "run")
    run.mkdir(mode=0o700)
    return home


def native_try(a, theme: str, screen: Screen, display: str, last: bool, out: Path, W: int, H: int) -> float:
    viewer = Native(screen, display)
    viewer.move(W * REST[0], REST[1])
    # the empty screen (the previous try's window can take a moment to go)
    deadline = time.time() + 10
    while (blank := viewer.frame()) != blank[:4] * (len(blank) // 4) and time.time() < deadline:
        time.sleep(0.1)
    viewer.blank = blank
    home = native_home(theme)
    env = {
        **viewer.env,
        "HOME": home,
        "XDG_DATA_HOME": f"{home}/data",
        "XDG_CONFIG_HOME": f"{home}/config",
        "XDG_CACHE_HOME": f"{home}/cache",
        "XDG_RUNTIME_DIR": f"{home}/run",
        "WGPU_BACKEND": "vulkan",
        "RERUN_ANALYTICS": "0",
    }
    proc = None
    try:
        t0 = time.time()
        proc = viewer.proc = start([*rerun_command(), "--port", str(free_port()), a.rrd], env)
        took = viewer.settle(t0, a.wait, a.still)
        if viewer.shown is not None:
            print(f"  the viewer's window drawn {viewer.shown:.1f} s after its start", flush=True)
        if viewer.content is not None:
            print(f"  its picture above the time panel last changed {viewer.content:.1f} s after", flush=True)
        a.changes.setdefault(f"native-{theme}", []).append(viewer.changes)
        a.content.setdefault(f"native-{theme}", []).append(viewer.content)
        if proc.poll() is not None:
            raise RuntimeError(f"the native viewer exited ({proc.returncode}): try `rerun {a.rrd}` on the display")
        if last:
            actions(viewer, a, f"native-{theme}", out, W, H)
        return took
    finally:
        stop(proc)
        shutil.rmtree(home, ignore_errors=True)


def said(took: float) -> float:
    print(f"  first view settled after {took:.1f} s (load average {os.getloadavg()[0]:.1f})", flush=True)
    return took


def look_native(a, theme: str, out: Path, W: int, H: int) -> list[float]:
    server, display = xvfb(W, H)
    screen = None
    try:
        screen = Screen(display, W, H)
        return [said(native_try(a, theme, screen, display, i == a.tries - 1, out, W, H)) for i in range(a.tries)]
    finally:
        if screen is not None:
            screen.close()
        stop(server)


def chromium(W: int, H: int, profile: str, dbg: int) -> subprocess.Popen:
    return start(
        [
            "chromium",
            "--headless=new",
            "--no-sandbox",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            f"--window-size={W},{H}",
            f"--user-data-dir={profile}",
            f"--remote-debugging-port={dbg}",
            "--remote-allow-origins=*",
            "about:blank",
        ]
    )


def web_try(a, theme: str, last: bool, out: Path, W: int, H: int) -> float:
    """One theme in a web viewer and a browser of their own."""
    web, grpc, dbg = free_port(), free_port(), free_port()
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    viewer = chrome = None
    profile = tempfile.mkdtemp(prefix="chromium-")
    try:
        cmd = [*rerun_command(), "--web-viewer", "--web-viewer-port", str(web), "--port", str(grpc)]
        viewer = start([*cmd, "--bind", "127.0.0.1", a.rrd], env)
        chrome = chromium(W, H, profile, dbg)
        wait_http(f"http://127.0.0.1:{web}/")
        wait_http(f"http://127.0.0.1:{dbg}/json/version")
        tabs = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{dbg}/json").read())
        page = Page(next(t for t in tabs if t.get("type") == "page")["webSocketDebuggerUrl"], chrome)
        page.call("Emulation.setDeviceMetricsOverride", width=W, height=H, deviceScaleFactor=1, mobile=False)
        page.call("Emulation.setEmulatedMedia", features=[{"name": "prefers-color-scheme", "value": theme}])
        # the page focused, as a user's browser window is (a headless page has none until it is clicked)
        page.call("Emulation.setFocusEmulationEnabled", enabled=True)
        page.move(W * REST[0], REST[1])
        url = f"http://127.0.0.1:{web}/?renderer=webgl&url=rerun%2Bhttp://127.0.0.1:{grpc}/proxy"
        t0 = time.time()
        page.call("Page.navigate", url=url)
        took = page.settle(t0, a.wait)
        if last:
            actions(page, a, f"web-{theme}", out, W, H)
        return took
    finally:
        stop(chrome)
        stop(viewer)
        shutil.rmtree(profile, ignore_errors=True)


def look_web(a, theme: str, out: Path, W: int, H: int) -> list[float]:
    return [said(web_try(a, theme, i == a.tries - 1, out, W, H)) for i in range(a.tries)]


def parse() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rrd")
    ap.add_argument("--out", default="shots")
    ap.add_argument(
        "--viewer", action="append", choices=["native", "web"], default=[], help="repeat for both (default: native)"
    )
    ap.add_argument(
        "--theme",
        action="append",
        choices=["light", "dark"],
        default=[],
        help="the viewer's theme (repeat for both; default: light)",
    )
    ap.add_argument("--tries", type=int, default=1, help="fresh viewers whose first view is timed (shots: the last)")
    ap.add_argument(
        "--wheel",
        type=int,
        action="append",
        default=[],
        help="zoom in by this many wheel notches in all, then a screenshot (repeat for more)",
    )
    ap.add_argument("--at", default="0.3,0.5", help="where to zoom, as fractions of the window (x,y)")
    ap.add_argument("--click", action="append", default=[], help="X,Y in pixels: click there, then a screenshot")
    ap.add_argument("--wait", type=float, default=300.0, help="longest wait for the viewer to load and settle (s)")
    ap.add_argument("--still", type=float, default=3.0, help="native: seconds unchanged that count as settled")
    ap.add_argument("--size", default="1600,1000")
    a = ap.parse_args()
    if not Path(a.rrd).is_file():
        ap.error(f"{a.rrd}: no such recording")
    if a.tries < 1:
        ap.error(f"--tries {a.tries}: at least 1")
    a.changes, a.content = {}, {}
    return a


def main() -> None:
    a = parse()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    W, H = (int(v) for v in a.size.split(","))
    # a plain kill runs the cleanup too (stopping the viewers, the browser and the X server)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    times = {}
    for viewer in a.viewer or ["native"]:
        for theme in a.theme or ["light"]:
            took = (look_native if viewer == "native" else look_web)(a, theme, out, W, H)
            times[f"{viewer}-{theme}"] = took
            print(
                f"{viewer} {theme}: first view settled after "
                + ", ".join("(not within --wait)" if t != t else f"{t:.1f} s" for t in took)
                + (f" (median {statistics.median(took):.1f} s)" if len(took) > 1 else ""),
                flush=True,
            )
    load = os.getloadavg()
    record = {
        "recording": a.rrd,
        "bytes": Path(a.rrd).stat().st_size,
        "load_average": load,
        "first_view_s": times,
        "first_view_above_time_panel_s": a.content,
        "changes (s, box)": a.changes,
    }
    (out / "first-view.json").write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    sys.exit(main())

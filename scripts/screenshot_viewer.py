"""A PNG of the Rerun web viewer showing a recording (docs/recording_n51.png), headless.

Serves RUN.rrd with `rerun --web-viewer` on loopback, opens it in headless Chromium
(software rendering) and waits until the viewer holds the whole recording: it captures the
page every POLL_S seconds (Chrome DevTools protocol, a minimal websocket client) and stops
once the top bar no longer shows the viewer's latency figure (shown while data streams in)
and the picture below it has not changed for STABLE_S seconds: while data arrives, the
time cursor (which follows the latest data), the plots and the map move, and a pause in
the stream alone is not taken for the end, nor is the viewer's welcome page (no recording
shown), which holds still too. Prints the load time (navigation to the
first still capture) and saves the last capture. Needs `chromium` (Debian: apt-get install
chromium) and Pillow (to crop and scale).

    python scripts/screenshot_viewer.py RUN_DIR/run.rrd docs/recording_n51.png --width 1200
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import time
import urllib.parse
import urllib.request
from io import BytesIO
from pathlib import Path
from typing import Any

CHROME_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader", "--hide-scrollbars"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


CDP_TIMEOUT_S = 180.0  # a software-rendered capture on two loaded cores can take a minute


class WebSocket:
    """Just enough of RFC 6455 for CDP: text frames, client masking, no fragmentation out."""

    def __init__(self, url: str) -> None:
        u = urllib.parse.urlparse(url)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=CDP_TIMEOUT_S)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\n"
                           "Upgrade: websocket\r\nConnection: Upgrade\r\n"
                           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
                           ).encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        if b" 101 " not in head.split(b"\r\n")[0]:
            raise RuntimeError(f"websocket handshake failed: {head[:80]!r}")
        self.next_id = 0

    def send(self, obj: dict[str, Any]) -> None:
        data = json.dumps(obj).encode()
        n = len(data)
        head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else
                                bytes([0x80 | 126]) + struct.pack(">H", n) if n < 65536 else
                                bytes([0x80 | 127]) + struct.pack(">Q", n))
        mask = os.urandom(4)
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def _exact(self, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = self.sock.recv(n - len(buf))
            if not chunk:
                raise ConnectionError("websocket closed")
            buf += chunk
        return buf

    def recv(self) -> dict[str, Any]:
        data = b""
        while True:
            b0, b1 = self._exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._exact(8))[0]
            data += self._exact(n)
            if b0 & 0x80:
                return json.loads(data)

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        self.send({"id": self.next_id, "method": method, "params": params})
        while True:
            msg = self.recv()
            if msg.get("id") == self.next_id:
                return msg.get("result", {})


def stop(p: subprocess.Popen, group: bool) -> None:  # type: ignore[type-arg]
    """End a process we started (its own process group, if `group`): TERM, then KILL."""
    def signal_it(sig: int) -> None:
        try:
            os.killpg(p.pid, sig) if group else p.send_signal(sig)
        except ProcessLookupError:
            pass
    signal_it(signal.SIGTERM)
    try:
        p.wait(timeout=10)
    except subprocess.TimeoutExpired:
        signal_it(signal.SIGKILL)
        p.wait()
    if group:  # helpers left behind in the group
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def devtools_tabs(port: int, timeout_s: float = 60.0) -> list[dict[str, Any]]:
    """The browser's tabs, once its DevTools endpoint answers."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return list(json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json",
                                                          timeout=5).read()))
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


POLL_S = 1.0
STABLE_S = 6.0  # the picture must hold this long: the viewer is done loading
TOP_BAR_PX = 40  # the top bar shows a changing latency figure: not compared


def still(png: bytes) -> bytes:
    """The part of a capture that must stop changing: all but the top bar, as raw pixels."""
    from PIL import Image

    im = Image.open(BytesIO(png)).convert("RGB")
    return im.crop((0, TOP_BAR_PX, im.width, im.height)).tobytes()


LATENCY_BOX = (215, 6, 520, 34)  # top bar, right of "Software rasterizer": "99.0 s latency"
# shows there while data still streams in


def streaming(png: bytes) -> bool:
    """Whether the top bar shows the viewer's latency figure (data still arriving)."""
    from PIL import Image

    box = Image.open(BytesIO(png)).convert("L").crop(LATENCY_BOX)
    lo, hi = box.getextrema()  # type: ignore[misc]
    return bool(hi - lo > 60)


TIME_BAR_PX = (6, 34)  # from the bottom: the time panel's bar (play buttons, time slider)


def recording_shown(png: bytes) -> bool:
    """Whether the viewer shows a recording (its time bar, with the dark time slider, at
    the bottom) rather than its welcome page, which holds still too (a recording that
    failed to load, or is not there yet)."""
    from PIL import Image

    im = Image.open(BytesIO(png)).convert("L")
    bar = im.crop((0, im.height - TIME_BAR_PX[1], im.width, im.height - TIME_BAR_PX[0]))
    return sum(bar.histogram()[:100]) > 500  # pixels darker than 100 of 255


def wait_loaded(ws: WebSocket, t0: float, timeout_s: float) -> tuple[bytes, float | None]:
    """(the last capture, seconds from navigation to the first capture of the still run);
    None if the picture never held still within the timeout."""
    last, since = b"", None
    while time.monotonic() - t0 < timeout_s:
        t = time.monotonic()
        png = base64.b64decode(ws.call("Page.captureScreenshot", format="png")["data"])
        key = still(png)
        if streaming(png) or not recording_shown(png):
            last, since = b"", None
        elif key != last:
            last, since = key, t
        elif since is not None and t - since >= STABLE_S:
            return png, since - t0
        time.sleep(max(0.0, POLL_S - (time.monotonic() - t)))
    return png, None


def save(png: bytes, out: Path, width: int | None) -> None:
    from PIL import Image

    im = Image.open(BytesIO(png)).convert("RGB")
    if width and im.width > width:
        im = im.resize((width, round(im.height * width / im.width)), Image.LANCZOS)
    im.quantize(192, method=Image.Quantize.MEDIANCUT).save(out, optimize=True)  # small


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("rrd", type=Path)
    ap.add_argument("png", type=Path)
    ap.add_argument("--timeout", type=float, default=300.0,
                    help="seconds to wait for the viewer to hold the whole recording")
    ap.add_argument("--size", default="1600,1000")
    ap.add_argument("--width", type=int, default=None, help="scale the PNG to this width")
    ap.add_argument("--blueprint", type=Path, default=None,
                    help="a layout to open with it (.rbl, scripts/focus_robot.py)")
    a = ap.parse_args(argv)
    chrome = shutil.which("chromium") or shutil.which("chromium-browser")
    if chrome is None:
        raise SystemExit("screenshot_viewer: chromium is not installed")
    web, grpc, cdp = free_port(), free_port(), free_port()
    files = [str(a.rrd), *([str(a.blueprint)] if a.blueprint else [])]
    viewer = subprocess.Popen(["rerun", "--web-viewer", "--web-viewer-port", str(web),
                               "--port", str(grpc), *files], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, env={**os.environ, "BROWSER": "true"},
                              start_new_session=True)  # `rerun` may be a wrapper: end its group
    with tempfile.TemporaryDirectory() as profile:
        browser = subprocess.Popen([chrome, *CHROME_FLAGS, f"--user-data-dir={profile}",
                                    f"--window-size={a.size}",
                                    f"--remote-debugging-port={cdp}", "about:blank"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                   start_new_session=True)
        ws: WebSocket | None = None
        try:
            tabs = devtools_tabs(cdp)
            ws = WebSocket(next(t for t in tabs if t["type"] == "page")["webSocketDebuggerUrl"])
            proxy = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
            t0 = time.monotonic()
            ws.call("Page.navigate", url=f"http://127.0.0.1:{web}/?url={proxy}")
            time.sleep(2.0)  # the page itself
            png, load_s = wait_loaded(ws, t0, a.timeout)
            save(png, a.png, a.width)
        finally:
            if ws is not None:
                ws.sock.close()
            stop(browser, group=False)  # chromium ends (and reaps) its own helpers
            stop(viewer, group=True)  # `rerun` may be a wrapper around the binary
    print(json.dumps({"png": str(a.png), "kb": a.png.stat().st_size // 1024,
                      "load_s": None if load_s is None else round(load_s, 1)}))
    return 0 if load_s is not None else 1


if __name__ == "__main__":
    raise SystemExit(main())

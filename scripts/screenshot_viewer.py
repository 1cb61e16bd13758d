"""A PNG of the Rerun web viewer showing a recording (docs/recording.png), headless.

Serves RUN.rrd with `rerun --web-viewer` on loopback, opens it in headless Chromium
(software rendering), waits for the viewer to load and the data to stream in, and saves a
screenshot through the Chrome DevTools protocol (a minimal websocket client: stdlib only).
Needs `chromium` (Debian: apt-get install chromium).

    python scripts/screenshot_viewer.py RUN_DIR/run.rrd docs/recording.png [--wait 25]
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


class WebSocket:
    """Just enough of RFC 6455 for CDP: text frames, client masking, no fragmentation out."""

    def __init__(self, url: str) -> None:
        u = urllib.parse.urlparse(url)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=60)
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("rrd", type=Path)
    ap.add_argument("png", type=Path)
    ap.add_argument("--wait", type=float, default=25.0, help="seconds to let the viewer load")
    ap.add_argument("--size", default="1600,1000")
    a = ap.parse_args(argv)
    chrome = shutil.which("chromium") or shutil.which("chromium-browser")
    if chrome is None:
        raise SystemExit("screenshot_viewer: chromium is not installed")
    web, grpc, cdp = free_port(), free_port(), free_port()
    viewer = subprocess.Popen(["rerun", "--web-viewer", "--web-viewer-port", str(web),
                               "--port", str(grpc), str(a.rrd)], stdout=subprocess.DEVNULL,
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
            ws.call("Page.navigate", url=f"http://127.0.0.1:{web}/?url={proxy}")
            time.sleep(a.wait)
            shot = ws.call("Page.captureScreenshot", format="png")
            a.png.write_bytes(base64.b64decode(shot["data"]))
        finally:
            if ws is not None:
                ws.sock.close()
            stop(browser, group=False)  # chromium ends (and reaps) its own helpers
            stop(viewer, group=True)  # `rerun` may be a wrapper around the binary
    print(f"wrote {a.png} ({a.png.stat().st_size // 1024} KB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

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
        self.events: list[dict[str, Any]] = []  # CDP events that came between answers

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
            if "method" in msg:
                self.events.append(msg)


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
PROBES = ("png", "jpeg")  # png: the whole page, lossless (as before); jpeg: the whole page
# at half scale, quality 50, about a fifth of the work for the browser and for us, the
# same end criterion (compared at full size after a nearest-neighbour upscale)


def capture(ws: WebSocket, probe: str, size: tuple[int, int]) -> Any:
    """One capture of the page as a PIL RGB image of the window's size."""
    from PIL import Image

    if probe == "png":
        data = ws.call("Page.captureScreenshot", format="png")["data"]
        return Image.open(BytesIO(base64.b64decode(data))).convert("RGB")
    w, h = size
    data = ws.call("Page.captureScreenshot", format="jpeg", quality=50,
                   clip={"x": 0, "y": 0, "width": w, "height": h, "scale": 0.5})["data"]
    im = Image.open(BytesIO(base64.b64decode(data))).convert("RGB")
    return im.resize((w, h), Image.Resampling.NEAREST)


def still(im: Any) -> bytes:
    """The part of a capture that must stop changing: all but the top bar, as raw pixels."""
    return bytes(im.crop((0, TOP_BAR_PX, im.width, im.height)).tobytes())


LATENCY_BOX = (215, 6, 520, 34)  # top bar, right of "Software rasterizer": "99.0 s latency"
# shows there while data still streams in


def streaming(im: Any) -> bool:
    """Whether the top bar shows the viewer's latency figure (data still arriving)."""
    lo, hi = im.convert("L").crop(LATENCY_BOX).getextrema()
    return bool(hi - lo > 60)


TIME_BAR_PX = (6, 34)  # from the bottom: the time panel's bar (play buttons, time slider)


def recording_shown(im: Any) -> bool:
    """Whether the viewer shows a recording (its time bar, with the dark time slider, at
    the bottom) rather than its welcome page, which holds still too (a recording that
    failed to load, or is not there yet)."""
    g = im.convert("L")
    bar = g.crop((0, g.height - TIME_BAR_PX[1], g.width, g.height - TIME_BAR_PX[0]))
    return sum(bar.histogram()[:100]) > 500  # pixels darker than 100 of 255


def wait_loaded(ws: WebSocket, t0: float, timeout_s: float, probe: str = "png",
                size: tuple[int, int] = (1600, 1000), poll_s: float = POLL_S,
                sample: Any = None) -> tuple[float | None, dict[str, Any]]:
    """(seconds from navigation to the first capture of the still run, or None if the
    picture never held still within the timeout; what the probe saw and cost: when the
    recording was first shown, the number of captures and their mean wall time, and
    `sample()` (CPU seconds) taken at the first capture of the still run)."""
    last, since, shown, n, spent, done = b"", None, None, 0, 0.0, False
    at_since, prev_t, before = None, None, None  # before: the capture preceding `since`
    trace: list[str] = []  # per capture: seconds since navigation and what it showed
    while not done and time.monotonic() - t0 < timeout_s:
        t = time.monotonic()
        im = capture(ws, probe, size)
        key, on = still(im), recording_shown(im)
        n, spent = n + 1, spent + time.monotonic() - t
        trace.append(f"{t - t0:.1f}" + ("" if on else " welcome") +
                     (" latency" if on and streaming(im) else "") +
                     (" changed" if key != last else ""))
        if not on:  # the loading page (dark, before the viewer's canvas) passes for a
            shown = None  # recording's time bar: shown counts from after the last welcome
        elif shown is None:
            shown = t - t0
        if not on or streaming(im):
            last, since = b"", None
        elif key != last:
            last, since, before = key, t, prev_t
            at_since = sample() if sample else None
        elif since is not None and t - since >= STABLE_S:
            done = True
            continue
        prev_t = t
        time.sleep(max(0.0, poll_s - (time.monotonic() - t)))
    if not done:
        since = None
    return (None if since is None else since - t0), {
        "recording_shown_s": None if shown is None else round(shown, 1), "captures": n,
        # the picture became final after the capture before the still run began: the load
        # ended between these two (the probe's resolution)
        "load_after_s": None if not done or before is None else round(before - t0, 1),
        "capture_mean_s": round(spent / n, 2) if n else None, "sample": at_since,
        "trace": trace}


# Timestamps from the page itself (performance.now(), ms since navigation): the wasm
# compile (wasm-bindgen calls WebAssembly.instantiate on the 43 MB module's bytes: the page
# deletes instantiateStreaming, so nothing of it is cached between loads) and the moment
# the viewer shows its canvas (the app runs).
PAGE_PROBE = """
window.__bso = {};
(function () {
  const mark = (k) => { if (!(k in window.__bso)) window.__bso[k] = performance.now(); };
  const instantiate = WebAssembly.instantiate;
  WebAssembly.instantiate = function (src, imports) {
    const big = src && src.byteLength > 1e6;
    if (big) mark("wasm_compile_start");
    const p = instantiate.call(WebAssembly, src, imports);
    if (big) p.then(() => mark("wasm_ready"));
    return p;
  };
  const poll = setInterval(() => {
    const c = document.getElementById("the_canvas_id");
    if (c && c.classList.contains("visible")) { mark("canvas_shown"); clearInterval(poll); }
  }, 50);
})();
"""
PAGE_READ = """JSON.stringify(Object.assign({}, window.__bso,
  ...performance.getEntriesByType("resource").filter(e => e.name.endsWith(".wasm"))
     .map(e => ({wasm_fetched: e.responseEnd, wasm_transfer_bytes: e.transferSize}))))"""


def page_phases(ws: WebSocket) -> dict[str, Any]:
    """The page's own timestamps in seconds since navigation (PAGE_PROBE)."""
    r = ws.call("Runtime.evaluate", expression=PAGE_READ, returnByValue=True)
    marks = json.loads(r.get("result", {}).get("value") or "{}")
    return {k: (v if k.endswith("bytes") else round(v / 1000.0, 2)) for k, v in marks.items()}


def cpu_seconds(roots: dict[str, int]) -> dict[str, float]:
    """CPU seconds (user + system) used so far by each named process and all its
    descendants (Linux /proc; the browser's renderer, GPU and utility processes are
    counted apart by their --type), and by this script itself ("probe"). Processes that
    already ended are not counted."""
    tick = os.sysconf("SC_CLK_TCK")
    procs: dict[int, tuple[int, float, str]] = {}  # pid: (ppid, cpu s, label)
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").split()
        except OSError:
            continue
        f = stat[stat.rindex(")") + 2:].split()
        kind = next((c.decode()[7:] for c in cmd if c.startswith(b"--type=")), "")  # chromium
        # writes its helpers' command lines space-separated
        procs[int(d.name)] = (int(f[1]), (int(f[11]) + int(f[12])) / tick, kind)
    out: dict[str, float] = {}
    for name, root in roots.items():
        for pid, (_, cpu, kind) in procs.items():
            q = pid
            while q > 1 and q != root:
                q = procs.get(q, (1, 0.0, ""))[0]
            if q == root:
                label = f"{name}:{kind}" if kind else name
                out[label] = out.get(label, 0.0) + cpu
    t = os.times()
    out["probe"] = t.user + t.system
    return out


def cpu_delta(a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
    return {k: round(b[k] - a.get(k, 0.0), 1) for k in sorted(b) if b[k] - a.get(k, 0.0) >= 0.05}


def wait_http(port: int, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5).read(1)
            return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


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
    ap.add_argument("--probe", choices=PROBES, default="png",
                    help="how the page is captured while waiting (the PNG saved is always "
                         "a full lossless capture)")
    ap.add_argument("--poll", type=float, default=POLL_S, help="seconds between captures")
    ap.add_argument("--via", choices=("grpc", "http"), default="grpc",
                    help="grpc: `rerun --web-viewer RUN.rrd` (its gRPC server reads the file "
                         "and streams it); http: the browser fetches the file itself over "
                         "plain HTTP (`rerun --web-viewer http://.../run.rrd`, the file served "
                         "from here), as `launcher view --web` does")
    ap.add_argument("--loads", type=int, default=1,
                    help="load the page this many times in the same browser and server: "
                         "the first is cold (a fresh browser profile), the others warm")
    a = ap.parse_args(argv)
    chrome = shutil.which("chromium") or shutil.which("chromium-browser")
    if chrome is None:
        raise SystemExit("screenshot_viewer: chromium is not installed")
    w, h = (int(x) for x in a.size.split(","))
    web, grpc, cdp = free_port(), free_port(), free_port()
    paths = [a.rrd, *([a.blueprint] if a.blueprint else [])]
    files = [str(f) for f in paths]
    t_start = time.monotonic()
    http = None
    if a.via == "http":
        from launcher.webview import serve_files

        http = serve_files(paths)
        files = http.urls
    viewer = subprocess.Popen(["rerun", "--web-viewer", "--web-viewer-port", str(web),
                               "--port", str(grpc), *files], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, env={**os.environ, "BROWSER": "true"},
                              start_new_session=True)  # `rerun` may be a wrapper: end its group
    loads: list[dict[str, Any]] = []
    out: dict[str, Any] = {"png": str(a.png), "probe": a.probe, "poll_s": a.poll,
                           "via": a.via}
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:  # chromium
        # may still write its profile as it ends
        browser = subprocess.Popen([chrome, *CHROME_FLAGS, f"--user-data-dir={profile}",
                                    f"--window-size={a.size}",
                                    f"--remote-debugging-port={cdp}", "about:blank"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                   start_new_session=True)
        ws: WebSocket | None = None
        try:
            tabs = devtools_tabs(cdp)
            out["browser_start_s"] = round(time.monotonic() - t_start, 2)
            wait_http(web)
            out["server_start_s"] = round(time.monotonic() - t_start, 2)  # both began at
            # t_start, in parallel
            ws = WebSocket(next(t for t in tabs if t["type"] == "page")["webSocketDebuggerUrl"])
            ws.call("Page.enable")
            ws.call("Page.addScriptToEvaluateOnNewDocument", source=PAGE_PROBE)
            roots = {"browser": browser.pid, "server": viewer.pid}

            def sample() -> dict[str, float]:
                return cpu_seconds(roots)
            sources = files if http else [f"rerun+http://127.0.0.1:{grpc}/proxy"]
            query = "&".join("url=" + urllib.parse.quote(u, safe="") for u in sources)
            for k in range(a.loads):
                if k:
                    ws.call("Page.navigate", url="about:blank")
                    time.sleep(1.0)
                cpu0 = cpu_seconds(roots)
                t0 = time.monotonic()
                ws.call("Page.navigate", url=f"http://127.0.0.1:{web}/?{query}")
                time.sleep(2.0)  # the page itself
                load_s, seen = wait_loaded(ws, t0, a.timeout, a.probe, (w, h), a.poll,
                                           sample)
                cpu1 = seen.pop("sample") or cpu_seconds(roots)
                loads.append({"load": "cold" if k == 0 else "warm",
                              "load_s": None if load_s is None else round(load_s, 1),
                              **page_phases(ws), **seen,
                              "cpu_s": cpu_delta(cpu0, cpu1)})
            png = base64.b64decode(ws.call("Page.captureScreenshot", format="png")["data"])
            save(png, a.png, a.width)
        finally:
            if ws is not None:
                ws.sock.close()
            stop(browser, group=False)  # chromium ends (and reaps) its own helpers
            stop(viewer, group=True)  # `rerun` may be a wrapper around the binary
            if http is not None:
                http.close()
    load_s = loads[0]["load_s"] if loads else None
    print(json.dumps({**out, "kb": a.png.stat().st_size // 1024, "load_s": load_s,
                      "loads": loads}))
    return 0 if load_s is not None else 1


if __name__ == "__main__":
    raise SystemExit(main())

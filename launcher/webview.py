"""Serve recordings to the Rerun web viewer over plain HTTP (`launcher view --web`).

`rerun --web-viewer RUN.rrd` has its own gRPC server read the file and stream it to the
browser: that server spent 15-19 CPU seconds re-sending a 9.7 MB, 51-robot recording, on a
machine with two cores, beside the browser that decodes the same data (docs/recording.md,
"Load time"). Given an HTTP address of the file instead, the web viewer fetches the file and
decodes it itself, and `rerun --web-viewer URL` serves only the viewer. This module is that
file server: the files named, read-only, each at `/<its name>`, with the CORS header the
viewer (on another port) needs, on loopback by default.
"""

from __future__ import annotations

import threading
from collections.abc import Iterable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any


class FileServer:
    """A background HTTP server for the files given; `urls` in their order; `close()`."""

    def __init__(self, paths: Iterable[Path], host: str = "127.0.0.1", port: int = 0) -> None:
        files = {f"/{Path(p).name}": Path(p) for p in paths}

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 - the http.server protocol
                path = files.get(self.path.split("?", 1)[0])
                if path is None:
                    self.send_error(404, "not served here")
                    return
                try:
                    data = path.read_bytes()
                except OSError as exc:
                    self.send_error(404, str(exc))
                    return
                self.send_response(200)
                self.send_header("Content-Type", "application/octet-stream")
                self.send_header("Content-Length", str(len(data)))
                self.send_header("Access-Control-Allow-Origin", "*")
                self.send_header("Cache-Control", "no-store")  # a rerun overwrites the file
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, *args: Any) -> None:  # quiet
                pass

        self.httpd = ThreadingHTTPServer((host, port), Handler)
        self.httpd.daemon_threads = True
        self.port = int(self.httpd.server_address[1])
        self.urls = [f"http://{host}:{self.port}{name}" for name in files]
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def serve_files(paths: Iterable[Path], host: str = "127.0.0.1", port: int = 0) -> FileServer:
    return FileServer(paths, host, port)

#!/usr/bin/env python3
"""A local HTTP server with byte ranges, counting what it sends: for remote-access tests and benchmarks.

    python tools/range_server.py DIR [--port 8000]       # serves DIR on 127.0.0.1 until Ctrl-C

As a library (``tests/test_remote.py``, ``benchmarks/distributed_speed.py``)::

    with RangeServer(folder) as server:
        url = server.url("worm.ssk")
        ...
        server.log          # one (method, path, first byte, end byte, body bytes sent) per request
        server.body_bytes   # body bytes sent in all

It answers ``HEAD`` (Content-Length, Accept-Ranges: bytes) and ``GET`` with one range
``Range: bytes=a-b`` (206 with Content-Range), ``bytes=a-`` and ``bytes=-n`` (the last n bytes),
or without a Range header (200, the whole file); a range that starts past the end is 416.
Several ranges in one header are refused (416): the readers here never send them. Only
127.0.0.1; one thread per connection. ``RangeServer(root, ranges=False)`` plays a server
without range support.
"""
from __future__ import annotations

import argparse
import os
import re
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

_RANGE = re.compile(r"bytes=(\d*)-(\d*)$")


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"            # keep-alive, as real servers and aiohttp use it
    disable_nagle_algorithm = True           # headers and body go out at once (no 40 ms delayed-ACK stall)

    def log_message(self, format, *args):    # quiet
        pass

    def _file(self) -> Path | None:
        rel = unquote(urlsplit(self.path).path).lstrip("/")
        p = (self.server.root / rel).resolve()
        if self.server.root not in p.parents or not p.is_file():
            self.send_error(HTTPStatus.NOT_FOUND)
            return None
        return p

    def do_HEAD(self):
        p = self._file()
        if p is None:
            return
        size = p.stat().st_size
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Length", str(size))
        self.send_header("Accept-Ranges", "bytes")
        self.send_header("Content-Type", "application/octet-stream")
        self.end_headers()
        self.server.record("HEAD", self.path, 0, 0, 0)

    def do_GET(self):
        p = self._file()
        if p is None:
            return
        size = p.stat().st_size
        header = self.headers.get("Range") if self.server.ranges else None
        start, end, status = 0, size, HTTPStatus.OK
        if header is not None:
            m = _RANGE.match(header.strip())
            if m is None or (not m.group(1) and not m.group(2)):
                return self._unsatisfiable(size)
            if m.group(1):
                start = int(m.group(1))
                end = min(size, int(m.group(2)) + 1) if m.group(2) else size
            else:
                start, end = max(0, size - int(m.group(2))), size
            if start >= size or end <= start:
                return self._unsatisfiable(size)
            status = HTTPStatus.PARTIAL_CONTENT
        with open(p, "rb") as fh:
            fh.seek(start)
            body = fh.read(end - start)
        self.send_response(status)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Accept-Ranges", "bytes")
        self.send_header("Content-Type", "application/octet-stream")
        if status == HTTPStatus.PARTIAL_CONTENT:
            self.send_header("Content-Range", f"bytes {start}-{end - 1}/{size}")
        self.end_headers()
        self.wfile.write(body)
        self.server.record("GET", self.path, start, end, len(body))

    def _unsatisfiable(self, size: int):
        self.send_response(HTTPStatus.REQUESTED_RANGE_NOT_SATISFIABLE)
        self.send_header("Content-Range", f"bytes */{size}")
        self.send_header("Content-Length", "0")
        self.end_headers()
        self.server.record("GET", self.path, 0, 0, 0)


class _Server(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, root: Path, port: int, ranges: bool):
        super().__init__(("127.0.0.1", port), _Handler)
        self.root = Path(root).resolve()
        self.ranges = ranges
        self.log: list[tuple[str, str, int, int, int]] = []
        self._lock = threading.Lock()

    def record(self, *entry):
        with self._lock:
            self.log.append(entry)


class RangeServer:
    """Serve ``root`` on 127.0.0.1 (a free port unless ``port``) in a background thread.
    ``ranges=False`` ignores Range headers (a server without range support: always the whole file)."""

    def __init__(self, root, port: int = 0, ranges: bool = True):
        self._server = _Server(Path(root), port, ranges)
        self._thread = None

    @property
    def port(self) -> int:
        return self._server.server_address[1]

    def url(self, name: str) -> str:
        return f"http://127.0.0.1:{self.port}/{name}"

    @property
    def log(self) -> list:
        return list(self._server.log)

    @property
    def body_bytes(self) -> int:
        return sum(entry[4] for entry in self._server.log)

    def reset(self) -> None:
        with self._server._lock:
            self._server.log.clear()

    def start(self) -> "RangeServer":
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        if self._thread is not None:
            self._thread.join()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("root", metavar="DIR")
    ap.add_argument("--port", type=int, default=8000)
    args = ap.parse_args(argv)
    server = RangeServer(args.root, args.port).start()
    print(f"serving {os.path.abspath(args.root)} at http://127.0.0.1:{server.port}/ (Ctrl-C stops)")
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``hwangmod annotate ui``: the labelling page and its JSON API on a local HTTP server (standard library).

Routes (every answer is JSON except the page, its static files and the photos):

* ``GET /`` and ``GET /static/<file>``: the page (``hwangmod/annotate/static/``: plain HTML, CSS, JS);
* ``GET /api/config``: camera (width, height, K, dist), split, models (obj_id, class, diameter mm);
* ``GET /api/images``: the photos with their status (unlabelled, labelled, skipped);
* ``GET /api/image/<name>``: the photo's file; ``GET /api/labels/<name>``: its saved label;
* ``GET /api/model/<obj_id>?yaw=&pitch=&zoom=&size=``: a render of the model (PNG data URL) and its camera;
* ``POST /api/solve`` / ``POST /api/save``: ``{"image", "instances": [{"obj_id", "pairs": [{"model": [x, y, z]
  mm, "pixel": [u, v] px}]}]}`` -> poses, errors and overlays / the scene_id and im_id written;
* ``POST /api/pick``: ``{"obj_id", "view", "pixel"}`` -> the model point under a pixel of a view;
* ``POST /api/skip``: ``{"image", "skipped": true|false}``.

Bad input answers 400 ``{"error": "one line"}``; a path outside the served folders (or an unknown
name) 404. The server never stops on a request: any other failure answers 500 with its line. It listens
on 127.0.0.1:8765 by default and opens no browser.
"""

from __future__ import annotations

import json
import mimetypes
import sys
import traceback
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qsl, unquote, urlsplit

from hwangmod.annotate.session import LabelSession, NotFound
from hwangmod.core.errors import HwangmodError

STATIC = Path(__file__).with_name("static")
MAX_BODY = 4 * 1024 * 1024  # bytes
DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765


class BadRequest(HwangmodError):
    """A body or query the API cannot read (HTTP 400)."""


def static_files() -> dict[str, Path]:
    """The page's files by name (only these are served under /static/)."""
    return {p.name: p for p in STATIC.iterdir() if p.is_file() and not p.name.startswith(".")}


class Handler(BaseHTTPRequestHandler):
    """Routes requests to the server's :class:`LabelSession`; see the module docstring."""

    server_version = "hwangmod-annotate-ui"
    protocol_version = "HTTP/1.1"

    @property
    def session(self) -> LabelSession:
        return self.server.session

    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        if getattr(self.server, "verbose", False):
            super().log_message(format, *args)

    # -------------------------------------------------------------- answers

    def _send(self, code: int, body: bytes, ctype: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, code: int, obj) -> None:
        self._send(code, json.dumps(obj).encode("utf-8"), "application/json")

    def _file(self, path: Path) -> None:
        ctype = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
        self._send(200, path.read_bytes(), ctype)

    def _dispatch(self, fn) -> None:
        try:
            fn()
        except NotFound as err:
            self._json(404, {"error": str(err)})
        except HwangmodError as err:
            self._json(400, {"error": str(err)})
        except (BrokenPipeError, ConnectionResetError):
            pass
        except Exception as err:  # the server outlives any request
            print(f"hwangmod annotate ui: {self.command} {self.path}: {type(err).__name__}: {err}", file=sys.stderr)
            if getattr(self.server, "verbose", False):
                traceback.print_exc()
            self._json(500, {"error": f"internal error: {type(err).__name__}: {err}"})

    # -------------------------------------------------------------- routes

    def do_GET(self):
        self._dispatch(self._get)

    def do_HEAD(self):
        self._dispatch(self._get)

    def do_POST(self):
        self._dispatch(self._post)

    def _route(self):
        u = urlsplit(self.path)
        parts = u.path.split("/")
        return [unquote(p) for p in parts[1:]], dict(parse_qsl(u.query))

    def _get(self):
        parts, query = self._route()
        s = self.session
        files = static_files()
        if parts == [""] or parts == ["index.html"]:
            return self._file(files["index.html"])
        if len(parts) == 2 and parts[0] == "static":
            if parts[1] not in files:
                raise NotFound(f"no static file {parts[1]!r}")
            return self._file(files[parts[1]])
        if len(parts) == 2 and parts[0] == "api":
            if parts[1] == "config":
                return self._json(200, s.config())
            if parts[1] == "images":
                return self._json(200, s.images())
        if len(parts) == 3 and parts[0] == "api":
            if parts[1] == "image":
                return self._file(s.image_path(parts[2]))
            if parts[1] == "labels":
                return self._json(200, s.labels(parts[2]))
            if parts[1] == "model":
                return self._json(200, s.model_view(parts[2], query))
        raise NotFound(f"no such path {self.path!r}")

    def _body(self):
        n = self.headers.get("Content-Length")
        try:
            n = int(n)
        except (TypeError, ValueError):
            self.close_connection = True  # the body, if any, was not read
            raise BadRequest("the request needs a Content-Length") from None
        if n < 0 or n > MAX_BODY:
            self.close_connection = True
            raise BadRequest(f"the body must be 0..{MAX_BODY} bytes, got {n}")
        raw = self.rfile.read(n)
        try:
            return json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise BadRequest(f"the body is not valid JSON: {exc}") from None

    def _post(self):
        parts, _ = self._route()
        routes = {"solve": self.session.solve, "save": self.session.save, "pick": self.session.pick,
                  "skip": self.session.set_skipped}
        if len(parts) == 2 and parts[0] == "api" and parts[1] in routes:
            body = self._body()
            return self._json(200, routes[parts[1]](body))
        self._body_drain()
        raise NotFound(f"no such path {self.path!r}")

    def _body_drain(self):
        try:
            n = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            n = 0
        if 0 < n <= MAX_BODY:
            self.rfile.read(n)
        else:
            self.close_connection = True


class UIServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, session: LabelSession, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, verbose=False):
        self.session, self.verbose = session, verbose
        try:
            super().__init__((host, port), Handler)
        except OSError as exc:
            raise HwangmodError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{'[' + host + ']' if ':' in host else host}:{port}/"

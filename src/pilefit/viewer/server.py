"""A small local HTTP server for the WebGL viewer, bound to ``127.0.0.1`` only.

Routes (GET only):

``/``, ``/index.html``, ``/viewer.js``, ``/common.glsl``, ``/render.glsl``, ``/params.glsl``
    the static assets of :mod:`pilefit.viewer`;
``/api/manifest.json``
    ``{"width": W, "height": H, "states": [...], "radius": 15.0, "layout": ...}``;
``/api/states.bin``
    little-endian float32, shape ``(3, 8, H, W, 4)``: plane 0 = ``kd.rgb, sigma.x``,
    plane 1 = ``ks.rgb, sigma.y``, plane 2 = ``basis.xyzw``, states in
    :data:`pilefit.states.STATES` order, rows top to bottom.

``/favicon.ico`` is 204 (no content); everything else is 404. The server never writes files.
"""

from __future__ import annotations

import json
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np

from ..brush import DEFAULT_RADIUS, load_states, stack_states
from ..states import STATES

__all__ = ["HOST", "ASSETS", "pack_states", "make_server", "start_background", "serve"]

#: The only interface the viewer listens on.
HOST = "127.0.0.1"

#: Static files served from this package directory, with their content types.
ASSETS = {
    "index.html": "text/html; charset=utf-8",
    "viewer.js": "text/javascript; charset=utf-8",
    "common.glsl": "text/plain; charset=utf-8",
    "render.glsl": "text/plain; charset=utf-8",
    "params.glsl": "text/plain; charset=utf-8",
}

_HERE = Path(__file__).resolve().parent


def pack_states(states):
    """Pack eight params dicts into the ``(3, 8, H, W, 4)`` float32 layout of ``/api/states.bin``."""
    st = stack_states(states)
    a = np.concatenate([st["kd"], st["sigma"][..., :1]], -1)
    b = np.concatenate([st["ks"], st["sigma"][..., 1:]], -1)
    packed = np.stack([a, b, st["basis"]]).astype("<f4")
    if not np.all(np.isfinite(packed)):
        raise ValueError("state textures contain NaN or Inf; the viewer cannot show them")
    return np.ascontiguousarray(packed)


def _handler(manifest, blob):
    class Handler(BaseHTTPRequestHandler):
        server_version = "pilefit-viewer"

        def log_message(self, fmt, *args):  # quiet: the CLI prints the URL once
            pass

        def _send(self, status, body, ctype):
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self):  # noqa: N802 (http.server API)
            path = self.path.split("?", 1)[0]
            name = path.lstrip("/") or "index.html"
            if name == "api/manifest.json":
                return self._send(HTTPStatus.OK, manifest, "application/json")
            if name == "api/states.bin":
                return self._send(HTTPStatus.OK, blob, "application/octet-stream")
            if name == "favicon.ico":  # browsers ask for it; answer "no content" instead of 404
                return self._send(HTTPStatus.NO_CONTENT, b"", "image/x-icon")
            if name in ASSETS:
                return self._send(HTTPStatus.OK, (_HERE / name).read_bytes(), ASSETS[name])
            return self._send(HTTPStatus.NOT_FOUND, b"not found", "text/plain")

    return Handler


def make_server(source, port=0):
    """Create (not start) the viewer's server.

    Parameters
    ----------
    source : path, list of paths, or list of eight params dicts
        A results directory / eight textures (as :func:`pilefit.brush.load_states`), or the
        parameter sets themselves.
    port : int
        TCP port on 127.0.0.1; 0 picks a free one.

    Returns
    -------
    server : ThreadingHTTPServer; ``url`` : str.
    """
    if isinstance(source, (str, Path)):
        source = [source]
    if all(isinstance(s, dict) for s in source):
        states = list(source)
    else:
        states, _ = load_states(source)
    blob = pack_states(states).tobytes()
    H, W = states[0]["kd"].shape[:2]
    manifest = json.dumps({"width": int(W), "height": int(H), "states": list(STATES),
                           "radius": DEFAULT_RADIUS,
                           "layout": "float32 (3, 8, H, W, 4): [kd, sigma.x], [ks, sigma.y], basis"}).encode()
    if not (isinstance(port, int) and 0 <= port < 65536):
        raise ValueError(f"port must be 0-65535, got {port!r}")
    server = ThreadingHTTPServer((HOST, port), _handler(manifest, blob))
    server.daemon_threads = True
    return server, f"http://{HOST}:{server.server_address[1]}/"


def start_background(source, port=0):
    """Start the server in a daemon thread; returns ``(server, url)``. Stop with ``server.shutdown()``."""
    server, url = make_server(source, port)
    threading.Thread(target=server.serve_forever, name="pilefit-viewer", daemon=True).start()
    return server, url


def serve(source, port=8000):
    """Serve until interrupted (Ctrl-C); prints the URL."""
    server, url = make_server(source, port)
    print(f"pilefit viewer at {url} (Ctrl-C to stop)", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()

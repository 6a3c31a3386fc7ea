"""A small local HTTP server for the WebGL viewer, bound to ``127.0.0.1`` only.

Routes (GET and HEAD only):

``/``, ``/index.html``, ``/viewer.js``, ``/*.glsl``
    the static assets of :mod:`pilefit.viewer`;
``/api/manifest.json``
    ``{"width": W, "height": H, "states": [...], "radius": 15.0, "layout": ..., "objects": {...},
    "sky": {"dirs": [[x, y, z], ...], "weights": [[r, g, b], ...]}, "terms": bool,
    "maskingMu0": ..., "multiscatterMax": ..., "lobe2Exponent": ...}`` (the constants
    ``MASKING_MU0``, ``MULTISCATTER_MAX``, ``LOBE2_EXPONENT`` of :mod:`pilefit.terms`);
``/api/states.bin``
    little-endian float32, shape ``(3, 8, H, W, 4)``: plane 0 = ``kd.rgb, sigma.x``,
    plane 1 = ``ks.rgb, sigma.y``, plane 2 = ``basis.xyzw``, states in
    :data:`pilefit.states.STATES` order, rows top to bottom;
``/api/terms.bin``
    only when a state has a light-transport channel (manifest ``"terms": true``):
    little-endian float32, shape ``(8, H, W, 3)``: ``masking`` (s), ``multiscatter`` (m),
    ``lobe2`` (w) of :mod:`pilefit.terms`, 0 where a state lacks a channel (:func:`pack_terms`);
``/api/mesh/<object>.bin``
    the meshes of :mod:`.scene` (:func:`.scene.pack_mesh`).

``/favicon.ico`` is 204 (no content); everything else is 404. The server never writes files.

Hardening (local tool, but a web page in the same browser can reach it): a request whose
``Host`` header is not ``127.0.0.1:PORT`` or ``localhost:PORT`` gets 403, so a DNS-rebinding
page cannot read the textures; an idle or half-sent connection is closed after ``timeout``
seconds; at most ``max_threads`` connections are served at once (more are closed at once).
"""

from __future__ import annotations

import json
import sys
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np

from ..brush import DEFAULT_RADIUS, load_states, stack_states
from ..states import STATES
from ..terms import LOBE2_EXPONENT, MASKING_MU0, MULTISCATTER_MAX, TERM_NAMES, terms_of
from . import scene

__all__ = ["HOST", "ASSETS", "pack_states", "pack_terms", "make_server", "start_background", "serve",
           "DEFAULT_TIMEOUT", "DEFAULT_MAX_THREADS"]

#: The only interface the viewer listens on.
HOST = "127.0.0.1"

#: Seconds an idle or half-sent connection may stay open.
DEFAULT_TIMEOUT = 10.0

#: Connections served at the same time (one thread each).
DEFAULT_MAX_THREADS = 32

#: Static files served from this package directory, with their content types.
ASSETS = {
    "index.html": "text/html; charset=utf-8",
    "viewer.js": "text/javascript; charset=utf-8",
    "common.glsl": "text/plain; charset=utf-8",
    "render.glsl": "text/plain; charset=utf-8",
    "params.glsl": "text/plain; charset=utf-8",
    "scene.glsl": "text/plain; charset=utf-8",
    "post.glsl": "text/plain; charset=utf-8",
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


def pack_terms(states):
    """Pack the light-transport terms of eight params dicts for ``/api/terms.bin``.

    Parameters
    ----------
    states : list of eight params dicts, ``kd`` (H, W, 3)

    Returns
    -------
    ndarray (8, H, W, 3) float32 or None
        Per state and texel ``masking`` s in [0, 1], ``multiscatter`` m in [0, MULTISCATTER_MAX]
        and ``lobe2`` w in [0, 1] (the order of :data:`pilefit.terms.TERM_NAMES`, clipped by
        :func:`pilefit.terms.terms_of`; 0 where a state lacks the channel); None when no state has
        any of them (plain eq. 5: the viewer skips the terms).

    Raises ValueError when a channel covers other texels than ``kd`` or holds NaN.
    """
    per = [terms_of(s) for s in states]
    if all(t is None for t in per):
        return None
    H, W = np.asarray(states[0]["kd"]).shape[:2]
    names = " / ".join(TERM_NAMES)
    out = np.zeros((len(states), H, W, len(TERM_NAMES)), "<f4")
    for k, t in enumerate(per):
        if t is None:  # this state has none of the channels: all terms 0
            continue
        if t[0].shape != (H, W):
            raise ValueError(f"state {k}: {names} cover {t[0].shape} texels, kd {(H, W)}")
        for c, v in enumerate(t):  # (s, m, w)
            out[k, ..., c] = v
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{names} channels contain NaN; the viewer cannot show them")
    return np.ascontiguousarray(out)


class _Server(ThreadingHTTPServer):
    """ThreadingHTTPServer with a bound on concurrent connections and a per-socket timeout."""

    daemon_threads = True
    block_on_close = False

    def __init__(self, addr, handler, max_threads, timeout):
        self._slots = threading.BoundedSemaphore(int(max_threads))
        self.conn_timeout = float(timeout)
        super().__init__(addr, handler)

    def process_request(self, request, client_address):
        if not self._slots.acquire(blocking=False):  # too many connections: drop this one
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except Exception:
            self._slots.release()
            raise

    def handle_error(self, request, client_address):
        if isinstance(sys.exc_info()[1], (ConnectionError, TimeoutError)):
            return  # the browser or a prober hung up: nothing to report
        super().handle_error(request, client_address)

    def process_request_thread(self, request, client_address):
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()


def _handler(files, allowed_hosts, timeout):
    class Handler(BaseHTTPRequestHandler):
        server_version = "pilefit-viewer"

        def setup(self):
            self.timeout = timeout  # StreamRequestHandler: socket timeout for every read/write
            super().setup()

        def log_message(self, fmt, *args):  # quiet: the CLI prints the URL once
            pass

        def _send(self, status, body, ctype, head=False):
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.end_headers()
            if not head:
                self.wfile.write(body)

        def _route(self, head):
            host = (self.headers.get("Host") or "").strip().lower()
            if host not in allowed_hosts:  # DNS rebinding: a foreign name pointing at 127.0.0.1
                return self._send(HTTPStatus.FORBIDDEN, b"forbidden host", "text/plain", head)
            name = self.path.split("?", 1)[0].lstrip("/") or "index.html"
            if name == "favicon.ico":  # browsers ask for it; answer "no content" instead of 404
                return self._send(HTTPStatus.NO_CONTENT, b"", "image/x-icon", head)
            if name in files:
                body, ctype = files[name]
                return self._send(HTTPStatus.OK, body() if callable(body) else body, ctype, head)
            return self._send(HTTPStatus.NOT_FOUND, b"not found", "text/plain", head)

        def do_GET(self):  # noqa: N802 (http.server API)
            self._route(False)

        def do_HEAD(self):  # noqa: N802
            self._route(True)

    return Handler


def _meshes(mesh_path):
    """The viewer's meshes: name -> (blob, description)."""
    out = {"plane": scene.pack_mesh(scene.plane_mesh()), "cloth": scene.pack_mesh(scene.cloth_mesh())}
    if mesh_path is not None:
        m = scene.read_obj(mesh_path)
        blob, desc = scene.pack_mesh(m)
        # physical size: the mesh's largest side is 10 cm (it is scaled to [-1, 1]^3)
        desc["extent_cm"] = [float(e) * 5.0 for e in m["extent"]]
        desc["name"] = Path(mesh_path).name
        out["mesh"] = (blob, desc)
    return out


def make_server(source, port=0, *, dataset=None, mesh=None, timeout=DEFAULT_TIMEOUT,
                max_threads=DEFAULT_MAX_THREADS):
    """Create (not start) the viewer's server.

    Parameters
    ----------
    source : path, list of paths, or list of eight params dicts
        A results folder / ``svbrdf/`` folder / eight textures (as :func:`pilefit.brush.load_states`,
        ``dataset`` picks one dataset of a pipeline ``results/`` folder), or the parameter sets.
    port : int
        TCP port on 127.0.0.1; 0 picks a free one.
    mesh : path, optional
        A Wavefront OBJ with texture coordinates, shown as the object "mesh" (:func:`.scene.read_obj`).
    timeout : float
        Seconds an idle or half-sent connection may stay open.
    max_threads : int
        Connections served at once; further ones are closed immediately.

    Returns
    -------
    server : ThreadingHTTPServer; ``url`` : str.
    """
    if not (isinstance(port, int) and 0 <= port < 65536):
        raise ValueError(f"port must be 0-65535, got {port!r}")
    if not (timeout > 0 and int(max_threads) >= 1):
        raise ValueError(f"timeout must be > 0 and max_threads >= 1, got {timeout!r}, {max_threads!r}")
    if isinstance(source, (str, Path)):
        source = [source]
    if all(isinstance(s, dict) for s in source):
        states = list(source)
    else:
        states, _ = load_states(source, dataset)
    blob = pack_states(states).tobytes()
    terms = pack_terms(states)
    H, W = states[0]["kd"].shape[:2]
    meshes = _meshes(mesh)
    objects = {name: dict(info) for name, info in scene.OBJECTS.items()}
    for name, (_, desc) in meshes.items():
        objects.setdefault(name, {"kind": "mesh", "extent_cm": desc.get("extent_cm")})
        objects[name].update(desc)
    dirs, weights = scene.sky_samples()
    manifest = json.dumps({"width": int(W), "height": int(H), "states": list(STATES),
                           "radius": DEFAULT_RADIUS, "objects": objects, "maxField": scene.MAX_FIELD,
                           "sky": {"dirs": dirs.tolist(), "weights": weights.tolist()},
                           "layout": "float32 (3, 8, H, W, 4): [kd, sigma.x], [ks, sigma.y], basis",
                           "terms": terms is not None, "maskingMu0": MASKING_MU0,
                           "multiscatterMax": MULTISCATTER_MAX, "lobe2Exponent": LOBE2_EXPONENT}).encode()
    files = {name: ((lambda n=name: (_HERE / n).read_bytes()), ctype) for name, ctype in ASSETS.items()}
    files["api/manifest.json"] = (manifest, "application/json")
    files["api/states.bin"] = (blob, "application/octet-stream")
    if terms is not None:
        files["api/terms.bin"] = (terms.tobytes(), "application/octet-stream")
    for name, (mblob, _) in meshes.items():
        files[f"api/mesh/{name}.bin"] = (mblob, "application/octet-stream")
    server = _Server((HOST, port), None, max_threads, timeout)
    bound = server.server_address[1]
    server.RequestHandlerClass = _handler(files, {f"{HOST}:{bound}", f"localhost:{bound}"}, float(timeout))
    return server, f"http://{HOST}:{bound}/"


def start_background(source, port=0, **kwargs):
    """Start the server in a daemon thread; returns ``(server, url)``. Stop with ``server.shutdown()``."""
    server, url = make_server(source, port, **kwargs)
    threading.Thread(target=server.serve_forever, name="pilefit-viewer", daemon=True).start()
    return server, url


def serve(source, port=8000, **kwargs):
    """Serve until interrupted (Ctrl-C); prints the URL."""
    server, url = make_server(source, port, **kwargs)
    print(f"pilefit viewer at {url} (Ctrl-C to stop)", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()

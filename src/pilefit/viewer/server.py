"""A small local HTTP server for the WebGL viewer, bound to ``127.0.0.1`` only.

Routes (GET and HEAD only):

``/``, ``/index.html``, ``/viewer.js``, ``/*.glsl``
    the static assets of :mod:`pilefit.viewer`;
``/api/manifest.json``
    ``{"width": W, "height": H, "states": [...], "measured": [...], "radius": 15.0, "layout": ..., "objects": {...},
    "sky": {"dirs": [[x, y, z], ...], "weights": [[r, g, b], ...]}, "terms": bool,
    "maskingMu0": ..., "multiscatterMax": ..., "lobe2Exponent": ..., "invalid": {state: count}}`` (the constants
    ``MASKING_MU0``, ``MULTISCATTER_MAX``, ``LOBE2_EXPONENT`` of :mod:`pilefit.terms`);
    ``measured`` names the states the textures hold (a folder may hold fewer than eight: the
    others are blended from them, :func:`fill_states`, and ``states.bin`` still has eight);
``/api/states.bin``
    little-endian float32, shape ``(3, 8, H, W, 4)``: plane 0 = ``kd.rgb, sigma.x``,
    plane 1 = ``ks.rgb, sigma.y``, plane 2 = ``basis.xyzw``, states in
    :data:`pilefit.states.STATES` order, rows top to bottom;
``/api/terms.bin``
    only when a state has a light-transport channel (manifest ``"terms": true``):
    little-endian float32, shape ``(8, H, W, 3)``: ``masking`` (s), ``multiscatter`` (m),
    ``lobe2`` (w) of :mod:`pilefit.terms`, 0 where a state lacks a channel (:func:`pack_terms`);
``/api/valid.bin``
    uint8, shape ``(8, H, W)``: 1 where a state's texel is valid, 0 where the fit marked it
    invalid (``valid = 0``; a blended state's texel is valid where both of its sources are;
    :func:`pack_valid`); the manifest's ``"invalid"`` counts them per measured state. The viewer's
    texture filter leaves the invalid texels out of its averages;
``/api/mesh/<object>.bin``
    the meshes of :mod:`.scene` (:func:`.scene.pack_mesh`).

``/favicon.ico`` is 204 (no content); everything else is 404. The server never writes files.

Hardening (local tool, but a web page in the same browser can reach it): a request whose
``Host`` header is not ``127.0.0.1:PORT`` or ``localhost:PORT`` gets 403, so a DNS-rebinding
page cannot read the textures. A connection must deliver its whole request (request line and
headers) within ``timeout`` seconds of being accepted, however it trickles in (a deadline per
request, not per read), and is closed after ``idle_timeout`` seconds without a byte. At most
``max_threads`` connections are served at once; when all are taken, the connection that has
been sending its request the longest (an idle or trickling one: a real request arrives in
milliseconds) is closed to make room for the new one, so idle connections cannot starve real
requests.
"""

from __future__ import annotations

import errno
import json
import socket
import sys
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np

from ..brush import DEFAULT_RADIUS, load_some_states, stack_states
from ..model import interpolate_params
from ..params import valid_texels
from ..states import STATES
from ..terms import LOBE2_EXPONENT, MASKING_MU0, MULTISCATTER_MAX, TERM_NAMES, terms_of
from . import scene

__all__ = ["HOST", "ASSETS", "pack_states", "pack_terms", "fill_states", "make_server", "start_background", "serve",
           "DEFAULT_TIMEOUT", "DEFAULT_IDLE_TIMEOUT", "DEFAULT_MAX_THREADS", "ViewerError"]

#: The only interface the viewer listens on.
HOST = "127.0.0.1"

#: Seconds a connection has to deliver its request (the deadline), and per write of a response.
DEFAULT_TIMEOUT = 10.0

#: Seconds a connection may stay silent while it sends its request.
DEFAULT_IDLE_TIMEOUT = 2.0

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
    "lod.glsl": "text/plain; charset=utf-8",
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


def pack_valid(states):
    """The validity of eight params dicts for ``/api/valid.bin``: uint8 (8, H, W), 1 valid, 0 not
    (:func:`pilefit.params.valid_texels`). The viewer's texture filter leaves out the texels marked 0."""
    return np.ascontiguousarray(np.stack([valid_texels(p) for p in states]).astype(np.uint8))


def fill_states(states):
    """Eight params dicts from a list of eight with None for the states not measured.

    A missing state is blended from the nearest measured states before and after it in the
    cyclic order of :data:`pilefit.states.STATES` (45 degrees apart), at its angular position
    between them (:func:`pilefit.model.interpolate_params`; the light-transport channels of
    :mod:`pilefit.terms` linearly where both have them); with one measured state, every state is
    that one. Returns ``(filled, measured)``: the eight dicts and the names of the measured states.
    """
    n = len(STATES)
    have = [k for k in range(n) if states[k] is not None]
    if not have:
        raise ValueError("no state textures")
    out = list(states)
    for k in range(n):
        if states[k] is not None:
            continue
        back = next(d for d in range(1, n + 1) if states[(k - d) % n] is not None)
        fwd = next(d for d in range(1, n + 1) if states[(k + d) % n] is not None)
        a, b = states[(k - back) % n], states[(k + fwd) % n]
        if a is b:  # one measured state: every state is that one
            out[k] = dict(a)
            continue
        t = back / (back + fwd)
        p = interpolate_params(a, b, np.full(np.asarray(a["kd"]).shape[:2], t))
        for key in ("masking", "multiscatter", "lobe2"):
            if key in a and key in b:
                p[key] = (1 - t) * np.asarray(a[key], np.float64) + t * np.asarray(b[key], np.float64)
        if "valid" in a or "valid" in b:  # a blended texel is valid where both of its sources are
            p["valid"] = (valid_texels(a) & valid_texels(b)).astype(np.float32)
        out[k] = p
    return out, [STATES[k] for k in have]


class ViewerError(ValueError):
    """The viewer cannot start (names the port or file and the problem)."""


class _Server(ThreadingHTTPServer):
    """ThreadingHTTPServer with a bound on concurrent connections and a deadline per request.

    Connections still receiving their request are kept in ``_receiving`` (socket -> time
    accepted); :meth:`service_actions` closes those past the deadline, and a new connection
    that finds every slot taken closes the oldest of them (:meth:`_evict`).
    """

    daemon_threads = True
    block_on_close = False
    request_queue_size = 128  # the listen backlog: a burst of connections is accepted, not left to retry SYN

    def __init__(self, addr, handler, max_threads, timeout):
        self._slots = threading.BoundedSemaphore(int(max_threads))
        self.conn_timeout = float(timeout)
        self._receiving = {}
        self._lock = threading.Lock()
        super().__init__(addr, handler)

    def serve_forever(self, poll_interval=None):
        """Serve; the deadlines are checked every ``poll_interval`` s (default: a quarter of the timeout)."""
        if poll_interval is None:
            poll_interval = min(0.5, self.conn_timeout / 4)
        super().serve_forever(poll_interval)

    def _close(self, request):
        """Cut a connection from another thread: its handler's next read returns end of file."""
        try:
            request.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass

    def received(self, request):
        """The handler of ``request`` has its whole request: the deadline no longer applies."""
        with self._lock:
            self._receiving.pop(request, None)

    def service_actions(self):
        """Close the connections that have not delivered their request within the deadline."""
        now = time.monotonic()
        with self._lock:
            late = [r for r, t in self._receiving.items() if now - t > self.conn_timeout]
            for r in late:
                del self._receiving[r]
        for r in late:
            self._close(r)

    def _evict(self):
        """Close the connection that has been sending its request the longest; False if there is none."""
        with self._lock:
            if not self._receiving:
                return False
            oldest = min(self._receiving, key=self._receiving.get)
            del self._receiving[oldest]
        self._close(oldest)
        return True

    def process_request(self, request, client_address):
        if not self._slots.acquire(blocking=False):  # every slot taken: make room, or drop this one
            if not (self._evict() and self._slots.acquire(timeout=1.0)):
                self.shutdown_request(request)
                return
        with self._lock:
            self._receiving[request] = time.monotonic()
        try:
            super().process_request(request, client_address)
        except Exception:
            self.received(request)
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
            self.received(request)
            self._slots.release()


def _handler(files, allowed_hosts, timeout, idle_timeout):
    class Handler(BaseHTTPRequestHandler):
        server_version = "pilefit-viewer"

        def setup(self):
            self.timeout = idle_timeout  # StreamRequestHandler: socket timeout while the request arrives
            super().setup()

        def parse_request(self):
            ok = super().parse_request()  # reads the headers: the request is in
            self.server.received(self.connection)
            self.connection.settimeout(timeout)  # per write of the response
            return ok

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
                max_threads=DEFAULT_MAX_THREADS, idle_timeout=DEFAULT_IDLE_TIMEOUT):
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
        Seconds a connection has from being accepted to the end of its request headers (a
        deadline, however slowly the bytes arrive); also the timeout of each write.
    max_threads : int
        Connections served at once; when all are taken, the one that has been sending its
        request the longest is closed for a new one (else the new one is closed).
    idle_timeout : float
        Seconds a connection may stay silent while it sends its request (capped by ``timeout``).

    Returns
    -------
    server : ThreadingHTTPServer; ``url`` : str.
    """
    if not (isinstance(port, int) and 0 <= port < 65536):
        raise ValueError(f"port must be 0-65535, got {port!r}")
    if not (timeout > 0 and idle_timeout > 0 and int(max_threads) >= 1):
        raise ValueError(f"timeout and idle_timeout must be > 0 and max_threads >= 1, got {timeout!r}, "
                         f"{idle_timeout!r}, {max_threads!r}")
    if isinstance(source, (str, Path)):
        source = [source]
    if all(isinstance(s, dict) or s is None for s in source):
        states = list(source)
        if len(states) != len(STATES):
            raise ValueError(f"expected {len(STATES)} parameter sets (None for a state not measured), got {len(states)}")
    else:
        states, _ = load_some_states(source, dataset)
    states, measured = fill_states(states)
    blob = pack_states(states).tobytes()
    terms = pack_terms(states)
    valid = pack_valid(states)
    H, W = states[0]["kd"].shape[:2]
    meshes = _meshes(mesh)
    objects = {name: dict(info) for name, info in scene.OBJECTS.items()}
    for name, (_, desc) in meshes.items():
        objects.setdefault(name, {"kind": "mesh", "extent_cm": desc.get("extent_cm")})
        objects[name].update(desc)
    dirs, weights = scene.sky_samples()
    manifest = json.dumps({"width": int(W), "height": int(H), "states": list(STATES), "measured": measured,
                           "radius": DEFAULT_RADIUS, "objects": objects, "maxField": scene.MAX_FIELD,
                           "sky": {"dirs": dirs.tolist(), "weights": weights.tolist()},
                           "layout": "float32 (3, 8, H, W, 4): [kd, sigma.x], [ks, sigma.y], basis",
                           "terms": terms is not None, "maskingMu0": MASKING_MU0,
                           "invalid": {STATES[k]: int((valid[k] == 0).sum()) for k in range(len(STATES))
                                       if STATES[k] in measured},
                           "multiscatterMax": MULTISCATTER_MAX, "lobe2Exponent": LOBE2_EXPONENT}).encode()
    files = {name: ((lambda n=name: (_HERE / n).read_bytes()), ctype) for name, ctype in ASSETS.items()}
    files["api/manifest.json"] = (manifest, "application/json")
    files["api/states.bin"] = (blob, "application/octet-stream")
    files["api/valid.bin"] = (valid.tobytes(), "application/octet-stream")
    if terms is not None:
        files["api/terms.bin"] = (terms.tobytes(), "application/octet-stream")
    for name, (mblob, _) in meshes.items():
        files[f"api/mesh/{name}.bin"] = (mblob, "application/octet-stream")
    server = _listen(port, max_threads, timeout)
    bound = server.server_address[1]
    server.RequestHandlerClass = _handler(files, {f"{HOST}:{bound}", f"localhost:{bound}"}, float(timeout),
                                          min(float(idle_timeout), float(timeout)))
    return server, f"http://{HOST}:{bound}/"


def _listen(port, max_threads, timeout):
    """The server bound to ``HOST:port``; ViewerError with a hint when the port is taken."""
    try:
        return _Server((HOST, port), None, max_threads, timeout)
    except OSError as exc:
        what = ("the port is already in use" if exc.errno == errno.EADDRINUSE
                else f"cannot listen ({exc.strerror or exc})")
        raise ViewerError(f"{HOST}:{port}: {what}; give another --port, or --port 0 for any free "
                          "port") from None


def start_background(source, port=0, **kwargs):
    """Start the server in a daemon thread; returns ``(server, url)``. Stop with ``server.shutdown()``."""
    server, url = make_server(source, port, **kwargs)
    threading.Thread(target=server.serve_forever, name="pilefit-viewer", daemon=True).start()
    return server, url


def serve(source, port=8000, **kwargs):
    """Serve until interrupted; prints the URL. Ctrl-C closes the server and raises
    KeyboardInterrupt on (the command line reports it, exit status 130)."""
    server, url = make_server(source, port, **kwargs)
    print(f"pilefit viewer at {url} (Ctrl-C to stop)", flush=True)
    try:
        server.serve_forever()
    finally:
        server.server_close()

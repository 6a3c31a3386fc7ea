"""The viewer's HTTP server (pilefit.viewer.server, no browser): routes, the packed states and
terms, localhost only, bounded threads."""

import json
import socket
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from pilefit import brush
from pilefit.states import STATES
from pilefit.textures import read_texture
from pilefit.viewer import scene


def _request(port, host, path="/api/manifest.json"):
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(f"GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n".encode())
        data = b""
        while True:
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
    return int(data.split(b" ", 2)[1]), data


def test_server_routes_and_localhost_only(textures):
    from pilefit.viewer.server import make_server, start_background

    server, url = start_background(textures)
    try:
        assert server.server_address[0] == "127.0.0.1"
        man = json.loads(urllib.request.urlopen(url + "api/manifest.json", timeout=10).read())
        assert (man["width"], man["height"], man["states"]) == (64, 48, list(STATES))
        blob = np.frombuffer(urllib.request.urlopen(url + "api/states.bin", timeout=10).read(), "<f4")
        packed = blob.reshape(3, 8, 48, 64, 4)
        ref = read_texture(textures / "bottom_left.exr")
        np.testing.assert_array_equal(packed[2, 1], ref["basis"])
        np.testing.assert_array_equal(packed[0, 1, ..., 3], ref["sigma"][..., 0])
        dirs, weights = scene.sky_samples()
        np.testing.assert_allclose(man["sky"]["dirs"], dirs)
        for bad in ("../server.py", "server.py", "nope", "api/mesh/mesh.bin"):
            with pytest.raises(urllib.error.HTTPError):
                urllib.request.urlopen(url + bad, timeout=10)
    finally:
        server.shutdown()
        server.server_close()
    with pytest.raises(ValueError, match="no such results directory"):
        make_server(textures / "nope")


def test_server_sends_the_terms_only_when_present(textures, terms_textures):
    """/api/terms.bin: (8, H, W, 3) float32 s, m, w of the states (0 for a state or channel
    without them), only for textures with a channel; the manifest says which, with the constants
    of pilefit.terms."""
    from pilefit import terms
    from pilefit.viewer.server import pack_terms, start_background

    # the EXR set with masking and multiscatter only; in memory a set with the second lobe too
    rng = np.random.default_rng(14)
    lobe2_states = [dict(p, multiscatter=rng.uniform(0, 1, (48, 64)), lobe2=rng.uniform(0, 1, (48, 64)))
                    for p in brush.demo_states((48, 64), seed=11)]
    k = STATES.index("center_right")
    for src, has in ((textures, False), (terms_textures, True), (lobe2_states, True)):
        server, url = start_background(src)
        try:
            man = json.loads(urllib.request.urlopen(url + "api/manifest.json", timeout=10).read())
            assert man["terms"] is has
            assert (man["maskingMu0"], man["multiscatterMax"], man["lobe2Exponent"]) == (
                terms.MASKING_MU0, terms.MULTISCATTER_MAX, terms.LOBE2_EXPONENT)
            if not has:
                with pytest.raises(urllib.error.HTTPError):
                    urllib.request.urlopen(url + "api/terms.bin", timeout=10)
                continue
            blob = np.frombuffer(urllib.request.urlopen(url + "api/terms.bin", timeout=10).read(), "<f4")
            tm = blob.reshape(8, 48, 64, 3)[k]
            ref = read_texture(src / "center_right.exr") if isinstance(src, Path) else src[k]
            for c, name in enumerate(("masking", "multiscatter", "lobe2")):
                want = np.asarray(ref.get(name, 0.0), np.float32)  # EXR: float32 already; dicts: rounded once
                np.testing.assert_array_equal(tm[..., c], np.broadcast_to(want, (48, 64)), err_msg=name)
        finally:
            server.shutdown()
            server.server_close()
    states = brush.demo_states((3, 4))
    assert pack_terms(states) is None
    states[2] = dict(states[2], multiscatter=np.full((3, 4), 0.5))  # one state, one channel
    tm = pack_terms(states)
    assert tm.shape == (8, 3, 4, 3) and tm[2, ..., 1].min() == 0.5 and np.count_nonzero(tm) == 12
    states[5] = dict(states[5], lobe2=np.full((3, 4), 1.5))  # the second lobe alone, clipped to [0, 1]
    tm = pack_terms(states)
    assert np.all(tm[5, ..., 2] == 1.0) and np.count_nonzero(tm[..., 2]) == 12 and np.count_nonzero(tm) == 24
    assert pack_terms([dict(states[0], lobe2=np.full((3, 4), 0.25))] + states[1:])[0, 0, 0].tolist() == [0, 0, 0.25]
    states[2]["multiscatter"][0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        pack_terms(states)


def test_server_refuses_foreign_host_headers(textures):
    """DNS rebinding: only Host 127.0.0.1:PORT and localhost:PORT are answered."""
    from pilefit.viewer.server import start_background

    server, _ = start_background(textures)
    port = server.server_address[1]
    try:
        for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"LOCALHOST:{port}"):
            status, body = _request(port, host)
            assert status == 200 and b'"states"' in body, host
        for host in ("evil.example", f"evil.example:{port}", "127.0.0.1", f"127.0.0.1:{port + 1}", ""):
            status, body = _request(port, host)
            assert status == 403 and b'"states"' not in body, host
        status, body = _request(port, "evil.example", "/api/states.bin")
        assert status == 403 and len(body) < 1000
    finally:
        server.shutdown()
        server.server_close()


def test_server_bounds_threads_and_times_out_idle_connections(textures):
    """300 half-sent requests hold at most max_threads threads, and are closed after the timeout."""
    from pilefit.viewer.server import start_background

    server, _ = start_background(textures, timeout=0.5, max_threads=8)
    port = server.server_address[1]
    base = threading.active_count()
    socks = []
    try:
        for _ in range(300):
            s = socket.create_connection(("127.0.0.1", port), timeout=10)
            s.sendall(b"GET /api/manifest.json HTTP/1.1\r\nHo")  # never finished
            socks.append(s)
        time.sleep(0.3)
        assert threading.active_count() <= base + 8
        time.sleep(1.5)  # past the timeout: the held connections are closed by the server
        assert threading.active_count() <= base + 8
        closed = 0
        for s in socks[:8]:
            s.settimeout(5)
            try:
                closed += s.recv(100) == b""
            except ConnectionResetError:
                closed += 1
        assert closed == 8
        for s in socks:
            s.close()
        t0 = time.time()
        while threading.active_count() > base and time.time() - t0 < 5:
            time.sleep(0.05)
        status, _ = _request(port, f"127.0.0.1:{port}")  # still serving
        assert status == 200
    finally:
        for s in socks:
            s.close()
        server.shutdown()
        server.server_close()

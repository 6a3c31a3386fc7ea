"""`pilefit view` on the results folder `make run` writes (no browser)."""

import json
import subprocess
import sys
import time
import urllib.error
import urllib.request

import pytest

from pilefit import brush
from pilefit.cli import main
from pilefit.states import STATES
from pilefit.textures import write_texture


def _fake_results(root, datasets=("synthetic",)):
    for ds in datasets:
        d = root / ds / "svbrdf"
        d.mkdir(parents=True)
        for s, p in zip(STATES, brush.demo_states((8, 12), seed=3)):
            write_texture(d / f"{s}.exr", p)
    return root


def test_view_accepts_the_results_folder(tmp_path):
    """`pilefit view results` on the folder layout `make run` writes: served over HTTP (CLI, subprocess)."""
    res = _fake_results(tmp_path / "results")
    proc = subprocess.Popen([sys.executable, "-m", "pilefit.cli", "view", str(res), "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        t0 = time.time()
        while "http://" not in line and time.time() - t0 < 60:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                pytest.fail(f"pilefit view exited: {proc.stderr.read()}")
        url = line[line.index("http://"):].split()[0]
        man = json.loads(urllib.request.urlopen(url + "api/manifest.json", timeout=10).read())
        assert (man["width"], man["height"], man["states"]) == (12, 8, list(STATES))
        assert set(man["objects"]) == {"plane", "sphere", "cloth"}
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_view_results_folder_errors(tmp_path, capsys):
    res = _fake_results(tmp_path / "results", ("a", "b"))
    assert main(["view", str(res), "--port", "0", "--dataset", "nope"]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "a, b" in err and err.count("\n") == 1
    assert main(["view", str(res), "--port", "0"]) == 2
    assert "--dataset" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "missing"), "--port", "0"]) == 2
    assert "no such results directory" in capsys.readouterr().err
    from pilefit.viewer.server import make_server

    server, _ = make_server(res, dataset="b")
    server.server_close()

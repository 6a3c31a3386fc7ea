"""The numba cache folder follows the compiled sources (no stale kernels after an edit)."""

import os
import subprocess
import sys

from pilefit._numba_cache import cache_root, configure, source_key


def _tree(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "core.py").write_text("from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x + 1\n")
    (pkg / "calls.py").write_text("import numba\nfrom .core import f\n")
    (pkg / "plain.py").write_text("X = 1\n")
    return pkg


def test_key_changes_with_compiled_sources_only(tmp_path):
    pkg = _tree(tmp_path)
    k0 = source_key(pkg)
    assert len(k0) == 16 and k0 == source_key(pkg)
    (pkg / "plain.py").write_text("X = 2\n")  # no numba in it: the cache stays valid
    assert source_key(pkg) == k0
    (pkg / "core.py").write_text((pkg / "core.py").read_text().replace("x + 1", "x + 2"))
    k1 = source_key(pkg)
    assert k1 != k0  # the callee changed: callers in calls.py must recompile
    os.utime(pkg / "core.py", (0, 0))  # a touch without a change keeps the key
    assert source_key(pkg) == k1


def test_configure_respects_the_user_and_sets_numba(tmp_path, monkeypatch):
    pkg = _tree(tmp_path)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert configure(pkg) is None and os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "mine")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    import numba

    before = numba.config.CACHE_DIR
    try:
        folder = configure(pkg)
        assert folder == cache_root() / source_key(pkg) and folder.is_dir()
        assert os.environ["NUMBA_CACHE_DIR"] == str(folder) and numba.config.CACHE_DIR == str(folder)
    finally:
        numba.config.CACHE_DIR = before


def test_importing_pilefit_points_numba_at_the_keyed_folder(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = "import pilefit, numba, os; print(numba.config.CACHE_DIR); print(os.environ['NUMBA_CACHE_DIR'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    a, b = out.stdout.split()
    assert a == b and a.startswith(str(tmp_path / "pilefit" / "numba"))

"""The numba kernels compiled once per test run, before the tests (the ``numba_kernels`` session
fixture of ``conftest.py``).

Every kernel of pilefit is compiled with ``cache=True`` into the cache folder of
:mod:`pilefit._numba_cache`, which every process of the run shares (the xdist workers, the
``pilefit`` commands and the Snakemake jobs the tests start). In a fresh clone that cache is
empty, and each process that needs a kernel before another one has written it compiles it
itself: a ``pilefit fit`` of 4 x 4 texels is ~90 s of CPU cold against ~3 s warm, the terms
fit ~65 s more, and the two workers and the pipeline's parallel jobs used to compile the same
kernels side by side. Here the commands the tests use most run once on tiny inputs, in two
chains side by side (one per core of ``make test``), which fills the cache; every later process
loads the kernels from it.

A stamp beside the cache records a warm-up done for the current sources (their paths,
modification times and sizes: numba's own validity check), so a second run skips it at no cost.
``PILEFIT_TEST_WARM=0`` skips it altogether.
"""

from __future__ import annotations

import fcntl
import hashlib
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args):
    return [sys.executable, "-m", "pilefit.cli", *map(str, args)]


def _script(code, *args):
    return [sys.executable, "-c", code, *map(str, args)]


def chains(work):
    """The warm-up commands in two chains (each chain runs in order, the chains side by side)."""
    from pilefit.states import STATES

    fit_dir, other_dir = work / "fit", work / "other"
    btf = fit_dir / "top_left.btf"
    tex = other_dir / "tex.exr"
    states = other_dir / "states"
    strokes = other_dir / "strokes.json"
    write_inputs = (
        "import json, sys; from pathlib import Path; from pilefit import brush; "
        "from pilefit.states import STATES; from pilefit.textures import write_texture; "
        "d = Path(sys.argv[1]); (d / 'states').mkdir(parents=True, exist_ok=True); "
        "ps = brush.demo_states((6, 5), seed=2); write_texture(d / 'tex.exr', ps[0]); "
        "[write_texture(d / 'states' / f'{s}.exr', p) for s, p in zip(STATES, ps)]; "
        "(d / 'strokes.json').write_text(json.dumps({'initial_state': 0, 'radius': 2, "
        "'strokes': [{'points': [[1, 1], [4, 3]]}]}))")
    fit = [
        _cli("synth", fit_dir, "--width", 4, "--height", 4, "--states", "top_left"),
        _cli("fit", btf, "-o", fit_dir / "balanced.exr", "--quiet"),
        _cli("fit", btf, "-o", fit_dir / "fast.exr", "--quiet", "--preset", "fast"),
        _cli("fit", btf, "-o", fit_dir / "nlopt.exr", "--quiet", "--preset", "fast", "--set", "solver=nlopt:LD_LBFGS"),
    ]
    other = [
        _script(write_inputs, other_dir),
        _cli("render", tex, "-o", other_dir / "render.png", "--size", 16),
        _cli("brush", *(states / f"{s}.exr" for s in STATES), "--strokes", strokes, "-o", other_dir / "brushed.exr"),
        _cli("synth", other_dir / "data", "--width", 4, "--height", 4, "--states", "center_left"),
        _cli("register", other_dir / "data" / "center_left.btf", "-o", other_dir / "height.exr"),
        _cli("export", tex, "--to", "gltf", "-o", other_dir / "tex.glb", "--quiet"),
        # last: by then the plain fit's kernels, which the terms fit calls too, are in the cache
        _cli("fit", other_dir / "data" / "center_left.btf", "-o", other_dir / "terms.exr", "--quiet",
             "--set", "terms=all"),
    ]
    return [fit, other]


def source_stamp():
    """Key of the compiled sources as numba checks them (path, mtime, size of each ``.py`` file
    that imports numba) and of the interpreter; it names the stamp of a finished warm-up."""
    import pilefit
    from pilefit._numba_cache import _IMPORTS_NUMBA

    h = hashlib.sha256(sys.executable.encode())
    for p in sorted(Path(pilefit.__file__).parent.rglob("*.py")):  # the sources imported, wherever they are
        data = p.read_bytes()
        if _IMPORTS_NUMBA.search(data):
            st = p.stat()
            h.update(f"{p}\0{st.st_mtime_ns}\0{st.st_size}\0".encode())
    return h.hexdigest()[:16]


def _run_chain(cmds, log):
    """The chain's commands started one after the other (a generator of Popen objects)."""
    for cmd in cmds:
        yield subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)


def warm(work, cache_dir):
    """Fill ``cache_dir`` (numba's cache of this run) unless a warm-up for these sources is
    recorded there; under a lock, so that of several workers one runs it and the others wait
    and then find the stamp. Returns ``(wall seconds, CPU seconds of the commands, ran)``."""
    cache_dir = Path(cache_dir)
    stamp = cache_dir / f".tests-warm-{source_stamp()}"
    t0 = time.perf_counter()
    with open(cache_dir / ".tests-warm.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if stamp.exists():
            return time.perf_counter() - t0, 0.0, False
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        work.mkdir(parents=True, exist_ok=True)
        failed = []
        with open(work / "warm.log", "w") as log:
            runs = [_run_chain(c, log) for c in chains(work)]
            current = [next(r, None) for r in runs]
            while any(p is not None for p in current):
                for i, p in enumerate(current):
                    if p is not None and p.poll() is not None:
                        if p.returncode != 0:
                            failed.append(" ".join(map(str, p.args)))
                        current[i] = next(runs[i], None)
                time.sleep(0.05)
            if failed:  # left to the tests that run these commands, which say why; no stamp: tried again
                print("numba warm-up: failed (see the tests):", *failed, sep="\n  ", file=log)
        if not failed:
            stamp.touch()
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime
        return time.perf_counter() - t0, cpu, True

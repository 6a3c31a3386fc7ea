"""What a `pilefit fit` costs per preset, and how much of it is fixed per process.

    python benchmarks/bench_presets.py --btf FILE.btf [--repeat 3]

Runs ``pilefit fit FILE --preset P -o tmp.exr --raw --quiet`` for the ``fast`` and ``balanced``
presets, alternating, ``--repeat`` times each (warm numba cache: one untimed run of each first),
a fit of a 4 x 4 region and the floor of any such process (Python, NumPy, numba and one
cached kernel called once); prints the shortest wall time of each and the ratio fast /
balanced. Then, in one process, splits a fit's time into the imports, the first call (loading
the compiled kernels, the interpolation set-up: the fixed part) and a second call of the same
fit (the work itself).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_SPLIT = r"""
import sys, time
t0 = time.perf_counter()
from pilefit.btf import read_btf
from pilefit.fit import fit_btf, resolve_options
t1 = time.perf_counter()
btf = read_btf(sys.argv[1]); opts = resolve_options(sys.argv[2])
fit_btf(btf, opts, tile=32)
t2 = time.perf_counter()
fit_btf(btf, opts, tile=32)
t3 = time.perf_counter()
print(f"{t1 - t0:.2f} {t2 - t1:.2f} {t3 - t2:.2f}")
"""


#: The floor of any process that fits: Python, NumPy, numba and one cached pilefit kernel called
#: once (numba's first call of a cached kernel builds its CPU target and imports scipy.linalg).
_FLOOR = r"""
import numpy as np
from pilefit.reduce import texel_sums
texel_sums(np.ones((2, 3)))
"""


def _wall(argv):
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--btf", required=True)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    exe = [sys.executable, "-m", "pilefit.cli", "fit", args.btf, "--raw", "--quiet"]
    with tempfile.TemporaryDirectory() as d:
        out = ["-o", str(Path(d) / "o.exr")]
        runs = {"fast": exe + ["--preset", "fast"] + out, "balanced": exe + ["--preset", "balanced"] + out,
                "fast, 4 x 4 texels": exe + ["--preset", "fast", "--region", "0", "0", "4", "4"] + out}
        for cmd in runs.values():  # warm the numba cache
            _wall(cmd)
        runs["floor: python, numpy, numba, one cached kernel"] = [sys.executable, "-c", _FLOOR]
        _wall(runs["floor: python, numpy, numba, one cached kernel"])
        best = {k: min(_wall(cmd) for _ in range(1)) for k, cmd in runs.items()}
        for _ in range(args.repeat - 1):  # alternating, so drifting load hits all alike
            for k, cmd in runs.items():
                best[k] = min(best[k], _wall(cmd))
    for k, t in best.items():
        name = k if k.startswith("floor") else f"pilefit fit --preset {k}"
        print(f"{name}: {t:.2f} s wall (shortest of {args.repeat})")
    print(f"fast / balanced: {best['fast'] / best['balanced']:.3f}")
    print("one process: imports, first fit (kernels loaded, set-up), second fit (s)")
    for preset in ("fast", "balanced"):
        r = subprocess.run([sys.executable, "-c", _SPLIT, args.btf, preset], check=True, capture_output=True, text=True)
        imp, first, second = (float(x) for x in r.stdout.split())
        print(f"  {preset:9s} imports {imp:.2f}, first fit {first:.2f}, second fit {second:.2f}"
              f" (fixed part of the first: {first - second:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

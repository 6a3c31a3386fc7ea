"""Are fits the same for every tile size and thread count, and how far apart on another CPU?

    python benchmarks/reproducible.py --btf FILE.btf [--preset balanced] [--tiles 5 8 24]

Fits the BTF with :func:`pilefit.fit.fit_btf` in separate processes (numba's cache keeps the
machine code of each CPU target apart):

* on this machine, for every tile size of ``--tiles`` and for 1 and 2 numba threads (and
  ``OPENBLAS_NUM_THREADS`` 1 and 2): every output channel must be the same bit for bit;
* on a simulated other CPU: numba's ``generic`` target (SSE2, no AVX or FMA), OpenBLAS's
  ``Prescott`` kernels (``OPENBLAS_CORETYPE``) and NumPy without its AVX2 / AVX-512 / FMA
  loops (``NPY_DISABLE_CPU_FEATURES``). Results are not promised to be the same bit for bit
  there; the script prints how far apart they are, per channel, as the largest difference
  in units of the float32 texture (ULPs) and the share of texels that differ at all.

Prints one line per run and exits 1 if a promised equality fails.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_WORKER = r"""
import json, sys
import numpy as np
from pilefit.btf import read_btf
from pilefit.fit import fit_btf, resolve_options
btf = read_btf(sys.argv[1]); preset, tile, threads, out = sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
opts = resolve_options(preset, {"threads": threads})
params, _ = fit_btf(btf, opts, tile=tile)
np.savez(out, **{k: np.asarray(v, np.float32) for k, v in params.items()})
"""

#: What a CPU without AVX looks like to numba, OpenBLAS and NumPy.
OTHER_CPU = {"NUMBA_CPU_NAME": "generic", "NUMBA_CPU_FEATURES": "", "OPENBLAS_CORETYPE": "Prescott",
             "NPY_DISABLE_CPU_FEATURES": "AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL "
                                         "AVX512_SPR AVX2 FMA3 F16C AVX"}


def _fit(btf, preset, tile, threads, env, folder, name):
    out = Path(folder) / f"{name}.npz"
    run_env = dict(os.environ, **env)
    subprocess.run([sys.executable, "-c", _WORKER, str(btf), preset, str(tile), str(threads), str(out)],
                   env=run_env, check=True)
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def _ulps(a, b):
    """Largest distance between two float32 arrays in units in the last place (NaN == NaN)."""
    a, b = np.asarray(a, np.float32).ravel(), np.asarray(b, np.float32).ravel()
    both = np.isnan(a) & np.isnan(b)
    ia = a.view(np.int32).astype(np.int64)
    ib = b.view(np.int32).astype(np.int64)
    ia = np.where(ia < 0, -(ia & 0x7FFFFFFF), ia)  # a monotone integer line through +-0
    ib = np.where(ib < 0, -(ib & 0x7FFFFFFF), ib)
    d = np.where(both, 0, np.abs(ia - ib))
    fin = np.isfinite(a) & np.isfinite(b)
    absd = float(np.abs(a[fin].astype(np.float64) - b[fin]).max(initial=0.0))
    return int(d.max(initial=0)), float(np.mean(d > 0)) if d.size else 0.0, absd


def compare(a, b):
    """``{channel: (max ULPs, share of values that differ, max |a - b|)}`` over the channels both have."""
    return {k: _ulps(a[k], b[k]) for k in sorted(set(a) & set(b))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--btf", required=True)
    ap.add_argument("--preset", default="balanced")
    ap.add_argument("--tiles", type=int, nargs="+", default=[5, 8, 24])
    args = ap.parse_args(argv)
    failed = False
    with tempfile.TemporaryDirectory() as folder:
        ref = _fit(args.btf, args.preset, args.tiles[-1], 1, {"OPENBLAS_NUM_THREADS": "1"}, folder, "ref")
        runs = [(f"tile {t}, 1 thread", t, 1, {"OPENBLAS_NUM_THREADS": "1"}) for t in args.tiles[:-1]]
        runs += [(f"tile {t}, 2 threads, OPENBLAS_NUM_THREADS=2", t, 2, {"OPENBLAS_NUM_THREADS": "2"})
                 for t in args.tiles]
        for name, tile, threads, env in runs:
            diff = compare(_fit(args.btf, args.preset, tile, threads, env, folder, "run"), ref)
            bad = {k: v[:2] for k, v in diff.items() if v[0]}
            failed |= bool(bad)
            print(f"{name}: {'bit for bit' if not bad else 'DIFFERS ' + json.dumps(bad)}", flush=True)
        other = compare(_fit(args.btf, args.preset, args.tiles[-1], 1, OTHER_CPU, folder, "other"), ref)
        print("simulated other CPU (numba generic, OpenBLAS Prescott, NumPy without AVX): the largest "
              "difference in float32 ULPs and in value, and the share of values that differ:")
        for k, (ulps, share, absd) in other.items():
            print(f"  {k:18s} {ulps:10d} ULP  {absd:10.3g}  {100 * share:6.2f} % of values")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

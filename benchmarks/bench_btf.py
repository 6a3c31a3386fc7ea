"""Decoding speed of a K = 64 DFMF file: the pair slice of a 32 x 32 block vs dense decoding.

Run: ``.venv/bin/python benchmarks/bench_btf.py [--size 64] [--k 64] [--pairs 4096] [--repeat 3]``

Builds a ``size x size`` texel file at the 151 x 151 Dome 1 directions from random factors
(decoding speed does not depend on the values) and times, in one run:

* ``pairs``: :meth:`BTF.pairs` of a 32 x 32 block, 4096 random light-view pairs per texel;
* ``block``: :meth:`BTF.block` of the same block (all 22801 pairs per texel, dense);
* ``whole``: the whole file decoded densely (``block(0, 0, W, H)``).

Prints texels per second and the ratios (best of ``--repeat``).

``--synth N`` instead runs ``pilefit synth --width N --height N --states top_left`` (the
default effects, K = 64) as a child process and prints its wall time and peak resident
memory (``ru_maxrss`` of the child): images above 64 x 64 are rendered and written block by
block, e.g. ``--synth 512`` (about 2 GB; tens of minutes on two cores).
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pilefit.bench import best_time
from pilefit.btf import dome1_directions, read_btf, write_btf_factors


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--k", type=int, default=64)
    ap.add_argument("--pairs", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--synth", type=int, default=None, metavar="N",
                    help="time and peak memory of `pilefit synth` of one N x N state instead")
    args = ap.parse_args(argv)
    if args.synth is not None:
        return synth(args.synth)
    d = dome1_directions()
    rows, cols = len(d) ** 2, args.size ** 2
    rng = np.random.default_rng(0)
    factors = []
    for _ in range(3):
        U = np.linalg.qr(rng.standard_normal((rows, args.k)))[0]
        factors.append((np.ones(args.k), U, rng.random((cols, args.k))))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.btf"
        write_btf_factors(path, d, d, args.size, args.size, factors, scalar="half")
        b = read_btf(path)
        b.pairs(0, 0, 2, 2, args.pairs, 0)  # compile and warm the caches
        b.block(0, 0, 2, 2)
        n_blk = 32 * 32
        t_pairs = best_time(lambda: b.pairs(0, 0, 32, 32, args.pairs, seed=1), args.repeat)
        t_block = best_time(lambda: b.block(0, 0, 32, 32), args.repeat)
        t_whole = best_time(lambda: b.block(0, 0, args.size, args.size), max(1, args.repeat - 1))
        print(f"file: {args.size}x{args.size} texels, 151x151 directions, K={args.k}, half; "
              f"{path.stat().st_size / 2**20:.1f} MiB")
        print(f"{'decoder':<36}{'seconds':>10}{'texels/s':>12}{'pairs/s':>14}")
        rowsfmt = [("pairs, 32x32 block, %d per texel" % args.pairs, t_pairs, n_blk, args.pairs),
                   ("block, 32x32, all pairs (dense)", t_block, n_blk, rows),
                   ("whole file, all pairs (dense)", t_whole, cols, rows)]
        for name, t, n, p in rowsfmt:
            print(f"{name:<36}{t:>10.3f}{n / t:>12.0f}{n * p / t:>14.3g}")
        print(f"ratio texels/s: pairs / dense block = {t_block / t_pairs:.2f}, "
              f"pairs / whole file = {(n_blk / t_pairs) / (cols / t_whole):.2f}")
        b.close()


def synth(n):
    """Wall time and peak RSS of ``pilefit synth --width n --height n --states top_left``."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "pilefit.cli", "synth", str(Path(tmp) / "ds"), "--width", str(n),
               "--height", str(n), "--states", "top_left"]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(f"bench_btf: {' '.join(cmd[3:])} failed: {r.stderr.strip()}")
        rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
        size = (Path(tmp) / "ds" / "top_left.btf").stat().st_size
    print(f"pilefit synth {n} x {n}, one state, K = 64: {wall:.1f} s wall, peak RSS {rss / 1e9:.2f} GB, "
          f"file {size / 1e6:.1f} MB")


if __name__ == "__main__":
    main()

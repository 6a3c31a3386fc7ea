"""Benchmark: the three tangent-orientation methods of :func:`pilefit.post.postprocess_state`.

Run: ``.venv/bin/python benchmarks/bench_post.py [--size N]``

Side by side in one process, on the same inputs: synthetic brushed-pile fields (tangent azimuth
30 deg +- a smooth wobble, per-texel angle noise) scrambled by symmetries of S (flipped discs and
5% single texels about n, 30% swapped axes, 20% flipped normals, random quaternion signs), and the
real Alcantara fits (when ``../shared/data/alcantara-fits`` exists) with flipped discs injected.
Printed per case and method: disagreeing neighbour pairs after (and of the truth), share of
texels oriented like the truth, time. The synthetic generator is :mod:`pilefit.testing`.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from pilefit.post import postprocess_state, tangent_smoothness, tangents
from pilefit.states import brushing_direction
from pilefit.testing import inject, synthetic_truth

ROOT = Path(__file__).resolve().parents[1]

METHODS = ("tree", "regions", "dominant")


def run(case, gt, bad, pref):
    truth = tangent_smoothness(gt["basis"])["disagree_share"]
    cells = []
    for m in METHODS:
        t0 = time.perf_counter()
        out, rep = postprocess_state(bad, pref, method=m)
        dt = time.perf_counter() - t0
        match = np.mean(np.sum(tangents(out["basis"]) * tangents(gt["basis"]), -1) > 0)
        cells.append(f"{100 * rep['after']['disagree_share']:5.2f}% {100 * match:6.2f}% {1e3 * dt:5.0f}ms")
    print(f"{case:34s} {100 * rep['before']['disagree_share']:5.1f}% {100 * truth:5.2f}% | " + " | ".join(cells))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=64)
    a = ap.parse_args()
    print(f"{'case':34s} {'before':>6s} {'truth':>6s} | "
          + " | ".join(f"{m + ': after  match  time':>23s}" for m in METHODS))
    pref = (np.cos(np.radians(30)), np.sin(np.radians(30)))
    for noise in (0, 10, 20):
        for wob in (25, 60):
            for seed in range(3):
                gt = synthetic_truth(a.size, a.size, wobble=np.radians(wob), noise_deg=noise, seed=seed)
                run(f"synthetic noise {noise} wobble {wob} seed {seed}", gt, inject(gt, seed=seed + 10), pref)
    fits = ROOT.parent / "shared" / "data" / "alcantara-fits"
    for state in ("top_left", "bottom_right"):
        f = fits / f"{state}.npz"
        if not f.exists():
            print(f"(no {f}; real case skipped)")
            continue
        d = np.load(f)
        p = {"basis": d["quat_xyzw"], "sigma": d["sigma_xy"], "ks": d["ks"], "kd": d["kd"]}
        run(f"alcantara {state} (truth = file)", p, inject(p, seed=3, blobs=15, blob_r=(5, 20)),
            brushing_direction(state))


if __name__ == "__main__":
    main()

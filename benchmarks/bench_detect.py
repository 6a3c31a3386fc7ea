"""Benchmark: the detection defaults (registration on, ``terms: auto``, ``pair_weights: auto``) against ``balanced``.

Run: ``.venv/bin/python benchmarks/bench_detect.py [--size 32] [--cases clean,default,capture] [--state center_right]``

One synthetic state per case, written as the pipeline writes it (:func:`pilefit.btf.synthesize_dataset`):

- ``clean``: eq. 5 + 1 % noise, lossless (:data:`CLEAN_EFFECTS`): nothing to switch on;
- ``default``: :data:`DEFAULT_EFFECTS` (shadowing, interreflection, whole-texel parallax, DFMF K = 64);
- ``capture``: the built-in dataset of ``config/config.yaml``: the same with a physical pile
  height field of amplitude 2 texels, compressed before any registration.

Each case is fitted twice, side by side in one process: ``balanced`` as it is (``pilefit.fit.fit_btf``,
library defaults), and what ``pilefit fit`` and the pipeline now do by default: the parallax
estimate (:func:`pilefit.parallax.detect_parallax`), the state's pooled subsample with the
decisions of :func:`pilefit.fit.pool.resolve_auto` (:data:`DETECT_DEFAULTS`) and the tiles.
Printed per case: what was switched on and why (one line each), the median normal / tangent
errors against the truth (degrees), the median fit PSNR (dB), both CPU times of the process
(``time.process_time``: less sensitive to other work on a shared machine than the wall time)
and wall times and their ratios (detection defaults over ``balanced``; the issue's bound on
clean data is 1.15), after an
untimed 8 x 8 warm-up that compiles the kernels of both paths.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from pilefit.btf import read_btf, synthesize_dataset
from pilefit.btf.effects import CLEAN_EFFECTS, DEFAULT_EFFECTS
from pilefit.btf.synth import synthetic_params
from pilefit.diagnostics import parameter_errors
from pilefit.fit import fit_btf
from pilefit.fit.options import DETECT_DEFAULTS, resolve_options
from pilefit.fit.pool import describe_auto
from pilefit.fit.state import pool_state
from pilefit.parallax import describe_registration, detect_parallax

CASES = {
    "clean": CLEAN_EFFECTS,
    "default": DEFAULT_EFFECTS,
    "capture": dict(DEFAULT_EFFECTS, height_field={"amplitude": 2.0}),
}


def _errors(fit, truth):
    e = parameter_errors(fit, truth)
    return float(np.median(e["normal_deg"])), float(np.median(e["tangent_deg"])), float(np.median(fit["psnr"]))


def run_case(key, size, state, seed=0):
    """Fit one case both ways; returns a dict of the figures printed."""
    with tempfile.TemporaryDirectory() as work:
        rec = synthesize_dataset(work, size, size, states=[state], seed=seed, effects=CASES[key])
        btf = read_btf(rec["states"][state]["btf"])
        truth = synthetic_params(size, size, state, seed)
        base = resolve_options("balanced")
        t0, c0 = time.perf_counter(), time.process_time()
        plain = fit_btf(btf, base, tile=32)[0]
        t_plain, c_plain = time.perf_counter() - t0, time.process_time() - c0
        t0, c0 = time.perf_counter(), time.process_time()
        fitted, est = detect_parallax(btf)
        t_reg = time.process_time() - c0
        opts = resolve_options("balanced", DETECT_DEFAULTS)
        pooled = pool_state(fitted, opts)
        t_pool = time.process_time() - c0 - t_reg
        auto = fit_btf(fitted, opts, tile=32, pooled=pooled)[0]
        t_auto, c_auto = time.perf_counter() - t0, time.process_time() - c0
    lines = [describe_registration(est["model"], est["note"], float(np.median(est["height"])))] + describe_auto(pooled)
    return {"lines": lines, "plain": _errors(plain, truth), "auto": _errors(auto, truth), "t_plain": t_plain,
            "t_auto": t_auto, "c_plain": c_plain, "c_auto": c_auto, "t_reg": t_reg, "t_pool": t_pool,
            "decision": pooled["auto"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=32, help="texels per side (default 32)")
    ap.add_argument("--cases", default="clean,default,capture", help="comma-separated: " + ", ".join(CASES))
    ap.add_argument("--state", default="center_right")
    args = ap.parse_args(argv)
    run_case("default", 8, args.state)  # warm-up: the compiled kernels and caches of both paths, not timed
    for key in args.cases.split(","):
        if key not in CASES:
            ap.error(f"unknown case {key!r}; choose from {', '.join(CASES)}")
        r = run_case(key, args.size, args.state)
        print(f"== {key} ({args.size} x {args.size}, {args.state})")
        for line in r["lines"]:
            print("  " + line)
        for name, (n, t, p) in (("balanced", r["plain"]), ("detection defaults", r["auto"])):
            print(f"  {name:>18}: normal {n:.2f} deg, tangent {t:.2f} deg, fit PSNR {p:.2f} dB")
        print(f"  CPU time: balanced {r['c_plain']:.2f} s, detection defaults {r['c_auto']:.2f} s "
              f"(registration {r['t_reg']:.2f} s, pooled subsample {r['t_pool']:.2f} s): "
              f"ratio {r['c_auto'] / r['c_plain']:.3f}")
        print(f"  wall time: balanced {r['t_plain']:.2f} s, detection defaults {r['t_auto']:.2f} s: "
              f"ratio {r['t_auto'] / r['t_plain']:.3f}")


if __name__ == "__main__":
    main()

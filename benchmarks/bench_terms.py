"""Benchmark: the light-transport terms (:mod:`pilefit.fit.terms_fit`) on synthetic data with known truth.

Run: ``.venv/bin/python benchmarks/bench_terms.py [--size 16] [--preset balanced] [--data all]``

One state (``center_right``) of the synthetic fabric, rendered with

* ``terms``: the synthetic masking (``shadowing = 0.5``) and interreflection (``0.05``) effects,
  1 % noise, a 2e-4 noise floor, stored losslessly;
* ``lobe2``: a second specular lobe (``second_lobe = 0.4``), 1 % noise, a 2e-4 noise floor,
  lossless;
* ``default``: the realistic default effects without their parallax (DFMF K = 64);
* ``clean``: eq. 5 + 1 % noise, lossless (nothing to explain);

is fitted with eq. 5 alone, with ``terms: masking+multiscatter`` and with ``terms: all`` under
each ``term_selection``. Printed per row: medians of the normal, tangent, sigma, ks and kd errors
against the truth (:func:`pilefit.diagnostics.parameter_errors`), the fit and held-out PSNR, the
share of texels that kept each term and its median fitted weight where kept, and ms per texel
(one thread; the eq. 5 row first, so its time includes nothing of the terms).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from pilefit.btf import read_btf
from pilefit.btf.dfmf_write import write_btf
from pilefit.btf.directions import dome1_directions
from pilefit.btf.synth import synthetic_params
from pilefit.btf.synth_render import CLEAN_EFFECTS, DEFAULT_EFFECTS, render_btf_values
from pilefit.diagnostics import parameter_errors
from pilefit.fit import fit_btf
from pilefit.fit.options import resolve_options
from pilefit.terms import TERM_BITS, TERM_CHANNELS

DATA = {
    "terms": (dict(CLEAN_EFFECTS, shadowing=0.5, interreflection=0.05, noise_floor=2e-4), None),
    "lobe2": (dict(CLEAN_EFFECTS, second_lobe=0.4, noise_floor=2e-4), None),
    "default": (dict(DEFAULT_EFFECTS, parallax=0.0), 64),
    "clean": (dict(CLEAN_EFFECTS), None),
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=16)
    ap.add_argument("--preset", default="balanced")
    ap.add_argument("--data", default="all", help="terms, lobe2, default, clean or all")
    ap.add_argument("--selection", default="bic,holdout,always")
    ap.add_argument("--pair", action=argparse.BooleanOptionalAction, default=True,
                    help="also a row with terms=masking+multiscatter (bic)")
    args = ap.parse_args(argv)
    dirs = dome1_directions()
    size = args.size
    truth = synthetic_params(size, size, "center_right", 0)
    names = list(DATA) if args.data == "all" else args.data.split(",")
    with tempfile.TemporaryDirectory() as work:
        warm = None
        for name in names:
            eff, k = DATA[name]
            vals, _ = render_btf_values(truth, dirs, dirs, eff, seed=0)
            path = Path(work) / f"{name}.btf"
            write_btf(path, np.ascontiguousarray(vals), dirs, dirs, n_components=k)
            btf = read_btf(path)
            if warm is None:  # compile (or load) the kernels outside the timings
                warm = fit_btf(btf, resolve_options(args.preset, {"threads": 1, "terms": "all"}), tile=2, region=(0, 0, 2, 2))
            rows = [("none", "-")] + ([("masking+multiscatter", "bic")] if args.pair else [])
            rows += [("all", s) for s in args.selection.split(",")]
            for terms, sel in rows:
                over = {"threads": 1, "terms": terms}
                if sel != "-":
                    over["term_selection"] = sel
                opts = resolve_options(args.preset, over)
                t0 = time.perf_counter()
                fit = fit_btf(btf, opts, tile=size, region=(0, 0, size, size))[0]
                ms = (time.perf_counter() - t0) / size ** 2 * 1e3
                e = parameter_errors(fit, truth)
                bits = fit.get("terms", np.zeros((size, size))).astype(int)
                kept = ""
                for t_, b in TERM_BITS.items():
                    on = (bits & b) > 0
                    med = f"{np.median(fit[TERM_CHANNELS[t_]][on]):.4f}" if on.any() else "-"
                    kept += f" {t_} {100 * on.mean():.1f} % ({med})"
                print(f"{name:8s} {args.preset:9s} terms={terms:20s} sel={sel:8s} "
                      f"normal {np.median(e['normal_deg']):.4f} deg  tangent {np.median(e['tangent_deg']):.4f} deg  "
                      f"sigma {100 * np.median(e['sigma_rel']):.3f} %  ks {100 * np.median(e['ks_rel']):.3f} %  "
                      f"kd {100 * np.median(e['kd_rel']):.2f} %  PSNR {np.median(fit['psnr']):.2f} dB  "
                      f"held-out {np.nanmedian(fit['psnr_holdout']):.2f} dB  kept:{kept}  "
                      f"{ms:.2f} ms/texel", flush=True)


if __name__ == "__main__":
    main()

"""Benchmark: does the ``register`` stage's DFMF rewrite cost accuracy? Fits of the registered default data.

Run: ``.venv/bin/python benchmarks/bench_register_rewrite.py [--size 24] [--components 64 0 32 128]``

The pipeline's ``register`` stage resamples the decoded BTF and writes it again as a DFMF file
with the source's K (64 on the default data): a second truncation. Here the same registered
values (:func:`pilefit.parallax.register_values`, periodic borders as the synthetic fabric is)
are written with each K of ``--components`` (0: lossless) and fitted with the ``balanced``
preset, eq. 5 alone and ``terms: all``. Printed per row: medians of the normal, tangent, sigma,
ks and kd errors against the synthetic truth (:func:`pilefit.diagnostics.parameter_errors`) and
the held-out PSNR (median). The held-out pairs come from the same rewritten file, so a smaller K also
smooths them: judge K by the errors against the truth, not by the held-out PSNR.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parents[1])]  # run as `python benchmarks/...`

# benchmarks.common before numpy: it pins numba / BLAS to one core before they load
from benchmarks.common import ROOT, make_synthetic  # noqa: E402, I001
from benchmarks.ablation import metrics  # noqa: E402
from pilefit.btf import read_btf  # noqa: E402
from pilefit.btf.dfmf_write import write_btf  # noqa: E402
from pilefit.fit import fit_block  # noqa: E402
from pilefit.fit.options import resolve_options  # noqa: E402
from pilefit.parallax import register_values  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=24, help="texels per side (default 24)")
    ap.add_argument("--components", type=int, nargs="+", default=[64, 0, 32, 128],
                    help="K of the rewrite, 0 = lossless (default 64 0 32 128)")
    ap.add_argument("--state", default="center_right")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.size < 4 or any(k < 0 for k in a.components):
        ap.error("--size must be >= 4 and every --components >= 0")
    out = ROOT / "benchmarks" / "out" / "ablation" / "data" / f"default-{a.size}-seed{a.seed}-{a.state}"
    path, truth = make_synthetic(out, a.size, a.seed, a.state, None)
    src = read_btf(path)
    reg, est = register_values(src.block(0, 0, a.size, a.size), src.views, mode="wrap")
    print(f"default data, {a.size} x {a.size} texels, source K = {src.n_components}; registration: {est['note']}")
    base = {"threads": 1, "seed": a.seed}
    with tempfile.TemporaryDirectory() as work:
        for k in a.components:
            p = Path(work) / f"registered-{k}.btf"
            write_btf(p, reg, src.lights, src.views, n_components=k or None, cosine_divided=src.cosine_divided)
            btf = read_btf(p)
            for label, over in (("eq. 5", {}), ("terms: all", {"terms": "all"})):
                fit = fit_block(btf, 0, 0, a.size, a.size, resolve_options("balanced", dict(base, **over)))
                m = metrics(fit, truth)
                print(f"rewrite K = {k or 'lossless':>8}  {label:<10}  normal {m['normal_deg_median']:.2f} deg  "
                      f"tangent {m['tangent_deg_median']:.2f} deg  sigma {100 * m['sigma_rel_median']:.1f} %  "
                      f"ks {100 * m['ks_rel_median']:.1f} %  kd {100 * m['kd_rel_median']:.0f} %  "
                      f"held-out {m['psnr_holdout_median']:.1f} dB", flush=True)


if __name__ == "__main__":
    main()

"""What the registered, compressed default data still hold: the residual of the true model per view angle.

    .venv/bin/python benchmarks/bench_view_noise.py [--size 24]

On the ablation's default data (one state, DFMF K = 64 of views shifted by parallax), registered
as the pipeline does (:func:`benchmarks.ablation.registration`), the fit pairs of every texel
(``balanced``) are compared with the synthetic truth rendered with its own light-transport terms
(shadowing 0.5, interreflection 0.05): the rms of the difference per view zenith-angle bin
(:data:`pilefit.fit.pool.NOISE_EDGES_DEG`), relative to the rms of the signal there, beside the
estimate that ``pair_weights: view_noise`` takes from a fitted subsample
(:func:`pilefit.fit.state.pool_state`). Last, ``ks`` and ``kd`` are solved per texel by least
squares (non-negative, per channel) with the true geometry and terms fixed, uniformly and
weighted as ``view_noise`` weights the pairs: the kd error no fit of these data can beat. Then
what the everything-on fit's kd error comes from: the same least squares on its own pairs with its
geometry and terms, and with each of them in turn replaced by the truth. The kd and ks errors here
are per-channel relative errors averaged over R, G, B (the ablation's are relative errors of the
RGB vectors, e.g. 67 % against 66 % for the same fit).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parents[1])]  # run as `python benchmarks/bench_view_noise.py`

from benchmarks.ablation import registration  # noqa: E402, I001
from benchmarks.common import ROOT, make_synthetic  # noqa: E402
import numpy as np  # noqa: E402
from pilefit.btf.synth_render import DEFAULT_EFFECTS  # noqa: E402
from pilefit.fit import fit_block  # noqa: E402
from pilefit.fit.options import resolve_options  # noqa: E402
from pilefit.fit.pairs import read_pairs  # noqa: E402
from pilefit.fit.pool import NOISE_EDGES_DEG, view_weights, zenith_bin  # noqa: E402
from pilefit.fit.state import pool_state  # noqa: E402
from pilefit.params import predict  # noqa: E402


def _albedo_error(wi, wo, vals, truth, weight):
    """Median relative kd and ks errors of per-channel NNLS with the true geometry and terms."""
    N = wi.shape[0]
    a = predict(wi, wo, dict(truth, ks=np.ones((N, 3)), kd=np.zeros((N, 3))))[..., 0] * weight
    b = predict(wi, wo, dict(truth, ks=np.zeros((N, 3)), kd=np.ones((N, 3))))[..., 0] * weight
    aa, ab, bb = (a * a).sum(1), (a * b).sum(1), (b * b).sum(1)
    kd_e, ks_e = [], []
    for c in range(3):
        y = vals[..., c] * weight
        ay, by = (a * y).sum(1), (b * y).sum(1)
        det = aa * bb - ab * ab
        ks, kd = (bb * ay - ab * by) / det, (aa * by - ab * ay) / det
        neg = kd < 0  # the non-negative solution: kd = 0, ks alone
        ks[neg], kd[neg] = ay[neg] / aa[neg], 0.0
        kd_e.append(np.abs(kd - truth["kd"][:, c]) / truth["kd"][:, c])
        ks_e.append(np.abs(ks - truth["ks"][:, c]) / truth["ks"][:, c])
    return float(np.median(np.mean(kd_e, 0))), float(np.median(np.mean(ks_e, 0)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=24, help="texels per side (default 24, the ablation's)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "out" / "ablation"), help="data cache")
    a = ap.parse_args(argv)
    if a.size < 8:
        ap.error(f"--size must be >= 8, got {a.size}")
    out = Path(a.out)
    path, truth = make_synthetic(out / "data" / f"default-{a.size}-seed0-center_right", a.size, 0, "center_right",
                                 None)
    opts = resolve_options("balanced", {"seed": 0, "terms": "all", "pair_weights": "view_noise"})
    btf = registration(path)[0]
    wi, wo, vals = read_pairs(btf, 0, 0, a.size, a.size, opts)
    pooled = pool_state(btf, opts)
    N = wi.shape[0]
    t = {k: np.asarray(v, np.float64).reshape(N, *np.shape(v)[2:]) for k, v in truth.items()}
    t.update(masking=np.full(N, DEFAULT_EFFECTS["shadowing"]), multiscatter=np.full(N, DEFAULT_EFFECTS["interreflection"]),
             lobe2=np.zeros(N))
    model = predict(wi, wo, t)
    res = np.asarray(vals, np.float64) - model
    bins = zenith_bin(wo)  # the pairs' view zenith-angle bins, as view_noise counts them
    est = pooled["view_noise"]["rms"]
    print(f"{a.size} x {a.size} texels of the default data, read through the registration of the compressed file; "
          f"{wi.shape[1]} fit pairs per texel")
    print("| view zenith angle | pairs | rms (data - true model) | rms signal | ratio | estimate from the subsample |")
    print("|---|---|---|---|---|---|")
    for i, (lo, hi) in enumerate(zip(NOISE_EDGES_DEG[:-1], NOISE_EDGES_DEG[1:])):
        m = bins == i
        if not m.any():
            continue
        r, s = np.sqrt(np.mean(res[m] ** 2)), np.sqrt(np.mean(model[m] ** 2))
        print(f"| {lo:g}-{hi:g} deg | {m.sum()} | {r:.3g} | {s:.3g} | {r / s:.3f} | {est[i]:.3g} |")
    w = view_weights(btf.views, pooled["view_noise"])
    pair_w = 1.0 / np.square(np.asarray(est)[bins])  # each pair's weight is its view's bin's
    for name, weight in (("uniform", np.ones(bins.shape)), ("view_noise weights", np.sqrt(pair_w))):
        kd_e, ks_e = _albedo_error(wi, wo, np.asarray(vals, np.float64), t, weight)
        print(f"true geometry and terms, ks and kd by least squares ({name}): median kd error {100 * kd_e:.1f} %, "
              f"ks {100 * ks_e:.1f} %")
    print(f"(view weights of the BTF's {len(w)} views: max / min {w.max() / w.min():.1f})")
    _kd_drivers(btf, t, pooled, opts, a.size)
    return 0


def _kd_drivers(btf, t, pooled, opts, size):
    """What the fit's kd error comes from: NNLS ks, kd on the fit's own pairs, each piece of its
    geometry and terms in turn replaced by the truth (everything on, the pooled estimates given)."""
    fit = fit_block(btf, 0, 0, size, size, dict(opts, threads=1), pooled=pooled)
    wi, wo, vals = read_pairs(btf, 0, 0, size, size, opts, view_weights=view_weights(btf.views, pooled["view_noise"]))
    N = size * size
    f = {k: np.asarray(v, np.float64).reshape(N, *np.shape(v)[2:]) for k, v in fit.items() if not k.startswith("_")}
    for k in ("masking", "multiscatter", "lobe2"):
        f.setdefault(k, np.zeros(N))
    y = np.asarray(vals, np.float64)
    kd_fit = np.median(np.mean(np.abs(f["kd"] - t["kd"]) / t["kd"], -1))
    print(f"everything on, the fit: median kd error {100 * kd_fit:.1f} %; ks and kd by least squares on its "
          "(view_noise) pairs with:")
    terms = ("masking", "multiscatter", "lobe2")
    for label, true in (("its own geometry and terms", ()), ("the true sigma", ("sigma",)),
                        ("the true basis", ("basis",)), ("the true terms", terms),
                        ("the true basis and sigma", ("basis", "sigma")),
                        ("everything true", ("basis", "sigma") + terms)):
        geo = dict(f, **{k: t[k] for k in true})
        kd_e, ks_e = _albedo_error(wi, wo, y, dict(geo, kd=t["kd"], ks=t["ks"]), np.ones(y.shape[:2]))
        print(f"  {label}: median kd error {100 * kd_e:.1f} %, ks {100 * ks_e:.1f} %")


if __name__ == "__main__":
    sys.exit(main())

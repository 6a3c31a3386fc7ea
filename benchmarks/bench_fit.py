"""Benchmark of the per-texel fit on one tile, all solvers side by side in one process.

    python benchmarks/bench_fit.py [--btf FILE.btf] [--tile 64] [--pairs 4096]
                                   [--baseline-texels 48] [--nlopt-texels 128]

Without ``--btf`` a 64 x 64 synthetic BTF with the realistic effects is written to a
temporary folder first (about a minute). Steps, each timed:

1. NDF (eq. 7-8) of the whole tile (including the BTF block decode);
2. reading the tile's pairs (``n_pairs`` per texel, the BTF reader's decode), then the initial
   guess (eq. 9-12 + linear ks, kd) from them;
3. the default batched LM on every texel (all numba threads), and again on a subset with
   one thread (the honest per-core rate);
4. nlopt algorithms on a subset (one thread, Python loop over texels);
5. the baseline: scipy ``least_squares(method='lm')`` per texel (MINPACK, finite-difference
   Jacobian, all 11 parameters: rotation vector about the initial basis, log sigma, ks, kd),
   residuals by the NumPy reference :func:`pilefit.model.eval_brdf`, from the same initial
   guess, on a subset.

Prints texels/s/core, median PSNR on the common subset, the ratio to the baseline, the
NDF + init share of the fit time, and the peak resident memory of the process.
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time

import numba
import numpy as np

from pilefit.btf import dome1_directions, read_btf, synthetic_params
from pilefit.fit import (axes_from_ndf, estimate_ndf, fit_pairs, initial_guess, ndf_from_function, psnr_rmse,
                         read_pairs, resolve_options)
from pilefit.model import eval_brdf, quat_to_matrix


def _angle_deg(a, b):
    """Angle between axes ``a`` and ``b`` (..., 3), degrees, either sign (0 to 90)."""
    return np.degrees(np.arccos(np.clip(np.abs(np.sum(a * b, -1)), 0, 1)))


def _error_lines(truth, fit, tangent_note=""):
    """The two printed lines of median errors of ``fit`` against ``truth`` ((N, ...) params).

    Normal and tangent angles in degrees, the tangent modulo the symmetries (the in-plane axis
    with the smaller sigma, either sign); relative errors of the sorted sigma, ks, kd.
    """
    Rt, Rf = quat_to_matrix(truth["basis"]), quat_to_matrix(fit["basis"])
    st, sf = truth["sigma"], fit["sigma"]
    tt = np.where((st[:, 0] <= st[:, 1])[:, None], Rt[..., 0], Rt[..., 1])
    tf = np.where((sf[:, 0] <= sf[:, 1])[:, None], Rf[..., 0], Rf[..., 1])
    return [f"  median angle error: normal {np.median(_angle_deg(Rt[..., 2], Rf[..., 2])):.3f} deg, "
            f"tangent {np.median(_angle_deg(tt, tf)):.3f} deg{tangent_note}",
            f"  median relative error: sigma {np.median(np.abs(np.sort(sf, 1) / np.sort(st, 1) - 1)):.4f}, "
            f"ks {np.median(np.abs(fit['ks'] / truth['ks'] - 1)):.4f}, "
            f"kd {np.median(np.abs(fit['kd'] / truth['kd'] - 1)):.4f}"]


def _scipy_baseline(wi, wo, vals, init):
    """Per-texel scipy MINPACK LM from the initial guess; returns (seconds, psnr (n,))."""
    # optional modules are imported where used: the printed peak memory of the LM fit excludes them
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    n = len(wi)
    psnr = np.zeros(n)
    t0 = time.perf_counter()
    for k in range(n):
        R0 = quat_to_matrix(init["basis"][k])
        ci = wi[k][:, 2:3].astype(np.float64)
        y = vals[k].astype(np.float64)

        def model(p):
            R = R0 @ Rotation.from_rotvec(p[:3]).as_matrix()
            sig = np.exp(p[3:5])
            return eval_brdf(wi[k], wo[k], R, sig, p[5:8], p[8:11]) * ci

        p0 = np.concatenate([np.zeros(3), np.log(init["sigma"][k]), init["ks"][k], init["kd"][k]])
        res = least_squares(lambda p: (model(p) - y).ravel(), p0, method="lm", max_nfev=2000)
        psnr[k] = psnr_rmse(y[None], model(res.x)[None])[0][0]
    return time.perf_counter() - t0, psnr


def _array_recovery(source, tile, pairs, opts):
    """Recovery on pairs rendered directly from known parameters (no BTF file).

    ``source``: ``'synthetic'`` (``pilefit.btf.synthetic_params``) or a ``.npz`` of real fits
    (``kd, ks, quat_xyzw, sigma_xy``). Pairs: ``pairs`` random Dome 1 light-view pairs per
    texel, values eq. 5 x cos_i x (1 + 1 % Gaussian noise), nothing else. The initial guess
    is eq. 7-12 on the analytic BRDF (:func:`pilefit.fit.ndf_from_function`).
    """
    if source == "synthetic":
        gt = synthetic_params(tile, tile, seed=2)
    else:
        z = np.load(source)
        gt = {"kd": z["kd"], "ks": z["ks"], "basis": z["quat_xyzw"], "sigma": z["sigma_xy"]}
    gt = {k: np.asarray(v, dtype=np.float64)[:tile, :tile].reshape(tile * tile, -1) for k, v in gt.items()}
    N = tile * tile
    d = dome1_directions()
    rng = np.random.default_rng(7)
    res, floor, init_n = [], [], []
    t_init = t_fit = 0.0
    for c0 in range(0, N, 256):
        sl = slice(c0, min(N, c0 + 256))
        g = {k: v[sl] for k, v in gt.items()}
        n = sl.stop - sl.start
        wi = d[rng.integers(0, len(d), (n, pairs))]
        wo = d[rng.integers(0, len(d), (n, pairs))]
        clean = eval_brdf(wi, wo, g["basis"][:, None], g["sigma"][:, None], g["ks"][:, None],
                          g["kd"][:, None]) * wi[..., 2:3]
        vals = clean * (1 + 0.01 * rng.normal(size=clean.shape))
        t0 = time.perf_counter()
        nd = ndf_from_function(lambda a, b: eval_brdf(a[None], b[None], g["basis"][:, None], g["sigma"][:, None],
                                                      g["ks"][:, None], g["kd"][:, None]),
                               opts["ndf_resolution"], opts["ndf_samples"], opts["seed"])
        basis, sigma = axes_from_ndf(nd)
        t1 = time.perf_counter()
        res.append(fit_pairs(wi, wo, vals, {"basis": basis, "sigma": sigma}, opts))
        t_fit += time.perf_counter() - t1
        t_init += t1 - t0
        floor.append(psnr_rmse(vals, clean)[0])
        init_n.append(quat_to_matrix(basis)[..., 2])
    lm = {k: np.concatenate([r[k] for r in res]) for k in res[0]}
    floor = np.concatenate(floor)
    dps = lm["psnr"] - floor
    print(f"\narray-level recovery, {source}, {N} texels x {pairs} pairs, 1 % noise "
          f"(NDF+axes {t_init:.1f} s on the analytic BRDF, LM {t_fit:.1f} s):")
    normal_t = quat_to_matrix(gt["basis"])[..., 2]
    print(f"  initial guess: median normal error {np.median(_angle_deg(np.concatenate(init_n), normal_t)):.2f} deg")
    print("\n".join(_error_lines(gt, lm, " (modulo symmetries)")))
    print(f"  PSNR - noise floor: median {np.median(dps):+.3f} dB, {100 * np.mean(np.abs(dps) < 0.5):.1f} % "
          f"within 0.5 dB; converged {100 * lm['converged'].mean():.1f} %, median iterations "
          f"{np.median(lm['iterations']):.0f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--btf", default=None)
    ap.add_argument("--tile", type=int, default=64)
    ap.add_argument("--pairs", type=int, default=4096)
    ap.add_argument("--baseline-texels", type=int, default=48)
    ap.add_argument("--nlopt-texels", type=int, default=128)
    ap.add_argument("--solvers", default="nlopt:LD_SLSQP,nlopt:LD_LBFGS,nlopt:LN_BOBYQA")
    ap.add_argument("--truth", default=None, help="truth texture (.exr) of the BTF: print recovery errors")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--recovery", default=None,
                    help="'synthetic' or a real-fits .npz: array-level recovery only (no BTF file)")
    args = ap.parse_args(argv)
    if args.recovery:
        _array_recovery(args.recovery, args.tile, args.pairs,
                        resolve_options(overrides=[f"n_pairs={args.pairs}"] + args.overrides))
        return 0

    path = args.btf
    if path is None:
        from pilefit.btf import synthesize_dataset  # optional: imported where used (peak memory)

        tmp = tempfile.mkdtemp(prefix="bench_fit_")
        print(f"synthesising a {args.tile} x {args.tile} BTF (realistic effects) in {tmp} ...")
        synthesize_dataset(tmp, width=args.tile, height=args.tile, states=["center_right"], seed=1)
        path = f"{tmp}/center_right.btf"
    btf = read_btf(path)
    T = min(args.tile, btf.width, btf.height)
    opts = resolve_options(overrides=[f"n_pairs={args.pairs}"] + args.overrides)
    threads = numba.get_num_threads()
    print(f"BTF {path}: {btf.width} x {btf.height}, tile {T} x {T}, {args.pairs} pairs/texel, "
          f"numba threads {threads}")

    # warm-up: compile / load every kernel on a 2 x 2 block (not timed)
    nd = estimate_ndf(btf, 0, 0, 2, 2, opts)
    ini = initial_guess(nd, btf, 0, 0, 2, 2, opts)
    wi, wo, vals = read_pairs(btf, 0, 0, 2, 2, opts)
    flat = {k: v.reshape(4, -1) for k, v in ini.items()}
    fit_pairs(wi, wo, vals, flat, opts)
    for s in args.solvers.split(","):
        fit_pairs(wi[:1], wo[:1], vals[:1], {k: v[:1] for k, v in flat.items()}, dict(opts, solver=s))

    t0 = time.perf_counter()
    nd = estimate_ndf(btf, 0, 0, T, T, opts)
    t_ndf = time.perf_counter() - t0
    t0 = time.perf_counter()
    for r0 in range(0, T, 4):  # the BTF reader's decode alone, in the same chunks
        btf.block(0, r0, T, min(4, T - r0))
    t_decode = time.perf_counter() - t0
    t0 = time.perf_counter()
    wi, wo, vals = read_pairs(btf, 0, 0, T, T, opts)
    t_pairs = time.perf_counter() - t0
    t0 = time.perf_counter()
    ini = initial_guess(nd, None, 0, 0, T, T, opts,
                        pairs=tuple(a.reshape(T, T, *a.shape[1:]) for a in (wi, wo, vals)))
    t_init = time.perf_counter() - t0
    N = T * T
    init = {k: v.reshape(N, -1) for k, v in ini.items()}

    t0 = time.perf_counter()
    parts = []
    for c0 in range(0, N, opts["chunk_texels"]):
        sl = slice(c0, c0 + opts["chunk_texels"])
        parts.append(fit_pairs(wi[sl], wo[sl], vals[sl], {k: v[sl] for k, v in init.items()}, opts))
    t_lm = time.perf_counter() - t0
    lm = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    rss_after_lm = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 ** 2  # GiB (ru_maxrss in KiB)

    rng = np.random.default_rng(0)
    sub = np.sort(rng.choice(N, size=min(N, max(args.baseline_texels, args.nlopt_texels)), replace=False))
    base = sub[:args.baseline_texels]
    nsub = sub[:args.nlopt_texels]

    numba.set_num_threads(1)
    s1 = sub[: min(len(sub), 256)]
    t0 = time.perf_counter()
    fit_pairs(wi[s1], wo[s1], vals[s1], {k: v[s1] for k, v in init.items()}, opts)
    t_lm1 = time.perf_counter() - t0
    rows = [("lm (batched, numba)", N / t_lm / threads, N / t_lm, float(np.median(lm["psnr"][base])),
             float(np.median(lm["iterations"])))]
    rows.append(("lm, 1 thread", len(s1) / t_lm1, len(s1) / t_lm1, float(np.median(lm["psnr"][base])),
                 float(np.median(lm["iterations"]))))
    for s in args.solvers.split(","):
        t0 = time.perf_counter()
        r = fit_pairs(wi[nsub], wo[nsub], vals[nsub], {k: v[nsub] for k, v in init.items()},
                      dict(opts, solver=s))
        dt = time.perf_counter() - t0
        psub = r["psnr"][np.searchsorted(nsub, base)]
        rows.append((s, len(nsub) / dt, len(nsub) / dt, float(np.median(psub)), float(np.median(r["iterations"]))))
    t_base, p_base = _scipy_baseline(wi[base], wo[base], vals[base], {k: v[base] for k, v in init.items()})
    base_rate = len(base) / t_base
    rows.append(("scipy least_squares lm", base_rate, base_rate, float(np.median(p_base)), float("nan")))
    numba.set_num_threads(threads)

    print(f"\nNDF {t_ndf:.2f} s, init {t_init:.2f} s, pair reading {t_pairs:.2f} s, "
          f"LM fit {t_lm:.2f} s for {N} texels")
    print(f"NDF + init = {100 * (t_ndf + t_init) / t_lm:.1f} % of the LM fit time "
          f"({100 * (t_ndf + t_init) / (t_lm + t_pairs):.1f} % of fit + pair reading); "
          f"the BTF block decode alone takes {t_decode:.2f} s of the NDF, so without it "
          f"{100 * (t_ndf - t_decode + t_init) / t_lm:.1f} %")
    print(f"peak resident memory after the {T} x {T} tile: {rss_after_lm:.2f} GiB")
    print(f"\n{'solver':26s} {'texels/s/core':>14s} {'texels/s':>10s} {'x baseline':>11s} "
          f"{'median PSNR':>12s} {'med. iters':>10s}   (PSNR on the same {len(base)} texels)")
    for name, per_core, rate, psnr, its in rows:
        print(f"{name:26s} {per_core:14.1f} {rate:10.1f} {per_core / base_rate:11.1f} {psnr:12.2f} {its:10.1f}")
    print(f"\nLM over the whole tile: median PSNR {np.median(lm['psnr']):.2f} dB, "
          f"{100 * np.mean(lm['psnr'] > 20):.1f} % of texels above 20 dB, "
          f"converged {100 * lm['converged'].mean():.1f} %")
    if args.truth:
        _recovery(args.truth, lm, wi, wo, vals, T)
    return 0


def _recovery(truth_path, lm, wi, wo, vals, T):
    """Median errors against the truth texture, and the PSNR against the noise floor."""
    from pilefit.textures import read_texture  # optional: imported where used (peak memory)

    tr = {k: v[:T, :T].reshape(T * T, -1) for k, v in read_texture(truth_path).items()
          if k in ("basis", "sigma", "ks", "kd")}
    floor = np.empty(len(wi))
    for c0 in range(0, len(wi), 512):
        sl = slice(c0, c0 + 512)
        model = eval_brdf(wi[sl], wo[sl], tr["basis"][sl, None], tr["sigma"][sl, None], tr["ks"][sl, None],
                          tr["kd"][sl, None]) * wi[sl][..., 2:3]
        floor[sl] = psnr_rmse(vals[sl], model)[0]
    d = lm["psnr"] - floor
    print(f"\nrecovery vs {truth_path} ({T * T} texels):")
    print("\n".join(_error_lines(tr, lm)))
    print(f"  PSNR - noise floor (truth on the same pairs): median {np.median(d):+.3f} dB, "
          f"{100 * np.mean(np.abs(d) < 0.5):.1f} % within 0.5 dB, {100 * np.mean(d > -0.5):.1f} % above floor - 0.5 dB")


if __name__ == "__main__":
    sys.exit(main())

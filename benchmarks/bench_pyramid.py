"""Benchmark: the SGGX level-of-detail pyramid (pilefit.lod) against the supersampled reference.

Run: ``.venv/bin/python benchmarks/bench_pyramid.py [--pairs P] [--truth EXR] [--variants]``

For every level 1-4 of :func:`pilefit.lod.build_pyramid` and each texture, the median over the
level's valid texels of the angular PSNR (:func:`pilefit.lod_measure.pyramid_psnr`: the pyramid texel's
eq. 5 BTF values ``f cos_i`` against the mean of its footprint's level-0 values, on ``P`` seeded
light-view pairs of the Dome 1 sampling, 151 x 151 pairs in all), for the SGGX pyramid (the moments,
``method="sggx"``), the fitted one (:func:`pilefit.lod_fit.fitted_pyramid`: each texel refitted to its footprint on 256
cosine-weighted pairs that are not the Dome 1 pairs) and for the
naive one (quaternions sign-aligned, averaged and normalised, sigmas averaged:
``method="naive"``), and their difference. Then the time to build the whole pyramid (best of 3,
one core) of a 64 x 64 and a 512 x 512 texture.

Textures: the synthetic truth ``pilefit synth --width 64 --height 64 OUT --states center_right``
writes to ``OUT/truth/center_right.exr`` (``--truth``; without it the same dataset is synthesised
into a temporary folder), and, when present, 64 x 64 crops of the real fits in
``../shared/data/alcantara-fits`` (skipped when absent). ``--variants`` also prints the other
scales and weights of ``S`` (:data:`pilefit.lod.S_SCALE`).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402  (first: one core per process)

import numpy as np  # noqa: E402

from pilefit.bench import best_time  # noqa: E402
from pilefit.btf.synth import fits_to_params, synthetic_params, synthesize_dataset  # noqa: E402
from pilefit.lod import build_pyramid  # noqa: E402
from pilefit.lod_fit import fitted_pyramid  # noqa: E402
from pilefit.lod_measure import predict_grid, dome1_pairs, pyramid_psnr  # noqa: E402
from pilefit.textures import read_texture  # noqa: E402

MODEL = ("kd", "ks", "basis", "sigma", "valid", "masking", "multiscatter", "lobe2", "terms")

#: Real-fit crops (x0, y0, w, h) of the two lent states.
CROPS = {"top_left": (0, 0, 64, 64), "bottom_right": (40, 40, 64, 64)}


def textures(truth):
    """``{name: params}``: the synthetic truth and the real-fit crops that are present."""
    if truth is None:
        tmp = Path(tempfile.mkdtemp(prefix="bench_pyramid_"))
        synthesize_dataset(tmp, 64, 64, states=["center_right"], seed=0)
        truth = tmp / "truth" / "center_right.exr"
    t = read_texture(truth)
    out = {"synthetic center_right 64x64": {k: t[k] for k in MODEL if k in t}}
    for name, crop in CROPS.items():
        path = common.SHARED_FITS / f"{name}.npz"
        if path.exists():
            out[f"real {name} crop 64x64"] = fits_to_params(path, crop=crop)
        else:
            print(f"(skipped: {path} absent)")
    return out


def _build(p, levels, kw):
    """The pyramid of a variant: ``{"method": "fit"}`` is :func:`pilefit.lod_fit.fitted_pyramid`."""
    if kw.get("method") == "fit":
        return fitted_pyramid(p, levels=levels)
    return build_pyramid(p, levels=levels, **kw)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=1000, help="light-view pairs drawn from Dome 1 (default 1000)")
    ap.add_argument("--truth", help="the synthetic truth texture (default: synthesise it)")
    ap.add_argument("--variants", action="store_true", help="also the other scales and weights of S")
    a = ap.parse_args()
    wi, wo = dome1_pairs(a.pairs, seed=0)
    variants = {"sggx": {}, "fit": {"method": "fit"}, "naive": {"method": "naive"}}
    if a.variants:
        variants.update({"trace/ks": {"scale": "trace"}, "unit_n/ks": {"scale": "unit_n"},
                         "det/uniform": {"weight": "uniform"}, "unit_n/uniform": {"scale": "unit_n", "weight": "uniform"}})
    print(f"median angular PSNR (dB) per level, {len(wi)} Dome 1 light-view pairs")
    for name, p in textures(a.truth).items():
        f0 = predict_grid(build_pyramid(p, levels=0)[0], wi, wo)
        med = {}
        for label, kw in variants.items():
            ps = pyramid_psnr(_build(p, 4, kw), wi, wo, reference=f0)
            med[label] = [float(np.nanmedian(x)) for x in ps[1:]]
        print(f"\n{name}")
        print("level  " + "  ".join(f"{k:>14s}" for k in med) + "  sggx - naive  fit - naive")
        for lvl in range(len(med["sggx"])):
            print(f"{lvl + 1:5d}  " + "  ".join(f"{v[lvl]:14.2f}" for v in med.values())
                  + f"  {med['sggx'][lvl] - med['naive'][lvl]:12.2f}  {med['fit'][lvl] - med['naive'][lvl]:11.2f}")
    print("\nbuilding the whole pyramid (best of 3, one core)")
    for n in (64, 512):
        p = synthetic_params(n, n, "center_right", seed=0)
        for label, kw in (("sggx", {}), ("fit", {"method": "fit"}), ("naive", {"method": "naive"})):
            t = best_time(lambda: _build(p, None, kw), repeat=3)
            print(f"  {n}x{n} {label:6s} {t:8.4f} s")


if __name__ == "__main__":
    main()

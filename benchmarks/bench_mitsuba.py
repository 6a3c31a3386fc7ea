"""Benchmark: the Mitsuba 3 plugin ``pilefit_sggx`` against pilefit's own renderer, in one run.

Run: ``.venv/bin/python benchmarks/bench_mitsuba.py [--fits NPZ] [--figure docs/mitsuba-sphere.png]``

On a real Alcantara fit (``--fits``: a ``.npz`` with ``kd``, ``ks``, ``quat_xyzw``, ``sigma_xy``;
by default the lent ``top_left`` fit, 150 x 150, when present), else a synthetic 64 x 64
texture, exported with ``pilefit export --to mitsuba``:

* ``plane.xml`` (one texel per pixel, 1 spp) in ``llvm_ad_rgb`` and on a 16 x 16 crop in
  ``scalar_rgb``: render time and relative RMSE against :func:`pilefit.render.render_flat`;
* ``sphere.xml`` (``--size``, ``--spp``) in ``llvm_ad_rgb``: render time (first call includes
  the JIT compilation, then a second call) and relative RMSE against
  :func:`pilefit.render.render_sphere` supersampled 4 x 4 (Mitsuba averages each pixel's
  footprint; the residual is Monte Carlo noise), plus pilefit's own time at the same size.

``--figure`` writes Mitsuba's sphere beside pilefit's (tone mapped, same exposure) as a PNG.
``--convergence`` adds the sphere at 192 x 192 for 1 ... 1024 spp and each of sphere.xml's
filters (trilinear, the default; bilinear; nearest) against render_sphere supersampled 16 x 16
(the residual should fall toward the reference's own error).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def rel_rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


def timed_twice(fn):
    """Yield ``(label, result, seconds)`` for two calls of ``fn()``: the first includes any JIT
    compilation, the second is the steady-state time."""
    for label in ("first (JIT compile)", "second"):
        t0 = time.perf_counter()
        out = fn()
        yield label, out, time.perf_counter() - t0


def load_params(fits):
    from pilefit.btf.synth import fits_to_params

    if fits and Path(fits).is_file():
        p = fits_to_params(fits)
        name = Path(fits).name
    else:
        from pilefit.testing import random_texture

        p = random_texture(64, 64, seed=11)
        name = "synthetic 64 x 64"
    p["psnr"] = np.zeros(p["kd"].shape[:2], np.float32)
    return p, name


def main():
    root = Path(__file__).resolve().parents[1]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fits", default=str(root.parent / "shared" / "data" / "alcantara-fits" / "top_left.npz"))
    ap.add_argument("--size", type=int, default=384, help="sphere image side (default 384)")
    ap.add_argument("--spp", type=int, default=64, help="sphere samples per pixel (default 64)")
    ap.add_argument("--exposure", type=float, default=1.5)
    ap.add_argument("--figure", help="write the side-by-side sphere PNG here")
    ap.add_argument("--convergence", action="store_true", help="also the spp sweep (about 1 GB of memory)")
    args = ap.parse_args()

    import mitsuba as mi

    import pilefit.mitsuba as pm
    from pilefit.mitsuba.export import export_scene
    from pilefit.scene_defaults import PLANE_LIGHT, PLANE_VIEW, SPHERE_LIGHT, SPHERE_TILES, SPHERE_VIEW
    from pilefit.render import direction, render_flat, render_sphere, tonemap, write_png
    from pilefit.textures import write_texture

    p, name = load_params(args.fits)
    H, W = p["kd"].shape[:2]
    print(f"texture: {name} ({W} x {H}); load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_texture(tmp / "t.exr", p)
        t0 = time.perf_counter()
        export_scene(tmp / "t.exr", tmp / "scene")
        print(f"export: {time.perf_counter() - t0:.3f} s")
        crop = {k: v[:16, :16] for k, v in p.items()}
        write_texture(tmp / "crop.exr", crop)
        export_scene(tmp / "crop.exr", tmp / "crop")
        ref_flat = render_flat(p, direction(*PLANE_LIGHT), direction(*PLANE_VIEW))

        mi.set_variant("scalar_rgb")
        pm.register()
        scene = mi.load_file(str(tmp / "crop" / "plane.xml"), spp=1)
        t0 = time.perf_counter()
        img = np.array(mi.render(scene))[..., :3]
        dt = time.perf_counter() - t0
        print(f"plane scalar_rgb 16 x 16, 1 spp: {dt:.3f} s ({256 / dt:.0f} samples/s), "
              f"rel. RMSE vs render_flat {rel_rmse(img, ref_flat[:16, :16]):.2e}")

        mi.set_variant("llvm_ad_rgb")
        pm.register()
        scene = mi.load_file(str(tmp / "scene" / "plane.xml"), spp=1)
        for label, img, dt in timed_twice(lambda: np.array(mi.render(scene, seed=1))[..., :3]):
            print(f"plane llvm_ad_rgb {W} x {H}, 1 spp, {label}: {dt:.3f} s, "
                  f"rel. RMSE vs render_flat {rel_rmse(img, ref_flat):.2e}")

        N, k = args.size, 4
        scene = mi.load_file(str(tmp / "scene" / "sphere.xml"), spp=args.spp, resolution=N)
        for label, sph, dt in timed_twice(lambda: np.array(mi.render(scene, seed=2))[..., :3]):
            print(f"sphere llvm_ad_rgb {N} x {N}, {args.spp} spp, {label}: {dt:.2f} s "
                  f"({N * N * args.spp / dt / 1e6:.2f} M samples/s)")
        light, view = direction(*SPHERE_LIGHT), direction(*SPHERE_VIEW)
        _, (_, _, dt) = timed_twice(lambda: render_sphere(p, light=light, view=view, size=N, tiles=SPHERE_TILES))
        print(f"sphere pilefit render_sphere {N} x {N} (1 sample / pixel, compiled): {dt:.3f} s")
        ref, mask = render_sphere(p, light=light, view=view, size=N * k, tiles=SPHERE_TILES)
        ref = ref.reshape(N, k, N, k, 3).mean((1, 3))
        from scipy.ndimage import binary_erosion

        inner = binary_erosion(mask.reshape(N, k, N, k).all((1, 3)), iterations=1)
        print(f"sphere rel. RMSE vs render_sphere supersampled {k} x {k} (inner pixels): "
              f"{rel_rmse(sph[inner], ref[inner]):.4f}; mean ratio {sph[inner].mean() / ref[inner].mean():.4f}")
        if args.figure:
            gap = np.full((N, 6, 3), 255, np.uint8)
            fig = np.concatenate([tonemap(sph, args.exposure), gap, tonemap(ref, args.exposure)], axis=1)
            write_png(args.figure, fig)
            print(f"figure: {args.figure} (left Mitsuba pilefit_sggx, right pilefit render_sphere)")
        if args.convergence:
            n = 192
            refs = {}
            for kk in (4, 16):
                r, m = render_sphere(p, light=light, view=view, size=n * kk, tiles=SPHERE_TILES)
                refs[kk] = r.reshape(n, kk, n, kk, 3).mean((1, 3))
                inner = binary_erosion(m.reshape(n, kk, n, kk).all((1, 3)), iterations=1)
            print(f"convergence, sphere {n} x {n}: reference 4 x 4 vs 16 x 16 supersampled "
                  f"{rel_rmse(refs[4][inner], refs[16][inner]):.4f}")
            print("  rel. RMSE vs 16 x 16 supersampled, per sphere.xml filter:")
            for spp in (1, 4, 16, 64, 256, 1024):
                row = []
                for f in ("trilinear", "bilinear", "nearest"):
                    scene = mi.load_file(str(tmp / "scene" / "sphere.xml"), spp=spp, resolution=n, filter=f)
                    img = np.array(mi.render(scene, seed=3))[..., :3]
                    row.append(f"{f} {rel_rmse(img[inner], refs[16][inner]):.4f}")
                print(f"  {spp:5d} spp: " + ", ".join(row), flush=True)


if __name__ == "__main__":
    main()

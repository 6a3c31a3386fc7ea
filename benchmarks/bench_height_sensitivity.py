"""Experiment: how far the joint refinement's parameters move for a height map slightly off.

Run: ``.venv/bin/python benchmarks/bench_height_sensitivity.py [--size 10] [--amplitude 1]
[--components 12] [--dome-step 3] [--steps 15] [--errors 0.003,0.01,0.03] [--work DIR]``

One synthetic state (``center_right``) under a pile height field (``amplitude / 4 .. amplitude``
texels), 1 % noise, DFMF K = ``--components`` written before any registration (the defaults:
the 10 x 10 pile of ``tests/test_joint.py``, every third Dome 1 direction). The parameters are
refined by :func:`pilefit.fit.joint.refine_jointly` (the height held) through the TRUE height
map plus a known error, **started at the true parameters**: where they end is the bias the
height error alone puts into the fit (the minimum moves), not a question of convergence.

The errors: a constant offset, white noise (independent per texel, its standard deviation) and
smooth noise (a 2-texel Gaussian blur of white noise, mean removed, rescaled to the standard
deviation). ``linearised`` traces the rays through the true height and moves each hit by its
first-order motion ``t dz`` (``dz`` the height error at the hit over ``1 - t . grad h``,
:class:`pilefit.fit.formation.FormationModel`): the error without its non-linear part (no ray
jumps to another fibre), to tell which part moves the parameters.

Prints medians over the texels of the normal / tangent errors (degrees), sigma and ks relative
errors, and the relative coefficient residual at the end (the judge of ``pilefit refine``).
``docs/registration.md`` ("How exact the height must be") records what it measured.
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter

import pilefit.btf.synth_height as synth_height
from pilefit.btf import dome1_directions, read_btf
from pilefit.btf.synth import synthesize_dataset
from pilefit.diagnostics import parameter_errors
from pilefit.fit.formation import MIN_ENTRY, cell_gradient
from pilefit.fit.joint import refine_jointly
from pilefit.parallax.taps import bilinear_taps
from pilefit.textures import read_texture

MODEL = ("kd", "ks", "basis", "sigma")


def height_error(kind, size, shape, seed=5):
    """A known height error of ``size`` texels: ``offset``, ``white`` or ``smooth`` (shape (H, W))."""
    if kind == "offset":
        return np.full(shape, float(size))
    e = np.random.default_rng(seed).standard_normal(shape)
    if kind == "smooth":
        e = gaussian_filter(e, 2.0, mode="wrap")
    e = e - e.mean() if kind == "smooth" else e
    return float(size) * e / max(float(e.std()), 1e-300)


@contextlib.contextmanager
def linearised_hits(true_height, error):
    """Trace the model's rays through ``true_height`` and move each hit by its first-order motion
    under ``error`` (both (H, W)): the formation without rays that jump to another fibre."""
    exact = synth_height.ray_hits
    H, W = true_height.shape

    def hits(hmap, t, xs, ys, dz=None, bisections=10):
        X, Y = exact(true_height, t, xs, ys, dz, bisections)
        idx, w = bilinear_taps(X, Y, W, H, "wrap")
        e = np.sum(w * error.ravel()[idx], -1)
        gx, gy = cell_gradient(*np.moveaxis(true_height.ravel()[idx], -1, 0), X - np.floor(X), Y - np.floor(Y))
        dz = e / np.maximum(1.0 - (t[:, :1] * gx + t[:, 1:] * gy), MIN_ENTRY)
        return X + dz * t[:, :1], Y + dz * t[:, 1:]

    synth_height.ray_hits = hits
    try:
        yield
    finally:
        synth_height.ray_hits = exact


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=10)
    ap.add_argument("--amplitude", type=float, default=1.0)
    ap.add_argument("--components", type=int, default=12)
    ap.add_argument("--dome-step", type=int, default=3)
    ap.add_argument("--steps", type=int, default=15)
    ap.add_argument("--errors", default="0.003,0.01,0.03", help="the error sizes (texels), comma-separated")
    ap.add_argument("--work", type=Path, default=None)
    a = ap.parse_args(argv)
    sizes = [float(x) for x in a.errors.split(",")]
    work = a.work or Path(tempfile.mkdtemp(prefix="pilefit_hsens_"))
    eff = {"noise": 0.01, "compression": a.components, "height_field": {"amplitude": a.amplitude, "seed": 0}}
    res = synthesize_dataset(work, width=a.size, height=a.size, states=["center_right"], seed=0, effects=eff,
                             directions=dome1_directions()[::a.dome_step])
    btf = read_btf(res["states"]["center_right"]["btf"])
    tex = read_texture(res["states"]["center_right"]["truth"])
    truth = {k: np.asarray(tex[k]) for k in MODEL}
    h0 = np.asarray(tex["height"], dtype=np.float64)
    print(f"{a.size} x {a.size} texels, heights {h0.min():.2f} .. {h0.max():.2f} texels, K = {a.components}, "
          f"{len(btf.views)} views; {a.steps} steps from the true parameters")
    print("| height error | texels | hits | normal deg | tangent deg | sigma rel | ks rel | residual | s |")
    print("|---|---|---|---|---|---|---|---|---|")
    cases = [("none", 0.0)] + [(k, s) for k in ("offset", "white", "smooth") for s in sizes]
    for kind, size in cases:
        err = np.zeros_like(h0) if kind == "none" else height_error(kind, size, h0.shape)
        for mode in (("exact",) if kind == "none" else ("exact", "linearised")):
            t0 = time.perf_counter()
            ctx = linearised_hits(h0, err) if mode == "linearised" else contextlib.nullcontext()
            with ctx:
                p, rep = refine_jointly(btf, h0 + err, truth, iterations=a.steps)
            e = parameter_errors({k: p[k] for k in MODEL}, truth)
            print(f"| {kind} | {size:g} | {mode} | {np.median(e['normal_deg']):.2f} | {np.median(e['tangent_deg']):.2f} | "
                  f"{np.median(e['sigma_rel']):.3f} | {np.median(e['ks_rel']):.3f} | "
                  f"{rep['relative_residual'][0]:.4f} -> {rep['relative_residual'][-1]:.4f} | "
                  f"{time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()

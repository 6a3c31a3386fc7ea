"""Experiment: does modelling the image formation fix the fit on a compressed pile height field?

Run: ``.venv/bin/python benchmarks/bench_image_formation.py [--size 32] [--compression 64]
[--iterations 2] [--min-own 0.2] [--preset balanced] [--work DIR]``

On one synthetic state with the physical parallax (the default effects, a 0.5-2 texel pile height
field above the 0.5 texel plane, DFMF with ``--compression`` components or ``none``, written
*before* any registration, as ``pilefit synth --height-field 2`` writes it), every fit reads the
file through the TRUE height map, so that only the read model differs. A registered read of
texel ``X`` in view ``v`` is the bilinear blend of the rectified texels around ``X - h(X) t_v``,
and each rectified texel shows the first surface point along its ray, itself the bilinear
blend of the four texels around it (``pilefit.btf.synth_height.ray_hits``): the read is a
weighted sum of up to 16 texels' BTF values, ``X``'s own weight (median 0.41) among them. Rows:

* ``bilinear read``: the pipeline's read (:class:`pilefit.parallax.RegisteredBTF`);
* ``deblended``: the read less the modelled share of the other 15 texels (eq. 5 of an estimate's
  parameters at the same pair), over ``X``'s own weight (pairs where it is below
  ``--min-own`` are read as they are);
* ``+ compression``: also the truncation undone: the file holds ``P_U d`` of every rectified
  texel's row vector ``d`` (``U`` the file's pair basis); ``(I - P_U) m`` of the modelled row
  vector ``m`` (every light-view pair, the estimate's eq. 5 through the same surface taps) is
  added to the read first;
* each ``by the TRUTH`` (the estimate is the true parameters: what the read model can give at
  best), then ``iteration k`` (the estimate is the previous fit: what a fixed-point iteration
  from the pipeline's fit gives).

Medians over the texels of the normal / tangent errors (degrees), sigma / ks relative errors
and the held-out PSNR; the time of each fit. An experiment, not a pipeline stage:
``docs/registration.md`` ("Modelling the image formation") records what it measured.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from pilefit.btf import read_btf
from pilefit.btf.synth import synthesize_dataset
from pilefit.btf.synth_height import ray_hits
from pilefit.btf.synth_render import DEFAULT_EFFECTS
from pilefit.diagnostics import parameter_errors
from pilefit.fit import fit_btf
from pilefit.fit.options import resolve_options
from pilefit.parallax import RegisteredBTF
from pilefit.parallax.taps import bilinear_taps
from pilefit.params import predict
from pilefit.textures import read_texture

MODEL = ("kd", "ks", "basis", "sigma")


class FormationRead(RegisteredBTF):
    """:class:`RegisteredBTF` reads deblended by an estimate's eq. 5 (and the truncation undone)."""

    def __init__(self, source, height, estimate, min_own=0.2, compression=False, gain=1.0):
        super().__init__(source, height, mode="wrap")
        H, W = height.shape
        self.est = {k: np.asarray(estimate[k], np.float64).reshape(H * W, -1) for k in MODEL}
        yy, xx = np.mgrid[0:H, 0:W]
        hx, hy = ray_hits(height, self._t, xx.ravel().astype(float), yy.ravel().astype(float))
        self.hit_idx, self.hit_w = bilinear_taps(hx, hy, W, H, "wrap")  # (V, HW, 4) each
        self.min_own = float(min_own)
        self.correction = gain * self._truncated_part() if compression else None

    def _modelled_rows(self):
        """The estimate's BTF value of every rectified texel at every pair, through its surface taps."""
        src = self.source
        L, V, n = len(src.lights), len(src.views), self.hit_idx.shape[1]
        out = np.empty((n, V, L, src.n_channels))
        wi = np.ascontiguousarray(np.broadcast_to(src.lights, (n, L, 3)))
        for v in range(V):
            wo = np.ascontiguousarray(np.broadcast_to(src.views[v], (n, L, 3)))
            f = predict(wi, wo, self.est)  # (n, L, C): every texel at this view
            out[:, v] = np.einsum("xk,xklc->xlc", self.hit_w[v], f[self.hit_idx[v]])
        return out.reshape(n, V * L, -1)

    def _truncated_part(self):
        """``(I - P_U) m`` per rectified texel, row and channel: (HW, V L, C) float32."""
        m = self._modelled_rows()
        U = self.source._u32().astype(np.float64)  # (C', rows, K), zero-padded
        out = np.empty(m.shape, np.float32)
        for c in range(m.shape[2]):
            Uc = U[min(c, len(U) - 1)]
            Uc = Uc[:, np.any(Uc != 0, axis=0)]
            coef = np.linalg.lstsq(Uc, m[:, :, c].T, rcond=None)[0]
            out[:, :, c] = m[:, :, c] - (Uc @ coef).T
        return out

    def _values_of(self, t, rows, what):
        t = np.asarray(t, np.int64)
        base = super()._values_of(t, rows, what).astype(np.float64)  # (N, P, C)
        src = self.source
        L = len(src.lights)
        v, li = rows // L, rows % L
        idx, w = self.taps(t)  # rectified texels of each (texel, view) and their bilinear weights
        n = np.arange(len(t))[:, None]
        ri, rw = idx[n, v], w[n, v]  # (N, P, 4)
        if self.correction is not None:
            base += np.sum(rw[..., None] * self.correction[ri, rows[..., None]], 2)
        si = self.hit_idx[v[..., None], ri].reshape(rows.shape + (16,))  # the surface texels
        sw = (self.hit_w[v[..., None], ri] * rw[..., None]).reshape(rows.shape + (16,))
        mine = si == t[:, None, None]
        own = np.sum(np.where(mine, sw, 0.0), -1)
        k = rows.size * 16
        wi = np.repeat(src.lights[li].reshape(-1, 3), 16, 0)[:, None]
        wo = np.repeat(src.views[v].reshape(-1, 3), 16, 0)[:, None]
        pr = predict(wi, wo, {key: a[si.ravel()] for key, a in self.est.items()}).reshape(
            rows.shape + (16, -1)) if k else np.zeros(rows.shape + (16, base.shape[-1]))
        others = np.sum(np.where(~mine[..., None], sw[..., None] * pr, 0.0), 2)
        ok = own >= self.min_own
        out = np.where(ok[..., None], (base - others) / np.maximum(own, 1e-6)[..., None], base)
        return out.astype(np.float32)


def _line(name, p, truth, seconds):
    e = parameter_errors({k: p[k] for k in MODEL}, {k: truth[k] for k in MODEL})
    print(f"| {name} | {np.median(e['normal_deg']):.2f} | {np.median(e['tangent_deg']):.2f} | "
          f"{100 * np.median(e['sigma_rel']):.1f} % | {100 * np.median(e['ks_rel']):.1f} % | "
          f"{np.nanmedian(p['psnr_holdout']):.1f} | {seconds:.0f} s |", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--compression", default="64", help="DFMF components, or 'none' (lossless)")
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--min-own", type=float, default=0.2)
    ap.add_argument("--preset", default="balanced")
    ap.add_argument("--work", type=Path, default=None, help="keep the synthetic data here (reused when present)")
    ap.add_argument("--gain", type=float, default=1.0,
                    help="scale of the truncation's correction in the iterations (1: as modelled; the first "
                         "fit's parameters predict about half of the true truncated part)")
    ap.add_argument("--iterations-only", action="store_true",
                    help="only the bilinear read and the iterations of deblended + compression (no TRUTH rows)")
    a = ap.parse_args(argv)
    K = None if a.compression == "none" else int(a.compression)
    with tempfile.TemporaryDirectory() as tmp:
        data = (a.work or Path(tmp)) / f"formation{a.size}-K{a.compression}"
        btf_path = data / "center_right.btf"
        if not btf_path.exists():
            eff = dict(DEFAULT_EFFECTS, compression=K, height_field={"amplitude": 2.0, "seed": 0})
            synthesize_dataset(data, width=a.size, height=a.size, states=["center_right"], seed=0, effects=eff)
        truth = read_texture(data / "truth" / "center_right.exr")
        h = np.asarray(truth["height"], np.float64)
        src = read_btf(btf_path)
        opts = resolve_options(a.preset)
        print(f"{a.size} x {a.size} texels, K = {a.compression}, the TRUE height map, {a.preset}\n")
        print("| read | normal deg | tangent deg | sigma | ks | held-out PSNR | fit time |")
        print("|---|---|---|---|---|---|---|")
        t0 = time.perf_counter()
        fit, _ = fit_btf(RegisteredBTF(src, h, mode="wrap"), opts)
        _line("bilinear read", fit, truth, time.perf_counter() - t0)
        variants = [("deblended", False)] + ([("deblended + compression", True)] if K is not None else [])
        if a.iterations_only:
            variants = variants[-1:]
        for label, comp in variants:
            if not a.iterations_only:
                t0 = time.perf_counter()
                p, _ = fit_btf(FormationRead(src, h, truth, a.min_own, comp), opts)
                _line(f"{label}, by the TRUTH", p, truth, time.perf_counter() - t0)
            p = fit
            g = a.gain if comp else 1.0
            for it in range(a.iterations):
                t0 = time.perf_counter()
                p, _ = fit_btf(FormationRead(src, h, p, a.min_own, comp, gain=g), opts)
                _line(f"{label}, iteration {it + 1}" + (f" (gain {g:g})" if g != 1.0 else ""), p, truth,
                      time.perf_counter() - t0)


if __name__ == "__main__":
    main()

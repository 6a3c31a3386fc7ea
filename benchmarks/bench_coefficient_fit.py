"""Experiment: fitting eq. 5 in the file's coefficient space on a compressed pile height field.

Run: ``.venv/bin/python benchmarks/bench_coefficient_fit.py [--size 32] [--texels 48]
[--effects default|clean] [--work DIR]``

One synthetic state (``center_right``, the ``blobs`` fabric) with the physical parallax (a 0.5-2
texel pile height field), DFMF K = 64 written *before* any registration. A DFMF file holds, per
rectified texel ``x`` and channel, the coefficients ``z_x`` of its row vector over the light-view
pairs in the file's orthonormal pair basis ``U`` (so the values are ``U z_x``). The pipeline fits
each texel ``X`` to the values read through the height map (the bilinear read). Two fits in the
coefficient space instead, each started from the pipeline's fit (``balanced``, through the TRUE
height), for a seeded sample of texels, by ``scipy.optimize.least_squares`` (eq. 5 alone):

* ``own texel, projected``: ``min || U^T (r_X - f(theta_X)) ||`` with ``r_X`` the bilinear read
  at every pair: the model projected onto the file's basis before the residual, as if every
  rectified texel that shows ``X`` showed ``X`` alone (started from the truth too:
  ``own texel, projected, from the truth``);
* ``texel in every rectified texel it enters``: ``min sum_x || z_x - U^T m_x ||`` over the
  rectified texels ``x`` whose view rays hit ``X`` (through the true height,
  :func:`pilefit.btf.synth_height.ray_hits`, bilinear taps: the synthesis' own image formation),
  ``m_x`` the blend of eq. 5 of every surface texel the rays of ``x`` hit, the other texels
  held at the TRUTH (what the joint fit could give at best) or at the pipeline's fit (one
  sweep of a block-coordinate descent from it).

It also prints, for the clean data, how far the file is from each texel's own values projected
on the file's basis (``|| U z_x - U U^T b_x || / || b ||``, ``b`` the values before compression,
rendered again losslessly): the crosstalk of the writer's randomised SVD, which the writer now
removes (:func:`pilefit.btf.lowrank.project_texels`).

Medians over the sampled texels of the normal / tangent errors (degrees) and sigma / ks relative
errors. An experiment, not a pipeline stage: ``docs/registration.md`` ("Fitting in the file's
coefficient space") records what it measured.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from pilefit.btf import read_btf
from pilefit.btf.synth import synthesize_dataset
from pilefit.btf.synth_render import DEFAULT_EFFECTS
from pilefit.diagnostics import parameter_errors
from pilefit.fit import fit_btf
from pilefit.fit.joint import FormationModel, refine_jointly
from pilefit.fit.options import resolve_options
from pilefit.parallax import RegisteredBTF
from pilefit.rotations import matrix_to_quat, quat_to_matrix, so3_exp
from pilefit.textures import read_texture

MODEL = ("kd", "ks", "basis", "sigma")
#: bounds of the state vector [rotation (3), log sigma (2), ks (3), kd (3)]
LOWER = np.r_[np.full(3, -np.inf), np.log(0.05), np.log(0.05), np.zeros(6)]
UPPER = np.r_[np.full(3, np.inf), np.log(1.2), np.log(1.2), np.full(6, np.inf)]


def _effects(name):
    hf = {"amplitude": 2.0, "seed": 0}
    if name == "clean":
        return {"noise": 0.01, "compression": 64, "height_field": hf}
    return dict(DEFAULT_EFFECTS, compression=64, height_field=hf)


def _state(p, X):
    """Start vector of texel ``X`` from a flat params dict, and its basis quaternion."""
    x = np.r_[np.zeros(3), np.log(p["sigma"][X]), p["ks"][X], p["kd"][X]]
    return np.clip(x, LOWER + 1e-9, UPPER - 1e-9), p["basis"][X]


def _params(x, q0):
    R = quat_to_matrix(q0) @ so3_exp(x[:3])
    return {"basis": matrix_to_quat(R)[None], "sigma": np.exp(x[3:5])[None], "ks": x[5:8][None],
            "kd": x[8:11][None]}


def _own_coefficients(model, f):
    """All-pair row vectors (rows, C) -> their coefficients in the file's basis (K C,)."""
    return model.project(f[None])[0].reshape(model.V, -1).sum(0)


def fit_own_projected(model, read, x0, q0):
    """``min || Q^T (read - f(theta)) ||``: the own texel's model projected on the file's basis."""
    z = _own_coefficients(model, read)
    s = least_squares(lambda x: _own_coefficients(model, model.values(_params(x, q0))[0]) - z,
                      x0, bounds=(LOWER, UPPER), x_scale="jac", max_nfev=60)
    return _params(s.x, q0)


def fit_in_rectified(model, X, qa, x0, q0):
    """``min sum_x || z_x - Q^T m_x ||`` over the rectified texels ``x`` that show ``X``, the
    other texels' share from ``qa`` (their per-view coefficients, ``FormationModel.per_view``)."""
    xu, own = model.own_taps(X)
    V = model.V
    others = model.taps[xu] @ qa.reshape(model.n_texels * V, -1) - own @ qa[X].reshape(V, -1)
    c0 = model.Z[xu] - others

    def resid(x):
        q = model.project(model.values(_params(x, q0)))[0].reshape(V, -1)
        return (c0 - own @ q).ravel()

    s = least_squares(resid, x0, bounds=(LOWER, UPPER), x_scale="jac", max_nfev=80)
    return _params(s.x, q0)


def _row(label, got, truth, tex, seconds):
    e = parameter_errors({m: np.concatenate([g[m] for g in got])[None] for m in MODEL},
                         {m: truth[m][tex][None] for m in MODEL})
    print(f"| {label} | {np.median(e['normal_deg']):.2f} | {np.median(e['tangent_deg']):.2f} | "
          f"{100 * np.median(e['sigma_rel']):.1f} % | {100 * np.median(e['ks_rel']):.1f} % | {seconds:.0f} s |",
          flush=True)


def crosstalk(data, size, effects):
    """Relative distance of the file from each texel's own values projected on its basis."""
    lossless = data.parent / (data.name + "-lossless")
    if not (lossless / "center_right.btf").exists():
        synthesize_dataset(lossless, width=size, height=size, states=["center_right"], seed=0,
                           effects=dict(effects, compression=None))
    full, comp = read_btf(lossless / "center_right.btf"), read_btf(data / "center_right.btf")
    rows = np.arange(len(full.lights) * len(full.views))
    t = np.arange(size * size)
    B = full.texel_values(t, "lossless", rows).astype(np.float64)
    D = comp.texel_values(t, "compressed", rows).astype(np.float64)
    U = comp._u32().astype(np.float64)
    for c in range(B.shape[-1]):
        Uc = np.linalg.qr(U[c])[0]
        own = (B[..., c] @ Uc) @ Uc.T
        n = np.linalg.norm(B[..., c])
        print(f"channel {c}: file against the lossless values {np.linalg.norm(D[..., c] - B[..., c]) / n:.4f}, "
              f"against each texel's own projection {np.linalg.norm(D[..., c] - own) / n:.4f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--texels", type=int, default=48, help="sampled texels (seeded)")
    ap.add_argument("--effects", choices=("default", "clean"), default="default",
                    help="the default effects, or 1 %% noise alone (both with the height field and K = 64)")
    ap.add_argument("--work", type=Path, default=None, help="keep the synthetic data here (reused when present)")
    ap.add_argument("--joint", type=int, default=6, help="steps of the joint refinement (pilefit.fit.joint)")
    ap.add_argument("--only-joint", action="store_true", help="only the pipeline's fits and the joint refinement")
    a = ap.parse_args(argv)
    eff = _effects(a.effects)
    with tempfile.TemporaryDirectory() as tmp:
        data = (a.work or Path(tmp)) / f"coefficients{a.size}-{a.effects}"
        if not (data / "center_right.btf").exists():
            synthesize_dataset(data, width=a.size, height=a.size, states=["center_right"], seed=0, effects=eff)
        truth = read_texture(data / "truth" / "center_right.exr")
        h = np.asarray(truth["height"], np.float64)
        src = read_btf(data / "center_right.btf")
        HW = a.size * a.size
        T = {m: np.asarray(truth[m], np.float64).reshape(HW, -1) for m in MODEL}
        reg = RegisteredBTF(src, h, mode="wrap")
        fit, _ = fit_btf(reg, resolve_options("balanced"))
        B = {m: np.asarray(fit[m], np.float64).reshape(HW, -1) for m in MODEL}
        prob = FormationModel(src, h)
        tex = np.random.default_rng(1).choice(HW, min(a.texels, HW), replace=False)
        print(f"{a.size} x {a.size} texels, {a.effects} effects + height field, K = 64, the TRUE height; "
              f"{len(tex)} texels\n")
        print("| fit | normal deg | tangent deg | sigma | ks | time |")
        print("|---|---|---|---|---|---|")
        _row("the pipeline's (bilinear read, balanced)", [{m: B[m][[X]] for m in MODEL} for X in tex], T, tex, 0)
        _row("the pipeline's, every texel", [B], T, np.arange(HW), 0)
        starts = [("balanced", fit)]
        if a.effects == "default":  # the light-transport terms, fitted with the state's weights, held by the joint fit
            fit_t, _ = fit_btf(reg, resolve_options("balanced", {"terms": "all"}))
            _row("the pipeline's, terms: all", [{m: np.asarray(fit_t[m], np.float64).reshape(HW, -1)[[X]]
                                                  for m in MODEL} for X in tex], T, tex, 0)
            starts.append(("terms: all", fit_t))
        for name, start in starts:
            t0 = time.perf_counter()
            out, rep = refine_jointly(src, h, start, iterations=a.joint,
                                      progress=lambda line: print("  " + line, flush=True))
            print(f"  coefficient cost {rep['cost'][0]:.6g} -> {rep['cost'][-1]:.6g}", flush=True)
            J = {m: np.asarray(out[m], np.float64).reshape(HW, -1) for m in MODEL}
            _row(f"joint refinement, {a.joint} steps from the pipeline's ({name}), every texel", [J],
                 {m: T[m] for m in MODEL}, np.arange(HW), time.perf_counter() - t0)
            _row("the same, the sampled texels", [{m: J[m][[X]] for m in MODEL} for X in tex], T, tex, 0)
        if a.only_joint:
            return
        rows = np.arange(prob.L * prob.V)  # every pair of the file
        for label, start in (("own texel, projected", B), ("own texel, projected, from the truth", T)):
            t0, got = time.perf_counter(), []
            for X in tex:
                read = reg._values_at(np.array([X]), rows[None], "coefficient fit")[0].astype(np.float64)
                got.append(fit_own_projected(prob, read, *_state(start, X)))
            _row(label, got, T, tex, time.perf_counter() - t0)
        for label, others in (("texel in every rectified texel it enters, the others at the TRUTH", T),
                              ("the same, the others at the pipeline's fit", B)):
            t0 = time.perf_counter()
            qa = prob.per_view(others)
            got = [fit_in_rectified(prob, X, qa, *_state(B, X)) for X in tex]
            _row(label, got, T, tex, time.perf_counter() - t0)
        if a.effects == "clean":
            print()
            crosstalk(data, a.size, eff)


if __name__ == "__main__":
    main()

"""Stability of the fit at the extremes of SPEC section 1 (issue 8): the stability table.

For each extreme a small block of texels (synthetic fabric of ``stability.seed``, modified to the
extreme) is rendered with eq. 5 + 1 % noise into a lossless DFMF file and fitted with the
``balanced`` preset through the whole pipeline (NDF, initial guess, LM), one numba thread:

* ``grazing``: the Dome 1 directions plus rings at 85, 88 and 89.9 degrees (cos -> 0);
* ``needle``: sigma = (0.03, 0.03) (det S -> 0, the flakes' normals all along n);
* ``pancake``: sigma = (0.03, 1) (one axis -> 0);
* ``isotropic``: sigma = (1, 1), S = I (the rotation is undefined);
* ``isotropic_0.5``: sigma = (0.5, 0.5) (the rotation about n is undefined);
* ``ks0``: ks = 0 (the geometry is unidentifiable);
* ``horizon_h``: normals tilted 80 degrees, so the specular peak (h = n) lies near the horizon.

Reported per case: share of texels that converge, of valid texels, of texels whose every output
is finite, PSNR median / p5, median parameter errors (meaningful ones only: no tangent error for
the isotropic cases, no geometry error for ks = 0), and ``model_finite``: eq. 5
(:func:`pilefit.kernels.eval_brdf_batch`) evaluated with the case's parameters at extreme
direction pairs (exactly grazing, wi = wo, wi = -wo mirrored through the horizon, h exactly on
the horizon) is finite everywhere.

Run alone: ``.venv/bin/python benchmarks/stability.py --config benchmarks/sweep.yaml --out benchmarks/out/``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parents[1])]  # run as `python benchmarks/stability.py`: `benchmarks` importable

# benchmarks.common before numpy: it pins numba / BLAS to one core (as the sweep) before they load
from benchmarks.common import load_config, make_rendered  # noqa: E402, I001
import numpy as np  # noqa: E402
from benchmarks.point import NDFCache, run_point  # noqa: E402
from pilefit import bench  # noqa: E402
from pilefit.btf import CLEAN_EFFECTS, dome1_directions, from_spherical, read_btf, synthetic_params  # noqa: E402
from pilefit.fit import resolve_options  # noqa: E402
from pilefit.kernels import eval_brdf_batch  # noqa: E402
from pilefit.model import matrix_to_quat, normalize, quat_to_matrix  # noqa: E402

CASES = ("grazing", "needle", "pancake", "isotropic", "isotropic_0.5", "ks0", "horizon_h")


def grazing_directions():
    """Dome 1 plus rings of 12 directions at 85, 88 and 89.9 degrees, (151 + 36, 3)."""
    extra = [from_spherical(np.full(12, np.radians(t)), np.radians(off + 30.0 * np.arange(12)))
             for t, off in ((85.0, 0.0), (88.0, 15.0), (89.9, 7.5))]
    return np.concatenate([dome1_directions()] + extra)


def tilt_normals(params, deg):
    """Turn every basis by ``deg`` about the y axis (a normal along +z ends ``deg`` from it)."""
    R = quat_to_matrix(np.asarray(params["basis"], dtype=np.float64))
    a = np.radians(deg)
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return dict(params, basis=matrix_to_quat(Ry @ R))


def case_params(case, size, seed):
    """Ground truth (float64 params dict) and direction set (None = Dome 1) of a case."""
    p = {k: np.asarray(v, dtype=np.float64) for k, v in synthetic_params(size, size, "center_right", seed).items()}
    dirs = None
    if case == "grazing":
        dirs = grazing_directions()
    elif case == "needle":
        p["sigma"][:] = 0.03
    elif case == "pancake":
        p["sigma"][:] = (0.03, 1.0)
    elif case == "isotropic":
        p["sigma"][:] = 1.0
    elif case == "isotropic_0.5":
        p["sigma"][:] = 0.5
    elif case == "ks0":
        p["ks"][:] = 0.0
        p["kd"] = np.maximum(p["kd"], 0.02)  # guard: keep a measurable diffuse signal
    elif case == "horizon_h":
        p = tilt_normals(p, 80.0)
    else:
        raise ValueError(f"unknown stability case {case!r}; known: {CASES}")
    return p, dirs


def extreme_pairs():
    """Direction pairs at the edge of the domain, ``(P, 3)`` each (unit vectors, z >= 0)."""
    th = np.radians([0.0, 60.0, 89.0, 89.99, 90.0])
    ph = np.radians([0.0, 90.0, 180.0, 270.0])
    T, Phi = np.meshgrid(th, ph, indexing="ij")
    d = from_spherical(T.ravel(), Phi.ravel())
    d[:, 2] = np.maximum(d[:, 2], 0.0)
    i, o = np.meshgrid(np.arange(len(d)), np.arange(len(d)), indexing="ij")
    # all combinations: includes exactly grazing pairs, wi = wo at 90 deg (h on the horizon)
    # and wi = -wo in the horizon plane (wi + wo = 0, h undefined)
    return normalize(d[i.ravel()]), normalize(d[o.ravel()])


def model_finite(params):
    """Share of texels whose eq. 5 values at :func:`extreme_pairs` are all finite."""
    wi, wo = extreme_pairs()
    N = int(np.prod(np.shape(params["kd"])[:-1]))
    R = quat_to_matrix(np.asarray(params["basis"], dtype=np.float64)).reshape(N, 3, 3)
    f = eval_brdf_batch(np.broadcast_to(wi, (N,) + wi.shape).copy(), np.broadcast_to(wo, (N,) + wo.shape).copy(),
                        R, np.asarray(params["sigma"], dtype=np.float64).reshape(N, 2),
                        np.asarray(params["ks"], dtype=np.float64).reshape(N, 3),
                        np.asarray(params["kd"], dtype=np.float64).reshape(N, 3))
    return float(np.mean(np.isfinite(f).all(axis=(1, 2))))


def run(cfg, out, cases=CASES):
    """Fit every case; returns the stability rows."""
    st = cfg.get("stability", {})
    size, seed = int(st.get("size", 6)), int(st.get("seed", 3))
    opts = resolve_options("balanced", {"threads": 1, "seed": seed})
    rows = []
    for case in cases:
        truth, dirs = case_params(case, size, seed)
        path = make_rendered(out / "data" / f"stability-{case}-{size}-seed{seed}", truth, CLEAN_EFFECTS, seed, dirs)
        btf = read_btf(path)
        row, p = run_point(btf, truth, opts, "lm", NDFCache(), case, size, size)
        # which axes are defined: S isotropic in the t-b plane (needle, isotropic_0.5) has no
        # tangent, S isotropic in the b-n plane (pancake, sy = 1) no normal, S = I neither,
        # ks = 0 no geometry at all; the SGGX error (symmetry invariant) is shown for every case
        geom = case != "ks0"
        has_t = geom and case not in ("needle", "isotropic", "isotropic_0.5")
        has_n = geom and case not in ("pancake", "isotropic")
        r = {"case": case, "texels": size * size, "converged_share": row["converged_share"],
             "valid_share": float(np.mean(p["valid"] > 0)), "finite_share": row["finite_share"],
             "model_finite": model_finite(truth), "psnr_median": row["psnr_median"], "psnr_p5": row["psnr_p5"],
             "truth_psnr": row["truth_psnr_median"],
             "sggx_rel": row["sggx_rel_median"] if geom else float("nan"),
             "normal_deg": row["normal_deg_median"] if has_n else float("nan"),
             "tangent_deg": row["tangent_deg_median"] if has_t else float("nan"),
             "sigma_rel": row["sigma_rel_median"] if geom else float("nan"),
             "ks_rel": row["ks_rel_median"] if geom else float(np.median(np.linalg.norm(p["ks"], axis=-1))),
             "kd_rel": row["kd_rel_median"], "ms_per_texel": row["ms_per_texel"]}
        rows.append(r)
        print(f"[stability] {case:<14} converged {r['converged_share']:.2f} finite {r['finite_share']:.2f} "
              f"model finite {r['model_finite']:.2f} psnr {r['psnr_median']:.1f}", flush=True)
    return rows


COLUMNS = ["case", "texels", "converged_share", "valid_share", "finite_share", "model_finite", "psnr_median",
           "psnr_p5", "truth_psnr", "sggx_rel", "normal_deg", "tangent_deg", "sigma_rel", "ks_rel", "kd_rel"]
HEADERS = ["extreme", "texels", "converged", "valid", "outputs finite", "eq. 5 finite", "PSNR med", "PSNR p5",
           "truth PSNR", "S rel", "normal deg", "tangent deg", "sigma rel", "ks rel (ks0: abs ks)", "kd rel"]


def doc_section(rows):
    """Markdown lines of the stability table."""
    return ["## Stability at the extremes of the model", "",
            "Each extreme on a small block rendered with eq. 5 + 1 % noise, fitted with the `balanced` preset "
            "(`benchmarks/stability.py`). *converged*: the LM stopped on a tolerance; *outputs finite*: every "
            "output map is finite (standard errors may be `inf` by design where a parameter is unidentified); "
            "*eq. 5 finite*: the model at exactly grazing / horizon pairs with the case's parameters. *truth PSNR*: "
            "the fitted model against the true one over all pairs (`pilefit.bench.appearance_error`); *S rel*: "
            "relative error of the trace-normalised SGGX matrix (`pilefit.bench.sggx_error`, invariant to every "
            "symmetry of eq. 5, including the scale relabelling of the normal). nan in an error column: the axis is "
            "undefined for that case (no tangent when S is isotropic about n, no normal when S is isotropic in the "
            "b-n plane, no geometry for ks = 0; there the ks column is the fitted |ks|, which should be ~0). "
            "Errors are medians over texels, angles in degrees.", "",
            bench.markdown_table(rows, COLUMNS, HEADERS)]


def main(argv=None):
    ap = argparse.ArgumentParser(description="stability table (issue 8)")
    ap.add_argument("--config", default=str(Path(__file__).with_name("sweep.yaml")))
    ap.add_argument("--out", default=str(Path(__file__).with_name("out")))
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    cfg = load_config(a.config, a.quick)
    out = Path(a.out)
    rows = run(cfg, out)
    bench.write_csv(rows, out / "stability.csv")
    print(bench.markdown_table(rows, COLUMNS, HEADERS))


if __name__ == "__main__":
    main()

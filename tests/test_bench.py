"""Tests of pilefit.bench (metrics, Pareto front, preset choice, writers, scipy baseline) and of
the benchmark drivers (a slow-marked --quick smoke run, the preset claims on an unseen seed)."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pilefit import bench

ROOT = Path(__file__).resolve().parents[1]


def brute_front(c, e):
    n = len(c)
    out = []
    for i in range(n):
        if not (np.isfinite(c[i]) and np.isfinite(e[i])):
            out.append(False)
            continue
        out.append(not any(np.isfinite(c[j]) and np.isfinite(e[j]) and c[j] <= c[i] and e[j] <= e[i]
                           and (c[j] < c[i] or e[j] < e[i]) for j in range(n)))
    return np.array(out)


def test_pareto_front_matches_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(20):
        c = rng.integers(0, 6, 15).astype(float)
        e = rng.integers(0, 6, 15).astype(float)
        c[rng.integers(0, 15)] = np.nan
        np.testing.assert_array_equal(bench.pareto_front(c, e), brute_front(c, e))


def test_pareto_front_simple_and_errors():
    c = np.array([1.0, 2.0, 3.0, 2.0])
    e = np.array([3.0, 1.0, 0.5, 2.0])
    np.testing.assert_array_equal(bench.pareto_front(c, e), [True, True, True, False])
    with pytest.raises(ValueError, match="equal length"):
        bench.pareto_front([1, 2], [1])


def test_choose_presets_rule():
    # cost, error: accurate = min error (cheapest on ties), balanced within 1.1x, fast within 2x
    c = np.array([1.0, 2.0, 4.0, 8.0, 9.0, 3.0])
    e = np.array([5.0, 1.9, 1.05, 1.0, 1.0, 4.0])
    idx = bench.choose_presets(c, e, fast_factor=2.0, balanced_factor=1.1)
    assert idx == {"fast": 1, "balanced": 2, "accurate": 3}
    assert c[idx["fast"]] <= c[idx["balanced"]] <= c[idx["accurate"]]
    # a tolerance on the accurate end takes the cheaper of two points 5 % apart in error
    assert bench.choose_presets(c, e, 2.0, 1.1, accurate_factor=1.06)["accurate"] == 2
    with pytest.raises(ValueError):
        bench.choose_presets(c, e, fast_factor=1.0, balanced_factor=1.5)
    with pytest.raises(ValueError, match="no point"):
        bench.choose_presets([np.nan], [1.0])


def test_psnr_stats_and_nan_guard():
    p = np.arange(101, dtype=float)
    med, p5 = bench.psnr_stats(p)
    assert med == 50 and p5 == pytest.approx(5.0)
    p[0] = np.nan  # counts as 0 dB: cannot improve the statistics
    assert bench.psnr_stats(p) == (50.0, pytest.approx(5.0))
    assert np.isnan(bench.psnr_stats(p, valid=np.zeros(101, bool))[0])


def test_all_finite_per_texel():
    params = {"psnr": np.zeros((2, 2)), "kd": np.ones((2, 2, 3)), "stderr_kd": np.full((2, 2, 3), np.inf),
              "_attributes": {"a": 1}}
    assert bench.all_finite(params).all()  # inf standard errors are by design
    params["kd"][1, 0, 2] = np.nan
    params["stderr_kd"][0, 1, 0] = np.nan
    np.testing.assert_array_equal(bench.all_finite(params), [[True, False], [False, True]])


def _params(n, rng):
    from pilefit.model import matrix_to_quat

    q = rng.standard_normal((n, 3, 3))
    R, _ = np.linalg.qr(q)
    R *= np.sign(np.linalg.det(R))[:, None, None]
    return {"basis": matrix_to_quat(R).reshape(n, 1, 4), "sigma": rng.uniform(0.2, 1.0, (n, 1, 2)),
            "ks": rng.uniform(0.1, 1, (n, 1, 3)), "kd": rng.uniform(0.01, 0.1, (n, 1, 3))}


def test_point_metrics_against_truth():
    rng = np.random.default_rng(1)
    truth = _params(8, rng)
    fit = {k: v.copy() for k, v in truth.items()}
    fit["ks"] = fit["ks"] * 1.1  # 10 % too bright, geometry exact
    fit.update(psnr=np.full((8, 1), 30.0), converged=np.ones((8, 1)), valid=np.ones((8, 1)))
    row = bench.point_metrics(fit, truth, seconds=2.0, n_texels=8, peak_bytes=2 ** 21, threads=2)
    assert row["ms_per_texel"] == pytest.approx(500.0)
    assert row["texels_per_s_core"] == pytest.approx(2.0)
    assert row["peak_mib"] == pytest.approx(2.0)
    assert row["psnr_median"] == 30.0 and row["converged_share"] == 1.0 and row["finite_share"] == 1.0
    assert row["ks_rel_median"] == pytest.approx(0.1, rel=1e-5)
    assert row["normal_deg_median"] < 1e-3 and row["sigma_rel_median"] < 1e-6
    assert 0 < row["appearance_err_median"] < 0.1 and row["truth_psnr_median"] > 20
    with pytest.raises(ValueError):
        bench.point_metrics(fit, truth, seconds=0.0, n_texels=8)


def test_appearance_error_closed_form():
    """With the geometry exact and ks, kd scaled by (1 + e), the error is e exactly; 0 for the truth."""
    rng = np.random.default_rng(3)
    truth = _params(4, rng)
    assert np.all(bench.appearance_error(truth, truth) == 0)
    fit = dict(truth, ks=truth["ks"] * 1.05, kd=truth["kd"] * 1.05)
    err = bench.appearance_error(fit, truth)
    assert err.shape == (4, 1)
    # RMSE(0.05 v) / max(v) = 0.05 rms(v) / max(v): compare with a direct NumPy evaluation of eq. 5
    from pilefit.btf import dome1_directions
    from pilefit.model import eval_brdf

    d = dome1_directions()
    wi = np.repeat(d, len(d), axis=0)
    wo = np.tile(d, (len(d), 1))
    v = eval_brdf(wi, wo, truth["basis"][0, 0], truth["sigma"][0, 0], truth["ks"][0, 0], truth["kd"][0, 0])
    v = v * wi[:, 2:3]
    np.testing.assert_allclose(err[0, 0], 0.05 * np.sqrt(np.mean(v ** 2)) / v.max(), rtol=1e-6)
    zero = dict(truth, ks=np.zeros_like(truth["ks"]), kd=np.zeros_like(truth["kd"]))
    assert np.all(bench.appearance_error(zero, zero) == 0)  # guard: no 0 / 0


def test_sggx_error_symmetries():
    """0 for every symmetry of S (sign flips, t-b exchange, the scale relabelling of the normal)."""
    from pilefit.model import matrix_to_quat

    rng = np.random.default_rng(4)
    t = _params(1, rng)
    R = __import__("pilefit.model", fromlist=["quat_to_matrix"]).quat_to_matrix(t["basis"])
    sx, sy = t["sigma"][..., 0], t["sigma"][..., 1]
    flip = matrix_to_quat(R * np.array([-1, -1, 1.0]))  # t, b -> -t, -b
    swap = matrix_to_quat(R[..., [1, 0, 2]] * np.array([1, 1, -1.0]))  # exchange t and b (proper rotation)
    relabel = matrix_to_quat(R[..., [1, 2, 0]])  # (b, n, t), a cyclic (proper) permutation
    for basis, sigma in ((flip, t["sigma"]), (swap, t["sigma"][..., ::-1]),
                         (relabel, np.stack([sy / sx, 1 / sx], -1))):
        assert bench.sggx_error(dict(t, basis=basis, sigma=sigma), t).max() < 1e-9
    other = dict(t, sigma=t["sigma"] * 1.1)
    assert bench.sggx_error(other, t).min() > 1e-3


def test_check_claims():
    row = {"psnr_median": 30.0, "normal_deg_median": 2.0, "x": float("nan")}
    assert bench.check_claims(row, {"psnr_median_min": 25, "normal_deg_median_max": 3}) == []
    failed = bench.check_claims(row, {"psnr_median_min": 35, "x_max": 1, "missing_min": 0})
    assert len(failed) == 3 and failed[0].startswith("psnr_median")
    with pytest.raises(ValueError):
        bench.check_claims(row, {"psnr_median": 1})


def test_preset_claims_cover_presets():
    from pilefit.fit import PRESETS

    assert set(bench.PRESET_CLAIMS) == {"fast", "balanced", "accurate"} <= set(PRESETS)
    for claims in bench.PRESET_CLAIMS.values():
        assert set(claims) == {"clean", "realistic"}


def test_bench_names_come_from_their_modules():
    """pilefit.bench is split by job; ``bench.X`` is the object of the module that owns it."""
    from pilefit.bench import baseline, claims, metrics, pareto, report, timing

    owners = [baseline, claims, metrics, pareto, report, timing]
    for name in bench.__all__:
        homes = [m for m in owners if name in m.__all__]
        assert len(homes) == 1 and getattr(bench, name) is getattr(homes[0], name), name
    assert sorted(n for m in owners for n in m.__all__) == sorted(bench.__all__)


def test_writers(tmp_path):
    rows = [{"a": 1.23456, "b": "x"}, {"a": float("nan"), "c": 3}]
    md = bench.markdown_table(rows, ["a", "b", "c"])
    assert md.splitlines()[0] == "| a | b | c |" and "| 1.23 | x |  |" in md and "| nan |  | 3 |" in md
    bench.write_csv(rows, tmp_path / "t.csv")
    got = list(csv.DictReader(open(tmp_path / "t.csv")))
    assert got[0]["b"] == "x" and got[1]["c"] == "3"
    bench.pareto_plot({"d": (np.array([1.0, 2.0, 3.0]), np.array([3.0, 1.0, 2.0]))}, tmp_path / "p.png",
                      labels={"d": ["a", "b", "c"]}, marks={"d": {"fast": 0}})
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*tmp*"))


def test_scipy_baseline_recovers_eq5():
    """The baseline fits noiseless eq. 5 data from a perturbed start to high PSNR."""
    from pilefit.btf import dome1_directions
    from pilefit.fit import resolve_options
    from pilefit.kernels import eval_brdf_batch
    from pilefit.model import quat_to_matrix

    rng = np.random.default_rng(2)
    d = dome1_directions()
    idx = rng.choice(len(d) ** 2, 300, replace=False)
    wi, wo = d[idx // len(d)][None].repeat(2, 0), d[idx % len(d)][None].repeat(2, 0)
    t = _params(2, rng)
    t = {k: v[:, 0] for k, v in t.items()}
    t["basis"][:] = [0.1, -0.05, 0.02, 1.0]
    t["basis"] /= np.linalg.norm(t["basis"], axis=-1, keepdims=True)
    vals = eval_brdf_batch(wi, wo, quat_to_matrix(t["basis"]), t["sigma"], t["ks"], t["kd"]) * wi[..., 2:3]
    init = {"basis": np.tile([0, 0, 0, 1.0], (2, 1)), "sigma": t["sigma"] * 1.2}
    wi[1, 0, 2] = np.nan  # texel 1 invalid: the documented fallback, no crash
    opts = resolve_options("balanced", {"max_iterations": 100})
    out = bench.fit_pairs_scipy(wi, wo, vals, init, opts)
    assert out["valid"][1] == 0 and out["kd"][1].sum() == 0 and np.all(out["basis"][1] == [0, 0, 0, 1])
    assert out["psnr"][0] > 60, out["psnr"]
    np.testing.assert_allclose(out["sigma"][0], t["sigma"][0], rtol=1e-3)
    np.testing.assert_allclose(out["ks"][0], t["ks"][0], rtol=1e-3)


@pytest.mark.slow
def test_sweep_quick_smoke(tmp_path):
    """The one command in --quick mode writes every table, the plot and the report."""
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "sweep.py"), "--quick", "--out", str(tmp_path),
                        "--only", "sweep", "--only", "stability"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = list(csv.DictReader(open(tmp_path / "sweep.csv")))
    assert {r["dataset"] for r in rows} == {"clean", "realistic"}
    assert {"lm", "nlopt:LD_LBFGS", "scipy"} <= {r["solver"] for r in rows}
    assert all(float(r["finite_share"]) == 1.0 for r in rows)
    clean = [r for r in rows if r["dataset"] == "clean" and r["label"] == "baseline"][0]
    assert float(clean["psnr_median"]) > 35 and float(clean["normal_deg_median"]) < 1.0
    assert float(clean["truth_psnr_median"]) > 50 and float(clean["ms_per_texel"]) > 0
    assert any(r["pareto"] == "True" for r in rows)
    stab = list(csv.DictReader(open(tmp_path / "stability.csv")))
    assert len(stab) == 7 and all(float(s["finite_share"]) == 1.0 for s in stab)
    doc = (tmp_path / "speed-accuracy.md").read_text()
    assert "## Sweep: clean" in doc and "## Presets" in doc and "## Stability" in doc
    assert (tmp_path / "pareto.png").stat().st_size > 1000


@pytest.mark.slow
def test_presets_meet_claims(tmp_path):
    """Each preset reaches its documented accuracy (PRESET_CLAIMS) on clean and realistic synthetic
    data of a seed the presets were not tuned on (the sweep uses seed 1)."""
    from benchmarks.common import make_synthetic  # the repository root is on pytest's pythonpath
    from benchmarks.point import NDFCache, run_point
    from pilefit.btf import CLEAN_EFFECTS, read_btf
    from pilefit.fit import resolve_options

    size, seed = 8, 11
    failures = {}
    for kind, effects in (("clean", CLEAN_EFFECTS), ("realistic", None)):
        path, truth = make_synthetic(tmp_path / kind, size, seed, "center_right", effects)
        btf = read_btf(path)
        cache = NDFCache(trace_memory=False)  # the claims are on accuracy: no traced second runs
        for name, per_kind in bench.PRESET_CLAIMS.items():
            opts = resolve_options(name, {"seed": seed})
            row, _ = run_point(btf, truth, opts, opts["solver"], cache, kind, size, size)
            failed = bench.check_claims(row, per_kind[kind])
            if failed:
                failures[(name, kind)] = failed
    assert not failures, failures

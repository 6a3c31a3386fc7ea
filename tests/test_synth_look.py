"""pilefit.btf.synth_look: the built-in suede renders smooth, as the real fits do.

The look is measured at 12 light / view pairs drawn independently of the pairs the settling
step uses (``LOOK_PAIRS``): eq. 5 x cos_i luminance per texel, over its median, clipped at 4 and
gamma-encoded (2.2); the coefficient of variation over the texels and the lag-1 correlation of
its log (pilefit.btf.fabric_stats.rendered_look). Real fits (measured, top_left / bottom_right):
CV 0.14 / 0.12, lag-1 0.70 / 0.69; the suede's maps before settling (150 x 150): CV 0.22-0.27,
lag-1 0.30-0.40.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pilefit.btf import synth_look
from pilefit.btf.fabric_stats import lag1_correlation, rendered_look
from pilefit.btf.synth import _suede_params, fits_to_params, synthetic_params
from pilefit.model import luminance
from pilefit.rotations import quat_to_matrix, so3_exp
from pilefit.states import brushing_direction

FITS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "alcantara-fits"


@pytest.fixture(scope="module")
def raw_and_settled():
    out = {}
    for s in ("top_left", "center_left"):
        raw = _suede_params(96, 96, s, 0, 11.5, settle=False)
        out[s] = raw, synth_look.settle_appearance(raw, brushing_direction(s))
    return out


def test_settling_removes_the_speckle_and_keeps_the_maps(raw_and_settled):
    for s, (raw, done) in raw_and_settled.items():
        cv0, lag0 = rendered_look(raw)
        cv1, lag1 = rendered_look(done)
        assert cv0 > 0.19 and lag0 < 0.4, (s, cv0, lag0)  # the speckle the step is for
        assert cv1 < 0.75 * cv0 and cv1 < 0.17, (s, cv0, cv1)
        assert lag1 > lag0 + 0.15 and lag1 > 0.5, (s, lag0, lag1)
        # the per-texel maps keep their grain: log ks lag-1 along both axes within 0.05
        for axis in (0, 1):
            assert abs(lag1_correlation(done, axis) - lag1_correlation(raw, axis)) < 0.05, (s, axis)
        # and their medians (sx, sy, ks and kd luminance)
        for key, f in (("sigma", lambda p: p["sigma"][..., 0]), ("sigma", lambda p: p["sigma"][..., 1]),
                       ("ks", lambda p: luminance(p["ks"])), ("kd", lambda p: luminance(p["kd"]))):
            assert np.median(f(done)) == pytest.approx(np.median(f(raw)), rel=2e-3), (s, key)


def test_settled_maps_keep_the_conventions(raw_and_settled):
    for raw, done in raw_and_settled.values():
        assert set(done) == set(raw)
        for k, v in done.items():
            assert v.dtype == np.float32 and v.shape == raw[k].shape and np.isfinite(v).all(), k
        sx, sy = done["sigma"][..., 0], done["sigma"][..., 1]
        assert (sx <= sy).all() and sx.min() >= 0.05 * (1 - 1e-6) and sy.max() <= 3.0 * (1 + 1e-6)
        assert np.allclose(np.linalg.norm(done["basis"], axis=-1), 1.0, atol=1e-5)
        R = quat_to_matrix(done["basis"].astype(np.float64))
        assert np.allclose(np.linalg.det(R), 1.0, atol=1e-5)
        # kd and ks keep one chromaticity per texel, the input's
        c0 = raw["ks"] / luminance(raw["ks"])[..., None]
        assert np.allclose(done["ks"] / luminance(done["ks"])[..., None], c0, rtol=1e-4)
        assert np.allclose(done["kd"] / luminance(done["kd"])[..., None], c0, rtol=1e-4)


def test_settling_is_deterministic_and_tiles():
    raw = _suede_params(48, 40, "top_right", 3, 11.5, settle=False)
    a = synth_look.settle_appearance(raw, brushing_direction("top_right"))
    b = synth_look.settle_appearance(raw, brushing_direction("top_right"))
    for k in a:
        assert a[k].tobytes() == b[k].tobytes(), k
    # periodic: rolling the input rolls the output (the target's smoothing wraps)
    rolled = {k: np.roll(v, (7, 11), axis=(0, 1)) for k, v in raw.items()}
    c = synth_look.settle_appearance(rolled, brushing_direction("top_right"))
    for k in a:
        assert np.allclose(np.roll(a[k], (7, 11), axis=(0, 1)), c[k], atol=1e-5), k


def test_streak_smooth_in_closed_form():
    # a plane wave along the streaks loses exp(-2 pi^2 along^2 f^2), across it exp(... across^2 ...)
    H = W = 64
    x = np.arange(W)[None, :] * np.ones((H, 1))
    wave = np.cos(2 * np.pi * 4 * x / W)
    f = 4 / W
    along = synth_look.streak_smooth(wave, (1.0, 0.0), 3.0, 0.5)
    across = synth_look.streak_smooth(wave, (0.0, 1.0), 3.0, 0.5)
    assert np.allclose(along, wave * np.exp(-2 * np.pi ** 2 * 9.0 * f * f), atol=1e-12)
    assert np.allclose(across, wave * np.exp(-2 * np.pi ** 2 * 0.25 * f * f), atol=1e-12)


def test_solver_and_turn_match_the_library():
    rng = np.random.default_rng(0)
    M = rng.standard_normal((50, 7, 7))
    A = M @ np.swapaxes(M, 1, 2) + 0.1 * np.eye(7)
    b = rng.standard_normal((50, 7))
    assert np.allclose(synth_look._solve_spd(A, b), np.linalg.solve(A, b[..., None])[..., 0], atol=1e-9)
    w = rng.standard_normal((50, 3)) * np.array([[1.0], [1e-10], [0.3], [2.0], [0.0]] * 10)
    R = so3_exp(rng.standard_normal((50, 3)))
    assert np.allclose(synth_look._turn(R, w), R @ so3_exp(w), atol=1e-12)


def test_built_in_suede_renders_like_the_real_fits():
    suede = [rendered_look(synthetic_params(150, 150, s, 0, fabric="suede")) for s in ("top_left", "bottom_right")]
    for cv, lag in suede:
        assert cv < 0.17 and lag > 0.5, (cv, lag)
    if FITS.is_dir():  # against the two real patches: CV 0.14 / 0.12, lag-1 0.70 / 0.69
        real = [rendered_look(fits_to_params(FITS / f"{s}.npz")) for s in ("top_left", "bottom_right")]
        for cv, lag in suede:
            assert cv < 1.25 * max(c for c, _ in real) and lag > min(g for _, g in real) - 0.15, (suede, real)


_CHILD = r"""
import hashlib
import numpy as np
from pilefit.btf.synth import synthetic_params
h = hashlib.sha256()
for s in ("center_left", "top_right"):
    p = synthetic_params(40, 32, s, 3, fabric="suede")
    for k in sorted(p):
        h.update(np.ascontiguousarray(p[k]).tobytes())
print(h.hexdigest())
"""


def test_suede_is_the_same_bit_for_bit_without_the_hosts_simd_and_blas_kernels():
    """The settling step is elementwise NumPy, FFT and einsum (no BLAS / LAPACK call): NumPy's
    SIMD dispatch limited to its baseline and another OpenBLAS kernel give the same bytes."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    found = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    if not found:
        pytest.skip("this CPU has no NumPy dispatch target above the baseline")
    host = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, check=True)
    env = dict(os.environ, NPY_DISABLE_CPU_FEATURES=" ".join(reversed(found)), OPENBLAS_CORETYPE="Prescott",
               OPENBLAS_NUM_THREADS="1")
    check = "import numpy; print(numpy._core._multiarray_umath.__cpu_features__['%s'])" % found[0]
    assert subprocess.run([sys.executable, "-c", check], env=env, capture_output=True, text=True,
                          check=True).stdout.strip() == "False"  # the switch took effect
    other = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True)
    assert other.stdout == host.stdout


def test_rendered_look_in_closed_form():
    one = synthetic_params(1, 1, "top_left", 0, fabric="suede")
    flat = {k: np.broadcast_to(v, (8, 8) + v.shape[2:]).copy() for k, v in one.items()}
    cv, lag = rendered_look(flat)
    assert cv == pytest.approx(0.0, abs=1e-12) and lag == pytest.approx(0.0, abs=1e-6)  # nothing varies
    checker = {k: v.copy() for k, v in flat.items()}
    odd = (np.add.outer(np.arange(8), np.arange(8)) % 2).astype(bool)
    checker["ks"][odd] *= 3.0  # every neighbour pair differs the same way: lag-1 is -1 exactly
    cv, lag = rendered_look(checker)
    assert cv > 0.1 and lag == pytest.approx(-1.0, abs=1e-12)
    black = {k: v.copy() for k, v in flat.items()}
    black["ks"][:] = 0.0
    black["kd"][:] = 0.0
    with pytest.raises(ValueError, match="black"):
        rendered_look(black)


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (5, 1), (2, 2)])
def test_settling_tiny_textures(shape):
    raw = _suede_params(shape[1], shape[0], "top_left", 0, 11.5, settle=False)
    done = synth_look.settle_appearance(raw, brushing_direction("top_left"))
    assert all(v.shape[:2] == shape and np.isfinite(v).all() for v in done.values())


def test_settling_at_the_extremes_stays_valid():
    # steep pile: no normal is turned onto or below the plane
    raw = _suede_params(24, 24, "top_left", 0, 80.0, settle=False)
    done = synth_look.settle_appearance(raw, brushing_direction("top_left"))
    nz0 = quat_to_matrix(raw["basis"].astype(np.float64))[..., 2, 2]
    nz1 = quat_to_matrix(done["basis"].astype(np.float64))[..., 2, 2]
    assert (nz1 > 0).all() and (nz1 >= np.minimum(nz0, np.cos(np.radians(89.0))) - 1e-6).all()
    # parameters at and beyond the bounds come back inside them, finite
    raw = _suede_params(16, 16, "top_left", 0, 11.5, settle=False)
    raw["sigma"][:] = [0.05, 3.0]
    raw["ks"] *= 1e3
    raw["kd"][:] = 1e-9
    done = synth_look.settle_appearance(raw, brushing_direction("top_left"))
    assert all(np.isfinite(v).all() for v in done.values())
    assert done["sigma"].min() >= 0.05 * (1 - 1e-6) and done["sigma"].max() <= 3.0 * (1 + 1e-6)
    assert luminance(done["ks"]).max() <= 20.0 * (1 + 1e-5) and luminance(done["kd"]).min() >= 5e-6 * (1 - 1e-5)


@pytest.mark.parametrize("key, value", [("kd", 0.0), ("ks", np.nan), ("sigma", -0.1)])
def test_settling_refuses_maps_it_cannot_take_the_log_of(key, value):
    raw = _suede_params(8, 8, "top_left", 0, 11.5, settle=False)
    raw[key][3, 4] = value
    with pytest.raises(ValueError, match="1 of 64 texels"):
        synth_look.settle_appearance(raw, brushing_direction("top_left"))

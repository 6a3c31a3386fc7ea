"""The built-in fabrics of pilefit.btf.synth.synthetic_params and their statistics (pilefit.btf.fabric_stats).

The real ranges below are literal: the issue's measurements over the eight real 150 x 150 Alcantara
patches (ks contrast 0.39-1.34, lag-1 correlation of log ks luminance 0.27-0.64) and the fits'
README (median normal tilt 10-14 deg); the blobs hashes were computed on main before the suede
fabric was added.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from pilefit.btf.fabric_stats import (autocorrelation, axis_difference, fabric_statistics, ks_contrast,
                                      lag1_correlation, log_ks, median_kd_ks_ratio, median_sigma, median_tilt,
                                      streak_direction)
from pilefit.btf.synth import FABRICS, fits_to_params, synthesize_dataset, synthetic_params
from pilefit.config_schema import ConfigError, check_section
from pilefit.rotations import quat_to_matrix
from pilefit.states import STATES, state_angle

FITS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "alcantara-fits"

#: The eight real patches' ranges (literal, see the module docstring).
KS_CV = (0.39, 1.34)
LAG1 = (0.27, 0.64)
TILT_DEG = (10.0, 14.0)
#: How far outside a range a statistic may lie, as a fraction of the range's width.
SLACK = 0.25


def _within(v, lo, hi, slack=SLACK):
    w = hi - lo
    return lo - slack * w <= v <= hi + slack * w


def _digest(p):
    h = hashlib.sha256()
    for k in ("kd", "ks", "basis", "sigma"):
        h.update(k.encode())
        h.update(np.ascontiguousarray(p[k]).tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def suede150():
    return {s: synthetic_params(150, 150, s, 0, fabric="suede") for s in STATES}


# --- blobs: the old model, byte for byte -------------------------------------------------------

@pytest.mark.parametrize("args, digest", [
    ((64, 64, "center_right", 0, 11.5), "14e641d39a785d2551dfdb522579da95454e90b0de71a0b9eebb74388be15923"),
    ((17, 23, "top_left", 3, 11.5), "cd0f8c9311d75669a93bc4e9323bb72db1aa6324097caca5a5e157ef9cc7f85b"),
    ((150, 150, "bottom_right", 7, 8.0), "ee1a29c8c1bc2da8aafe657d18bbd0df26f054c2e18bbaeb606b401407387a04"),
])
def test_blobs_is_the_old_model_byte_for_byte(args, digest):
    assert _digest(synthetic_params(*args)) == digest
    assert _digest(synthetic_params(*args, fabric="blobs")) == digest


# --- bad values -------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", ["wool", "Suede", "", None, 1])
def test_unknown_fabric_is_refused_naming_the_allowed_values(bad, tmp_path):
    with pytest.raises(ValueError, match="expected one of blobs, suede"):
        synthetic_params(8, 8, fabric=bad)
    with pytest.raises(ValueError, match="expected one of blobs, suede"):
        synthesize_dataset(tmp_path / "out", 4, 4, states=["top_left"], fabric=bad)
    assert not (tmp_path / "out").exists()
    assert FABRICS == ("blobs", "suede")


def test_config_schema_rejects_an_unknown_fabric_and_defaults_to_blobs():
    keys = ("definitions", "dataset", "properties", "synthetic")
    with pytest.raises(ConfigError, match="fabric"):
        check_section({"width": 8, "height": 8, "seed": 0, "fabric": "wool"}, keys, "synthetic")
    assert check_section({"width": 8, "height": 8, "seed": 0}, keys, "synthetic")["fabric"] == "blobs"
    assert check_section({"fabric": "suede"}, keys, "synthetic")["fabric"] == "suede"


# --- suede: conventions -----------------------------------------------------------------------

def test_suede_is_pure_seeded_float32_and_keeps_the_conventions():
    a = synthetic_params(40, 30, "top_right", 5, fabric="suede")
    b = synthetic_params(40, 30, "top_right", 5, fabric="suede")
    c = synthetic_params(40, 30, "top_right", 6, fabric="suede")
    for k in ("kd", "ks", "basis", "sigma"):
        assert a[k].dtype == np.float32 and a[k].shape[:2] == (30, 40)
        assert np.array_equal(a[k], b[k])
    assert not np.array_equal(a["ks"], c["ks"])
    assert np.all(a["sigma"][..., 0] <= a["sigma"][..., 1]) and np.all(a["sigma"] > 0)
    assert np.allclose(np.linalg.norm(a["basis"], axis=-1), 1, atol=1e-5)
    assert np.all(np.isfinite(a["kd"])) and np.all(a["kd"] > 0) and np.all(a["ks"] > 0)
    one = synthetic_params(1, 1, "top_left", 0, fabric="suede")  # degenerate sizes still work
    assert np.all(np.isfinite(one["basis"]))


# --- suede: the real statistics ---------------------------------------------------------------

def test_suede_statistics_lie_within_the_real_ranges(suede150):
    for s, p in suede150.items():
        st = fabric_statistics(p)
        assert _within(st["ks_cv"], *KS_CV), (s, st)
        assert _within(st["lag1_columns"], *LAG1) and _within(st["lag1_rows"], *LAG1), (s, st)
        assert _within(st["tilt_deg"], *TILT_DEG), (s, st)
        # the two real patches: sx 0.393-0.404, sy 0.579-0.648, kd/ks 0.026-0.045
        assert 0.38 <= st["sigma_x"] <= 0.42 and 0.56 <= st["sigma_y"] <= 0.67, (s, st)
        assert 0.02 <= st["kd_ks"] <= 0.05, (s, st)
        # finer-grained than blobs (lag-1 0.72-0.75), and anisotropic where the streaks lie along an axis
        assert max(st["lag1_columns"], st["lag1_rows"]) < 0.7
    for s in ("center_left", "center_right"):
        assert lag1_correlation(suede150[s], 1) - lag1_correlation(suede150[s], 0) > 0.2
    for s in ("top_center", "bottom_center"):
        assert lag1_correlation(suede150[s], 0) - lag1_correlation(suede150[s], 1) > 0.2


@pytest.mark.parametrize("size, tol", [(150, 6.0), (64, 15.0)])
def test_suede_streaks_follow_each_states_brushing_direction(size, tol, suede150):
    for s in STATES:
        p = suede150[s] if size == 150 else synthetic_params(size, size, s, 0, fabric="suede")
        ang, elong = streak_direction(p)
        assert axis_difference(ang, np.degrees(state_angle(s))) <= tol, (s, ang)
        assert elong > 1.4, (s, elong)


def test_blobs_are_isotropic_and_coarser():
    p = synthetic_params(150, 150, "center_right", 0)
    assert lag1_correlation(p, 0) > 0.7 and lag1_correlation(p, 1) > 0.7
    assert streak_direction(p)[1] < 1.2


def test_suede_matches_the_real_patches_when_present(suede150):
    if not FITS.is_dir():
        pytest.skip(f"the real Alcantara fits are not present ({FITS})")
    for s in ("top_left", "bottom_right"):
        real = fits_to_params(FITS / f"{s}.npz")
        r, m = fabric_statistics(real), fabric_statistics(suede150[s])
        # what follows from the brushing direction matches the real state of the same name
        for k in ("lag1_columns", "lag1_rows"):
            assert abs(r[k] - m[k]) < 0.1, (s, k, r[k], m[k])
        assert abs(r["tilt_deg"] - m["tilt_deg"]) < 2.0, (s, r, m)
        assert axis_difference(r["streak_deg"], m["streak_deg"]) < 30.0, (s, r, m)
        assert abs(_mean_lean(real) - _mean_lean(suede150[s])) < 0.015, s
    # the levels differ from state to state (a seeded draw, not a function of the name): every
    # state lies within the span of the two real ones, widened by the slack
    reals = [fabric_statistics(fits_to_params(FITS / f"{s}.npz")) for s in ("top_left", "bottom_right")]
    for k in ("sigma_x", "sigma_y", "kd_ks"):
        lo, hi = min(r[k] for r in reals), max(r[k] for r in reals)
        for s, p in suede150.items():
            assert _within(fabric_statistics(p)[k], lo, hi), (s, k, lo, hi)


def _mean_lean(p):
    """Length of the mean of the normals' xy: how coherently the pile leans."""
    R = quat_to_matrix(p["basis"])
    return float(np.linalg.norm(R[..., :2, 2].reshape(-1, 2).mean(0)))


def test_suede_states_are_separate_textures_of_different_levels(suede150):
    # the real states' log ks luminances are uncorrelated texel by texel (0.01 between top_left
    # and bottom_right): each suede state draws its own texture
    for a, b in (("top_left", "bottom_right"), ("center_left", "center_right"), ("top_center", "top_right")):
        c = np.corrcoef(log_ks(suede150[a]).ravel(), log_ks(suede150[b]).ravel())[0, 1]
        assert abs(c) < 0.1, (a, b, c)
    # and its own levels: ks medians and contrasts spread as over the real patches (0.23-0.31
    # and 0.39-1.34), every state in range
    st = [fabric_statistics(p) for p in suede150.values()]
    ks, cv = [x["ks_median"] for x in st], [x["ks_cv"] for x in st]
    assert max(ks) / min(ks) > 1.15 and all(_within(v, 0.23, 0.31) for v in ks), ks
    assert max(cv) / min(cv) > 1.3 and all(_within(v, *KS_CV) for v in cv), cv
    # the same seed and state give the same state; another seed other levels
    again = synthetic_params(150, 150, "center_left", 0, fabric="suede")
    assert _digest(again) == _digest(suede150["center_left"])
    other = fabric_statistics(synthetic_params(150, 150, "center_left", 1, fabric="suede"))
    assert abs(other["ks_median"] - st[0]["ks_median"]) > 1e-3


# --- the statistics in closed form ------------------------------------------------------------

def _line_field(step, n=96, length=9, seed=0):
    """White noise averaged along a digital line of texel steps ``step = (dx, dy)`` (y up)."""
    white = np.random.default_rng(seed).standard_normal((n, n))
    f = np.zeros_like(white)
    for k in range(-(length // 2), length // 2 + 1):
        f += np.roll(white, (-k * step[1], k * step[0]), axis=(0, 1))  # row shift = -y
    return f


@pytest.mark.parametrize("step, angle", [((1, 0), 0.0), ((1, 1), 45.0), ((0, 1), 90.0), ((-1, 1), 135.0)])
def test_streak_direction_of_a_field_with_a_known_elongation(step, angle):
    f = _line_field(step)
    ang, elong = streak_direction(None, field=f)
    assert axis_difference(ang, angle) < 1.0 and elong > 3.0
    ks = np.repeat(np.exp(f)[..., None], 3, -1)
    assert axis_difference(streak_direction({"ks": ks})[0], angle) < 1.0


def test_lag1_and_contrast_in_closed_form():
    # log ks = +-1 alternating along rows, constant along columns: lag 1 is -1 along rows, +1 along columns
    col = np.where(np.arange(10) % 2 == 0, 1.0, -1.0)
    ks = np.repeat(np.exp(np.tile(col, (6, 1)))[..., None], 3, -1)
    p = {"ks": ks}
    assert lag1_correlation(p, 1) == pytest.approx(-1.0)
    assert lag1_correlation(p, 0) == pytest.approx(1.0)
    e, ie = np.e, 1 / np.e
    assert ks_contrast(p) == pytest.approx(((e - ie) / 2) / ((e + ie) / 2), rel=1e-6)
    with pytest.raises(ValueError, match="axis"):
        lag1_correlation(p, 2)
    C = autocorrelation(np.tile(col, (6, 1)), 1)
    assert C[1, 1] == pytest.approx(1.0) and C[1, 2] == pytest.approx(-1.0) and C[0, 1] == pytest.approx(1.0)


def test_medians_in_closed_form():
    n = 5
    kd = np.full((n, n, 3), 0.02)
    ks = np.full((n, n, 3), 0.5)
    sigma = np.stack([np.full((n, n), 0.3), np.full((n, n), 0.7)], -1)
    t = np.radians(12.0)  # rotation about x by 12 deg: the normal tilts 12 deg
    q = np.tile([np.sin(t / 2), 0.0, 0.0, np.cos(t / 2)], (n, n, 1))
    p = {"kd": kd, "ks": ks, "sigma": sigma, "basis": q}
    assert median_kd_ks_ratio(p) == pytest.approx(0.04)
    assert median_sigma(p) == pytest.approx((0.3, 0.7))
    assert median_tilt(p) == pytest.approx(12.0, abs=1e-6)


# --- the dataset records its fabric -----------------------------------------------------------

def test_synthesize_dataset_records_the_fabric(tmp_path):
    from pilefit.btf import btf_header
    from pilefit.textures import read_texture

    dirs = np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 0.866]])
    res = synthesize_dataset(tmp_path, 6, 5, states=["top_left"], directions=dirs, effects={"compression": None},
                             fabric="suede")
    assert res["fabric"] == "suede"
    assert json.loads((tmp_path / "dataset.json").read_text())["fabric"] == "suede"
    truth = read_texture(tmp_path / "truth" / "top_left.exr")
    assert truth["_attributes"]["fabric"] == "suede"
    assert np.array_equal(truth["ks"], synthetic_params(6, 5, "top_left", 0, fabric="suede")["ks"])
    assert json.loads(btf_header(tmp_path / "top_left.btf")["xml"])["fabric"] == "suede"


def test_cli_synth_fabric(tmp_path, capsys):
    from pilefit.cli import main

    assert main(["synth", str(tmp_path / "a"), "--width", "3", "--height", "2", "--states", "top_left",
                 "--clean", "--fabric", "suede"]) == 0
    assert json.loads((tmp_path / "a" / "dataset.json").read_text())["fabric"] == "suede"
    assert main(["synth", str(tmp_path / "b"), "--width", "3", "--height", "2", "--states", "top_left",
                 "--clean"]) == 0
    assert json.loads((tmp_path / "b" / "dataset.json").read_text())["fabric"] == "blobs"
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["synth", str(tmp_path / "c"), "--fabric", "wool"])
    assert "invalid choice: 'wool' (choose from 'blobs', 'suede')" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()

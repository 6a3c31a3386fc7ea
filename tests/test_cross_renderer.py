"""One scene, every renderer (``pilefit.crossrender``): the same textures rendered by pilefit,
Mitsuba 3, pilefit's evaluation of the exported glTF, three.js and Blender Cycles.

The synthetic textures are uniform and strongly anisotropic, with the highlight at 0, 30 and 90
degrees to the mesh tangent (and once with the 30 degrees in ``anisotropyRotation``); the real
one is a crop of a real Alcantara fit (skipped when the data are absent). Under the scene's point
light the image of a uniform texture is a picture of its lobe, so the highlight's orientation
(second moments above the diffuse level) tests the anisotropy convention of each renderer.

Outside tools skip with the reason and the install command (``make test`` installs them):
three.js (``make jsdeps``, Chromium from ``make sysdeps``, PyPI playwright), Blender's bpy
(``make blender-venv``), Mitsuba (extra ``mitsuba``), the Khronos glTF Sample Viewer (npm
``@khronosgroup/gltf-viewer``, ``make jsdeps``; about a minute to build its environment).
"""

from pathlib import Path

import numpy as np
import pytest

from pilefit.crossrender import run
from pilefit.crossrender.metrics import angle_difference, highlight_orientation, log_correlation
from pilefit.gltf.conventions import check_convention, to_convention

pytest.importorskip("pygltflib", reason="pygltflib is not installed (extra 'gltf')")

ROOT = Path(__file__).resolve().parents[1]
REAL_FIT = ROOT.parent / "shared" / "data" / "alcantara-fits" / "top_left.npz"

#: The issue's bars: every glTF renderer against pilefit's evaluation of the exported material.
MIN_LOG_CORR = 0.95
MAX_ANGLE_DEG = 5.0


# --------------------------------------------------------------------------- no outside tool


def test_blender_convention_gives_blenders_lobe_the_extensions_roughnesses():
    """Closed form: Cycles' Principled BSDF takes ``alpha_x = r^2 / aspect`` along the direction and
    ``alpha_y = r^2 aspect`` across it, ``aspect = sqrt(1 - 0.9 A)``; the converted (r, A) must give
    KHR's ``alpha_t = mix(alpha, 1, s^2)`` and ``alpha_b = alpha``, and the rest stay unchanged."""
    rng = np.random.default_rng(3)
    th = rng.uniform(0.05, 1.0, size=(200, 13))
    th[:, 5] = rng.uniform(0.0, 0.5, 200)  # strengths whose stretch Blender can reach (<= 10)
    a = th[:, 4] ** 2
    at = a + (1 - a) * th[:, 5] ** 2
    ok = at / a <= 10
    b = to_convention(th, "blender")
    r2, aspect = b[:, 4] ** 2, np.sqrt(1 - 0.9 * b[:, 5])
    np.testing.assert_allclose((r2 / aspect)[ok], at[ok], rtol=1e-12)
    np.testing.assert_allclose((r2 * aspect)[ok], a[ok], rtol=1e-12)
    keep = [i for i in range(13) if i not in (4, 5)]
    np.testing.assert_array_equal(b[:, keep], th[:, keep])
    np.testing.assert_array_equal(to_convention(th, "khr"), th)
    assert 0.0 <= b[:, 5].min() and b[:, 5].max() <= 1.0  # clipped where Blender cannot stretch enough
    with pytest.raises(ValueError, match="unknown convention 'three'"):
        check_convention("three")


def test_highlight_orientation_of_a_known_ellipse():
    """The metric on an analytic anisotropic Gaussian at 30 degrees (row 0 at the top, +y up)."""
    H = W = 64
    y, x = -(np.arange(H)[:, None] - 31.5), np.arange(W)[None, :] - 31.5
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    u, v = c * x + s * y, -s * x + c * y
    img = 0.1 + np.exp(-0.5 * ((u / 10) ** 2 + (v / 3) ** 2))
    ang, elong = highlight_orientation(img)
    assert abs(angle_difference(ang, 30.0)) < 0.5 and elong > 2.5
    assert abs(angle_difference(highlight_orientation(img[:, ::-1])[0], -30.0)) < 0.5  # mirrored
    assert log_correlation(img, img) == pytest.approx(1.0)
    assert log_correlation(img[:, ::-1], img) < 0.9


# --------------------------------------------------------------------------- every renderer


@pytest.fixture(scope="module")
def compared(tmp_path_factory, request):
    work = tmp_path_factory.mktemp("cross")
    fit = REAL_FIT if REAL_FIT.is_file() else None
    try:  # the session's Chromium (tests/conftest.py): playwright's sync API starts once per thread
        context = request.getfixturevalue("browser")
    except pytest.skip.Exception:
        context = None  # no Chromium: the browser renderers then say why they are skipped
    cases, rows, res = run.compare(work, 48, fit, crop=32, samples=16, context=context)
    return cases, res, {(r["case"], r["renderer"]): r for r in rows}


def _need(res, name):
    if name in res["skipped"]:
        pytest.skip(res["skipped"][name])
    if name not in res["timings"]:
        pytest.skip(f"{name} did not run")


def _follows_the_extension(cases, rows, renderer):
    """The bars of every glTF renderer: correlation, and the highlight's direction on the synthetic cases."""
    for c in cases:
        r = rows[(c["name"], renderer)]
        assert r["log_corr"] >= MIN_LOG_CORR, r
        if c["angle"] is not None:
            assert abs(r["angle_vs_reference_deg"]) < MAX_ANGLE_DEG, r
            assert abs(r["angle_vs_known_deg"]) < MAX_ANGLE_DEG, r


def _synthetic(cases):
    return [c for c in cases if c["angle"] is not None]


@pytest.mark.slow
def test_pilefit_glTF_evaluation_keeps_the_highlights_direction(compared):
    cases, _, rows = compared
    for c in _synthetic(cases):
        r = rows[(c["name"], "glTF (pilefit)")]
        assert abs(r["angle_vs_known_deg"]) < MAX_ANGLE_DEG, r
        assert r["elongation"] > 2.0, r  # strongly anisotropic, so the angle means something
        # the export is the lobe of eq. 5, not a copy of its picture: the two are close, not equal
        assert log_correlation(c["images"]["glTF (pilefit)"], c["images"]["pilefit eq. 5"]) > 0.98


@pytest.mark.slow
def test_mitsuba_plane_equals_pilefit(compared):
    cases, res, rows = compared
    _need(res, "Mitsuba")
    for c in cases:
        r = rows.get((c["name"], "Mitsuba"))
        if r is None:  # the anisotropyRotation case is a glTF-only variant
            continue
        assert r["rel_rmse"] <= 1e-3, r


@pytest.mark.slow
def test_threejs_follows_the_extension(compared):
    """three.js 0.187 against pilefit's evaluation: brightness and the highlight's direction, also
    with the direction in ``anisotropyRotation`` (three.js #26967 was a clockwise rotation)."""
    cases, res, rows = compared
    _need(res, "three.js")
    assert res["info"]["three.js"]["hasTangents"]  # the file's tangents, not generated ones
    _follows_the_extension(cases, rows, "three.js")


@pytest.mark.slow
def test_sample_viewer_follows_the_extension(compared):
    """The Khronos glTF Sample Viewer, the reference renderer of the KHR extensions (8-bit output,
    decoded): brightness correlation and the highlight's direction, also via ``anisotropyRotation``."""
    cases, res, rows = compared
    _need(res, "Sample Viewer")
    _follows_the_extension(cases, rows, "Sample Viewer")


@pytest.mark.slow
def test_blender_departs_from_the_extension_and_the_blender_convention_fixes_it(compared):
    """Blender 5.0's importer passes the strength to the Principled BSDF's Anisotropic input as it is,
    a rounder lobe than the extension's: the direction is right, the brightness correlation is
    below the bar. Written with ``--anisotropy-convention blender`` it passes (docs/gltf.md)."""
    cases, res, rows = compared
    _need(res, "Blender")
    syn = _synthetic(cases)
    for c in cases:
        r = rows[(c["name"], "Blender")]
        if c["angle"] is not None:
            assert abs(r["angle_vs_reference_deg"]) < MAX_ANGLE_DEG, r
        if c["glb_blender"] is None:
            continue
        fixed = rows[(c["name"], "Blender (blender convention)")]
        assert fixed["log_corr"] >= MIN_LOG_CORR, fixed
        assert fixed["log_corr"] > r["log_corr"], (fixed, r)
        if c["angle"] is not None:
            assert abs(fixed["angle_vs_reference_deg"]) < MAX_ANGLE_DEG, fixed
            # the departure the test detects: the KHR file's lobe is rounder in Blender
            assert r["elongation"] < 0.75 * rows[(c["name"], "glTF (pilefit)")]["elongation"], r
            assert fixed["elongation"] > 0.9 * rows[(c["name"], "glTF (pilefit)")]["elongation"], fixed
    assert any(rows[(c["name"], "Blender")]["log_corr"] < MIN_LOG_CORR for c in syn)

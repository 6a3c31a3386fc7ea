"""The viewer's SGGX pyramid (lod.glsl) against pilefit.lod, and what its trilinear filter buys.

Fixtures and helpers: ``conftest.py``, ``viewer_support.py``.
"""

import numpy as np
import pytest

from pilefit.lod import build_pyramid, level_shapes, sggx_matrices
from viewer_support import ARTIFACTS, open_viewer, read_state, shot


def _read_pyramid(page, level):
    """Level ``level`` of the viewer's pyramid as means: S (h, w, 3, 3) at unit determinant, ks, kd."""
    r = page.evaluate(f"window.pilefit.readPyramid({level})")
    d = np.asarray(r["data"], np.float64).reshape(r["height"], r["width"], 16)
    a = d[..., 3]
    S = np.empty(d.shape[:2] + (3, 3))
    for (i, j), c in {(0, 0): 0, (1, 1): 1, (2, 2): 2, (0, 1): 4, (0, 2): 5, (1, 2): 6}.items():
        S[..., i, j] = S[..., j, i] = d[..., c] / a
    S /= np.cbrt(np.linalg.det(S))[..., None, None]
    return S, d[..., 8:11], d[..., 12:15]


def _footprint_counts(shape, level):
    """Level-0 texels under each texel of ``level`` (the box clipped at odd edges)."""
    H, W = shape
    h, w = level_shapes(shape)[level]
    rows = np.minimum((np.arange(h) + 1) << level, H) - (np.arange(h) << level)
    cols = np.minimum((np.arange(w) + 1) << level, W) - (np.arange(w) << level)
    return rows[:, None] * cols[None, :]


def test_viewer_pyramid_matches_the_cpu_pyramid(browser, textures):
    """Every level of the GPU pyramid is pilefit.lod.build_pyramid of the field the viewer shows:
    the lobes mixed by their ks-weighted mean S, ks and kd averaged over the clipped footprint (a
    48 x 64 field: odd sides from level 4 on)."""
    server, page = open_viewer(browser, textures, "repeats=1&ss=1&w=256&h=192")
    try:
        st = read_state(page)
        shape = st["kd"].shape[:2]
        cpu = build_pyramid({k: st[k] for k in ("kd", "ks", "basis", "sigma")})
        assert page.evaluate("window.pilefit.readPyramid(0)")["height"] == shape[0]
        for level in range(len(cpu)):
            S, ks_sum, kd_sum = _read_pyramid(page, level)
            n = _footprint_counts(shape, level)[..., None]
            ref = sggx_matrices(cpu[level]["basis"], cpu[level]["sigma"], "det")
            assert S.shape == ref.shape, level
            assert np.abs(S - ref).max() < 2e-3, f"level {level}: S off by {np.abs(S - ref).max():.2e}"
            np.testing.assert_allclose(ks_sum / n, cpu[level]["ks"], rtol=1e-4, atol=1e-6)
            np.testing.assert_allclose(kd_sum / n, cpu[level]["kd"], rtol=1e-4, atol=1e-6)
        # a stroke changes the field: the pyramid follows it
        before = _read_pyramid(page, 2)[0]
        page.evaluate("(d) => window.pilefit.importStrokes(d)",
                      {"initial_state": 0, "radius": 6, "strokes": [{"points": [[5, 5], [60, 40]], "target": 4}]})
        after = _read_pyramid(page, 2)[0]
        assert np.abs(after - before).max() > 1e-2
    finally:
        page.close()
        server.shutdown()


def test_viewer_rejects_an_unknown_filter(viewer):
    with pytest.raises(Exception, match="trilinear or nearest"):
        viewer.evaluate("window.pilefit.setFilter('bilinear')")


def test_trilinear_filter_is_nearer_the_pixel_average_than_the_nearest_texel(browser, textures):
    """Far texels (about 2-6 per pixel): one trilinear sample per pixel against one nearest-texel
    sample, both against 16 nearest-texel samples per pixel (the pixel's average, approximately).
    The filtered image is at least twice as close, and its pixel noise is lower."""
    server, page = open_viewer(browser, textures, "tpc=120&w=320&h=240")
    try:
        page.evaluate("window.pilefit.setExposure({auto: false, value: 0})")
        page.evaluate("window.pilefit.setCamera({el: 35})")
        page.evaluate("window.pilefit.setFilter('nearest')")
        page.evaluate("window.pilefit.setSupersampling(1, 1)")
        hit = page.evaluate("window.pilefit.readScene()")["chart"]
        hit = np.asarray(hit).reshape(240, 320, 4)[..., 2] > 0.5
        page.wait_for_timeout(200)
        nearest = shot(page)
        page.evaluate("window.pilefit.setSupersampling(4, 1)")
        page.wait_for_timeout(200)
        reference = shot(page)
        page.evaluate("window.pilefit.setSupersampling(1, 1)")
        page.evaluate("window.pilefit.setFilter('trilinear')")
        page.wait_for_timeout(200)
        trilinear = shot(page)
    finally:
        page.close()
        server.shutdown()
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    from PIL import Image

    Image.fromarray(np.concatenate([nearest, trilinear, reference], 1).astype(np.uint8)).save(
        ARTIFACTS / "viewer_filter.png")
    inner = hit.copy()  # away from the silhouette
    for ax in (0, 1):
        inner &= np.roll(hit, 2, ax) & np.roll(hit, -2, ax)
    err = lambda img: float(np.sqrt(np.mean((img[inner] - reference[inner]) ** 2)))  # noqa: E731
    e_near, e_tri = err(nearest), err(trilinear)
    print(f"\nRMSE against 4 x 4 nearest samples per pixel: nearest {e_near:.2f}, trilinear {e_tri:.2f} (8-bit); "
          f"pixel std {nearest[inner].std():.1f} / {trilinear[inner].std():.1f} / {reference[inner].std():.1f}")
    assert inner.sum() > 5000
    assert e_tri < 0.5 * e_near, f"RMSE against the 4 x 4 average: trilinear {e_tri:.2f}, nearest {e_near:.2f}"
    assert trilinear[inner].std() < nearest[inner].std()

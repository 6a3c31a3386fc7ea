"""The viewer's SGGX pyramid (lod.glsl) against pilefit.lod, and what its trilinear filter buys.

Fixtures and helpers: ``conftest.py``, ``viewer_support.py``.
"""

import numpy as np
import pytest

from pilefit.lod import build_pyramid, level_shapes, sggx_matrices
from pilefit.model import luminance
from viewer_support import ARTIFACTS, open_viewer, read_state, shot


def _read_pyramid(page, level):
    """Level ``level`` of the viewer's pyramid: S (h, w, 3, 3) at unit determinant and the mean
    ks, kd over the valid texels of each footprint, and their count (lod.glsl's sums)."""
    r = page.evaluate(f"window.pilefit.readPyramid({level})")
    d = np.asarray(r["data"], np.float64).reshape(r["height"], r["width"], 16)
    v = d[..., 3]
    a = luminance(d[..., 8:11]) + 1e-6 * v  # lod.glsl's LOBE_FLOOR
    S = np.empty(d.shape[:2] + (3, 3))
    for (i, j), c in {(0, 0): 0, (1, 1): 1, (2, 2): 2, (0, 1): 4, (0, 2): 5, (1, 2): 6}.items():
        S[..., i, j] = S[..., j, i] = d[..., c] / np.where(v > 0, a, 1.0)
    S = np.where((v > 0)[..., None, None], S, np.eye(3))
    S /= np.cbrt(np.linalg.det(S))[..., None, None]
    n = np.where(v > 0, v, 1.0)[..., None]
    return S, d[..., 8:11] / n, d[..., 12:15] / n, v


def _bad_counts(bad, level):
    """Invalid level-0 texels under each texel of ``level``."""
    h, w = level_shapes(bad.shape)[level]
    f = 1 << level
    pad = np.zeros((h * f, w * f))
    pad[:bad.shape[0], :bad.shape[1]] = bad
    return pad.reshape(h, f, w, f).sum((1, 3))


def _footprint_counts(shape, level):
    """Level-0 texels under each texel of ``level`` (the box clipped at odd edges)."""
    H, W = shape
    h, w = level_shapes(shape)[level]
    rows = np.minimum((np.arange(h) + 1) << level, H) - (np.arange(h) << level)
    cols = np.minimum((np.arange(w) + 1) << level, W) - (np.arange(w) << level)
    return rows[:, None] * cols[None, :]


@pytest.fixture(scope="module")
def holey_textures(tmp_path_factory, textures):
    """The demo states with 12 % of the texels marked invalid (valid = 0, the fit's fallback
    kd = ks = 0), the same texels in every state, a 3 x 3 block among them."""
    from pilefit.states import STATES
    from pilefit.textures import read_texture, write_texture

    d = tmp_path_factory.mktemp("holey")
    bad = np.random.default_rng(4).uniform(size=(48, 64)) < 0.1
    bad[10:13, 20:23] = True
    for s in STATES:
        p = {k: v for k, v in read_texture(textures / f"{s}.exr").items() if not k.startswith("_")}
        p["valid"] = np.where(bad, 0.0, 1.0).astype(np.float32)
        for k in ("kd", "ks"):
            p[k] = np.where(bad[..., None], 0.0, p[k]).astype(np.float32)
        write_texture(d / f"{s}.exr", p)
    return d, bad


@pytest.mark.parametrize("holes", [False, True])
def test_viewer_pyramid_matches_the_cpu_pyramid(browser, textures, holey_textures, holes):
    """Every level of the GPU pyramid is pilefit.lod.build_pyramid of the field the viewer shows:
    the lobes mixed by their ks-weighted mean S, ks and kd averaged over the valid texels of the
    clipped footprint (a 48 x 64 field: odd sides from level 4 on); with invalid texels, those are
    left out (and a footprint without a valid texel is the fallback)."""
    source, bad = holey_textures if holes else (textures, np.zeros((48, 64), bool))
    server, page = open_viewer(browser, source, "repeats=1&ss=1&w=256&h=192")
    try:
        st = read_state(page)
        shape = st["kd"].shape[:2]
        np.testing.assert_array_equal(st["valid"][..., 0] == 0, bad)
        cpu = build_pyramid(dict({k: st[k] for k in ("kd", "ks", "basis", "sigma")}, valid=(~bad).astype(float)))
        assert page.evaluate("window.pilefit.readPyramid(0)")["height"] == shape[0]
        if holes:
            assert "invalid texels" in page.evaluate("document.getElementById('status').textContent")
        for level in range(len(cpu)):
            S, ks, kd, v = _read_pyramid(page, level)
            ok = v > 0
            np.testing.assert_allclose(v, _footprint_counts(shape, level) * 1.0 - _bad_counts(bad, level))
            ref = sggx_matrices(cpu[level]["basis"], cpu[level]["sigma"], "det")
            assert S.shape == ref.shape, level
            err = np.abs(S - ref)[ok].max()
            assert err < 2e-3, f"level {level}: S off by {err:.2e}"
            np.testing.assert_allclose(ks[ok], cpu[level]["ks"][ok], rtol=1e-4, atol=1e-6)
            np.testing.assert_allclose(kd[ok], cpu[level]["kd"][ok], rtol=1e-4, atol=1e-6)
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

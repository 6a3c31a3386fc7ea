"""The held-out PSNR in the diagnostics: the map beside the PSNR map, the page across states, the TSV."""

import numpy as np
import pytest
from matplotlib.image import imread

from pilefit import diagnostics as D
from pilefit.testing import synthetic_truth


def _params(held):
    p = synthetic_truth(12, 16, noise_deg=5)
    rng = np.random.default_rng(2)
    p["psnr"] = 30 + rng.standard_normal((12, 16))
    p["psnr_holdout"] = (p["psnr"] - 2 + rng.standard_normal((12, 16)) if held is None
                         else np.asarray(held, dtype=np.float64))
    return p


def test_state_summary_holdout_known_numbers():
    p = {"psnr": np.array([[30.0, 30, 30, 30]]), "psnr_holdout": np.array([[10.0, 25, 35, np.nan]])}
    s = D.state_summary(p)
    assert s["psnr_holdout_median"] == 25.0 and s["psnr_holdout_p5"] == pytest.approx(np.percentile([10, 25, 35], 5))
    assert s["psnr_holdout_good"] == 2 / 4 and s["holdout_measured"] == 3 / 4
    none = D.state_summary({"psnr": np.full((1, 4), 30.0), "psnr_holdout": np.full((1, 4), np.nan)})
    assert np.isnan(none["psnr_holdout_median"]) and none["holdout_measured"] == 0 and none["psnr_holdout_good"] == 0
    old = D.state_summary({"psnr": np.full((1, 4), 30.0)})  # a parameter set without the channel
    assert old["holdout_measured"] == 0
    with pytest.raises(ValueError, match="psnr_holdout"):
        D.state_summary({"psnr": np.ones((2, 2)), "psnr_holdout": np.ones(3)})
    rows = {"a": s, "b": none}
    page = D.summary_html(rows, "d")
    assert "held-out PSNR" in page
    assert "<th>a</th><td>30.0</td><td>30.0</td><td>100.0</td><td>25.0</td>" in page
    assert ('<th>b</th><td>30.0</td><td>30.0</td><td>100.0</td>'
            '<td colspan="3" style="text-align:center">not measured</td>') in page
    assert "Not measured in state b: no pair was held out" in page
    # all states: over the states where it is measured
    assert "<th>all states</th><td>30.0</td><td>30.0</td><td>100.0</td><td>25.0</td>" in page
    assert "<td>50.0</td><td>" in page  # 2 of a's 4 texels above 20 dB
    assert "Not measured in" not in D.summary_html({"a": s}, "d")
    assert "Not measured in any state" in D.summary_html({"b": none}, "d")
    tsv = D.summary_tsv(rows).splitlines()
    head = tsv[0].split("\t")
    a, b = (dict(zip(head, line.split("\t"))) for line in tsv[1:])
    assert float(a["psnr_holdout_median_db"]) == 25.0 and float(a["holdout_measured_share"]) == 0.75
    assert b["psnr_holdout_median_db"] == "nan" and float(b["holdout_measured_share"]) == 0


def _runs(idx):
    """Runs of consecutive integers in ``idx`` (sorted), longest first."""
    return sorted(np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1), key=len, reverse=True)


def _map_quadrants(img):
    """Per map drawn (left to right), the mean luminance of its top, bottom, left and right halves.

    A map's box: the longest run of rows that are mostly inked (the title lines and the maps'
    labels are sparse text), and in those rows the runs of inked columns wider than 100 pixels
    (the colour bar is narrower)."""
    lum = img[..., :3].mean(-1)
    ink = lum < 0.95
    ys = _runs(np.nonzero(ink.mean(1) > 0.5)[0])[0]
    out = []
    for xs in sorted((r for r in _runs(np.nonzero(ink[ys].mean(0) > 0.9)[0]) if len(r) > 100), key=lambda r: r[0]):
        box = lum[ys[0]:ys[-1] + 1, xs[0]:xs[-1] + 1]
        h, w = box.shape
        out.append((box[:h // 2].mean(), box[-(h // 2):].mean(), box[:, :w // 2].mean(), box[:, -(w // 2):].mean()))
    return out


def test_psnr_map_draws_the_holdout_map_beside(tmp_path):
    pytest.importorskip("pyvista")
    # distinguishable maps: the fit's PSNR is high in the top half of the texels (rows 0-5), the
    # held-out PSNR in the left half (columns 0-7)
    p = _params(None)
    rng = np.random.default_rng(3)
    p["psnr"] = np.where(np.arange(12)[:, None] < 6, 33.0, 27.0) + 0.3 * rng.standard_normal((12, 16))
    p["psnr_holdout"] = np.where(np.arange(16) < 8, 33.0, 27.0) + 0.3 * rng.standard_normal((12, 16))
    two = D.plot_psnr_map(p, tmp_path / "two.png", html=tmp_path / "two.html")
    img = imread(two)
    assert img.shape[1] == 1440 and img.shape[0] == 760
    # both halves below the title carry the coloured maps (magma: not grey)
    for half in (img[200:600, 150:700, :3], img[200:600, 740:1200, :3]):
        assert np.ptp(half, axis=-1).max() > 0.3
    # exactly two maps: on the left the fit's, bright on top; on the right the held-out one, bright
    # on the left (magma: a high PSNR is light)
    fit_map, held_map = _map_quadrants(img)
    top, bottom, left, right = fit_map
    assert top - bottom > 0.4 and abs(left - right) < 0.1
    top, bottom, left, right = held_map
    assert left - right > 0.4 and abs(top - bottom) < 0.1
    page = (tmp_path / "two.html").read_text()
    assert "held-out: median" in page and "fit minus held-out: mean" in page
    one = D.plot_psnr_map(_params(np.full((12, 16), np.nan)), tmp_path / "one.png", html=tmp_path / "one.html")
    assert imread(one).shape[1] == 820
    assert "held-out PSNR: not measured" in (tmp_path / "one.html").read_text()
    with pytest.raises(ValueError, match="psnr_holdout"):
        D.plot_psnr_map(_params(np.ones((3, 3))), tmp_path / "bad.png")
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]
